"""What a new user meets at the command line and in the exported files (issue 32): outcomes said,
stdout that a shell can capture, names for the shipped harbours, refused output paths, one-line
errors named after their command, readable FMU descriptions, the eval JSON's units, the CLI page."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from rlfd.cli import main

ROOT = Path(__file__).resolve().parent.parent
TRAIN = ["train", "--algo", "td3", "--case", "1", "--episodes", "2", "--seed", "0", "--backend", "twin", "--quiet",
         "--warmup-steps", "50", "--batch-size", "16"]


def full_ahead(folder: Path, steps: int = 40) -> Path:
    """An actions file that drives the ship straight ahead into the paper harbour's boundary."""
    path = folder / "a.csv"
    path.write_text("tau_u,tau_r\n" + "1,0\n" * steps)
    return path


def snapshot(folder: Path) -> dict[str, bytes | None]:
    """Every entry below ``folder``: its bytes, None for a folder."""
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


def refused(capsys: pytest.CaptureFixture[str], argv: list[str], folder: Path, says: str = "") -> str:
    """Run ``argv`` in ``folder``: exit 2, one line on stderr starting ``berth COMMAND:``, the folder unchanged."""
    before = snapshot(folder)
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        with pytest.raises(SystemExit) as exited:
            raise SystemExit(main(argv))
    finally:
        os.chdir(cwd)
    err = capsys.readouterr().err
    assert exited.value.code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"berth {argv[0]}"), lines[0]
    assert says in lines[0], lines[0]
    assert snapshot(folder) == before
    return lines[0]


# ---- 8: the outcome is said; stdout holds the path alone -----------------------------------------

def test_simulate_says_the_outcome_on_stderr_and_the_path_alone_on_stdout(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run.csv"
    assert main(["simulate", "--case", "1", "--actions", str(full_ahead(tmp_path)), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.out == f"{out}\n"
    assert captured.err.splitlines() == ["berth simulate: case 1: did NOT berth after 23 steps "
                                         "(harbor.boundary_violation at t=23 s); final position error 8.369 m, "
                                         "heading error 1.571 rad, speed 0.249 m/s"]


def test_train_prints_its_run_directory_on_stdout_and_the_final_test_on_stderr(tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    assert main([*TRAIN, "--out", str(run)]) == 0
    captured = capsys.readouterr()
    assert captured.out == f"{run}\n"
    final = json.loads((run / "final_test.json").read_text())["actor"]
    (line,) = captured.err.splitlines()
    assert line.startswith("berth train: final test: 1 episode: success rate 0.00 (berthed 0.00); final position "
                           f"error {final['final_position_error']:.3f} m"), line


# ---- 11: the command line's own errors ----------------------------------------------------------

@pytest.mark.parametrize("argv, says", [
    (["simulate", "--outt", "z.csv"], "unrecognized arguments: --outt (did you mean --out?)"),
    (["simulate", "--case", "1", "--out", "z.csv", "--sped", "2"], "unrecognized arguments: --sped"),
    (["train", "--algo", "td3", "--case", "1", "--episodes", "1", "--seed", "0", "--out", "r", "--bogus"],
     "unrecognized arguments: --bogus"),
    (["fmu", "build", "--oot", "x"], "unrecognized arguments: --oot"),
])
def test_an_unknown_flag_is_named_by_its_command(tmp_path: Path, capsys, argv: list[str], says: str) -> None:
    line = refused(capsys, argv, tmp_path, says)
    assert line.startswith(f"berth {' '.join(argv[:2]) if argv[0] == 'fmu' else argv[0]}: error: "), line
    assert "required" not in line


def test_a_user_error_of_a_nested_command_is_prefixed_with_its_whole_name(tmp_path: Path, capsys) -> None:
    (tmp_path / "f").write_text("")
    line = refused(capsys, ["fmu", "build", "--out", "f"], tmp_path)
    assert line.startswith("berth fmu build: error: "), line


def test_version(capsys) -> None:
    from importlib.metadata import version

    with pytest.raises(SystemExit) as exited:
        main(["--version"])
    assert exited.value.code == 0 and capsys.readouterr().out == f"berth {version('usv-berthing')}\n"


def test_a_folder_given_as_the_controller_is_said_to_be_a_folder(tmp_path: Path, capsys) -> None:
    """`--controller /some/folder` said `no such FMU file`."""
    (tmp_path / "controller").mkdir()
    refused(capsys, ["simulate", "--case", "1", "--controller", "controller", "--out", "s.csv"], tmp_path,
            "controller: is a folder, not an FMU file")


def test_counts_of_one_are_said_in_the_singular() -> None:
    """`after 1 steps`, `1 episode(s)`, `1 limit violation(s)`."""
    from fmu.trajectory import outcome_line
    from rlfd.evaluation.evaluate import result_line

    outcome = {"steps": 1, "berthed": True, "success": False, "limit_violations": 1, "final_position_error": 0.1,
               "final_heading_error": 0.0, "final_speed": 0.0, "max_yaw_rate": 6.0}
    assert outcome_line(outcome).startswith("berthed after 1 step; ")
    assert outcome_line(outcome).endswith("but broke the operating limits at 1 step (max yaw rate 6.000 deg/s)")
    assert outcome_line({**outcome, "steps": 2, "limit_violations": 2}).startswith("berthed after 2 steps; ")
    assert outcome_line({"steps": 1}) == "ran 1 step; no harbour layer, so no berthing verdict"
    result = {"episodes": 1, "success_rate": 0.0, "berthed_rate": 0.0, "final_position_error": 1.0,
              "final_heading_error": 0.0, "final_speed": 0.0, "max_yaw_rate": 0.0, "limit_violations": 1}
    assert result_line(result).startswith("1 episode: ") and result_line(result).endswith(", 1 limit violation")
    assert result_line({**result, "episodes": 3, "limit_violations": 0}).startswith("3 episodes: ")
    assert result_line({**result, "limit_violations": 0}).endswith(", 0 limit violations")
    from fmu.errors import UserError
    from rlfd.evaluation.robustness import check_grid_size

    with pytest.raises(UserError, match=r"^1 cell \(runs x cases x speeds x directions, .*\) is more than 0: "):
        check_grid_size(1, 0)
    with pytest.raises(UserError, match=r"^2 cells \(.*\) are more than 1: "):
        check_grid_size(2, 1)


# ---- 11: output paths and the disturbance spec ---------------------------------------------------

def test_a_trajectory_out_must_end_in_csv_so_it_cannot_overwrite_another_sidecar(tmp_path: Path, capsys) -> None:
    (tmp_path / "z.json").write_text('{"another": "trajectory sidecar"}')
    refused(capsys, ["simulate", "--case", "1", "--out", "z.txt"], tmp_path, "ends in .csv")


@pytest.mark.parametrize("argv", [
    ["simulate", "--case", "1", "--out", "missing/dir/z.csv"],
    ["export", str(ROOT / "examples" / "pretrained" / "sgac-case1"), "--out", "missing/dir/c.fmu"],
])
def test_an_out_file_in_a_missing_folder_is_refused(tmp_path: Path, capsys, argv: list[str]) -> None:
    line = refused(capsys, argv, tmp_path, "missing/dir does not exist")
    assert "--out" in line


def test_every_shipped_disturbance_names_its_direction() -> None:
    """A current or wind without direction_deg is refused now: no spec the package ships lacks it."""
    import re

    files = [p for folder in ("examples", "docs", "rlfd", "fmu", "scripts", "benchmarks") for p in (ROOT / folder).rglob("*")
             if p.suffix in (".json", ".toml", ".md", ".py", ".ssd")]
    lacking = []
    for path in files:
        text = path.read_text(errors="replace")
        lacking += [(str(path), m.group(0)) for m in re.finditer(r'\\?"(current|wind)\\?"\s*:\s*\{([^{}]*)\}', text)
                    if "speed" in m.group(2) and "direction_deg" not in m.group(2)]
    assert lacking == []


@pytest.mark.parametrize("spec", ['{"current": {"speed": 0.02}}', '{"wind": {"speed": 1.0, "gust_std": 0.1}}'])
def test_a_current_or_wind_without_its_direction_is_refused(tmp_path: Path, capsys, spec: str) -> None:
    refused(capsys, ["simulate", "--case", "1", "--disturbance", spec, "--out", "o.csv"], tmp_path, "direction_deg: is required")


# ---- 11: the shipped harbours by name, from any folder -----------------------------------------

def test_the_packaged_harbours_are_the_examples_byte_for_byte() -> None:
    from fmu.harbor.harbors import FOLDER, shipped_harbors

    examples = ROOT / "examples" / "harbors"
    assert shipped_harbors() == sorted(p.stem for p in examples.glob("*.json")) == ["paper", "quay_moored", "slip"]
    for name in shipped_harbors():
        assert (FOLDER / f"{name}.json").read_bytes() == (examples / f"{name}.json").read_bytes(), name


def test_simulate_takes_a_shipped_harbour_by_name_from_any_folder(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "--case", "3", "--harbor", "slip", "--steps", "2", "--out", "s.csv"]) == 0
    sidecar = json.loads((tmp_path / "s.json").read_text())
    assert sidecar["harbor"]["name"] == json.loads((ROOT / "examples" / "harbors" / "slip.json").read_text())["name"]


def test_an_existing_file_keeps_priority_over_a_shipped_name(tmp_path: Path, monkeypatch) -> None:
    from fmu.harbor.harbor import resolve_harbor

    mine = json.loads((ROOT / "examples" / "harbors" / "paper.json").read_text())
    mine["name"] = "my own"
    (tmp_path / "slip").write_text(json.dumps(mine))
    monkeypatch.chdir(tmp_path)
    assert resolve_harbor("slip").name == "my own"


def test_an_unknown_harbour_lists_the_shipped_ones_in_one_line(tmp_path: Path, capsys) -> None:
    refused(capsys, ["simulate", "--case", "1", "--harbor", "nope", "--out", "o.csv"], tmp_path,
            "nope: no such harbour file, nor a shipped harbour (paper, quay_moored, slip)")


def test_the_python_api_and_a_trained_run_take_the_name(tmp_path: Path, capsys, monkeypatch) -> None:
    from rlfd.envs import BerthingEnv

    monkeypatch.chdir(tmp_path)
    env = BerthingEnv(case=3, harbor="slip", backend="twin")
    assert env.harbor.name == json.loads((ROOT / "examples" / "harbors" / "slip.json").read_text())["name"]
    env.close()
    assert main([*TRAIN, "--harbor", "quay_moored", "--out", "run"]) == 0
    assert json.loads((tmp_path / "run" / "config.json").read_text())["harbor"] == "quay_moored"
    capsys.readouterr()
    monkeypatch.chdir(ROOT)  # evaluable from elsewhere
    assert main(["eval", str(tmp_path / "run"), "--quiet"]) == 0


# ---- 9: TensorBoard keeps runs apart ------------------------------------------------------------

def test_two_runs_logged_to_one_tensorboard_folder_get_a_subfolder_each(tmp_path: Path, capsys) -> None:
    pytest.importorskip("tensorboard")
    logs = tmp_path / "tb"
    (tmp_path / "a").mkdir()
    assert main([*TRAIN, "--out", str(tmp_path / "a" / "run"), "--tensorboard", str(logs)]) == 0
    assert main([*TRAIN, "--out", str(tmp_path / "b"), "--tensorboard", str(logs)]) == 0
    assert main([*TRAIN, "--out", str(tmp_path / "run"), "--tensorboard", str(logs)]) == 0  # the same name as a/run
    assert sorted(p.name for p in logs.iterdir()) == ["b_1", "run_1", "run_2"]
    assert all(any(p.glob("events.out.tfevents.*")) for p in logs.iterdir())
    assert main([*TRAIN[:6], "3", *TRAIN[7:], "--out", str(tmp_path / "run"), "--tensorboard", str(logs), "--resume"]) == 0
    assert sorted(p.name for p in logs.iterdir()) == ["b_1", "run_1", "run_2"]  # the resumed run continues its own
    capsys.readouterr()


# ---- 12: the exported FMU's descriptions are readable English with units -----------------------

def description_problem(text: str, unit: str) -> str | None:
    """What is wrong with a variable's description: empty, unbalanced parentheses, code fragments
    (``[0]``, ``mu(``, ``clip(``, ``_hat``, ``+-``, braces), or no ``in UNIT`` for a variable with a unit."""
    import re

    if not text or not text[0].isalpha():
        return "empty or not a sentence"
    depth = 0
    for ch in text:
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if depth < 0:
            return "unbalanced parentheses"
    if depth:
        return "unbalanced parentheses"
    fragment = re.search(r"[\[\]{}|]|\b(mu|clip)\(|_hat|\+-|_\(|\w\[\d", text)
    if fragment:
        return f"code fragment {fragment.group(0)!r}"
    if unit and f"in {unit.replace('.', ' ')}" not in text:
        return f"no unit (in {unit.replace('.', ' ')})"
    return None


@pytest.mark.parametrize("fmi_version, feedthrough, governor, estimate", [
    (2, False, 0.0873, False), (3, False, None, False), (2, True, None, False), (3, True, 0.0873, True),
])
def test_every_variable_of_an_exported_controller_has_a_readable_description(
        tmp_path: Path, fmi_version: int, feedthrough: bool, governor: float | None, estimate: bool) -> None:
    import torch
    from fmpy import read_model_description

    from fmu.task import BerthTask
    from rlfd.export.export import actor_to_fmu
    from rlfd.networks.nets import make_actor

    torch.manual_seed(0)
    path = actor_to_fmu(make_actor().eval(), BerthTask(), tmp_path / "c.fmu", {"algorithm": "random"},
                        feedthrough=feedthrough, fmi_version=fmi_version, governor=governor, governor_estimate=estimate)
    md = read_model_description(str(path))
    variables = [v for v in md.modelVariables if v.name != "time"]  # FMI 3's independent variable
    assert {"tau_u", "tau_r", "tau_u_max", "prev_tau_u"} <= {v.name for v in variables}
    problems = {v.name: (why, v.description) for v in variables
                if (why := description_problem(v.description or "", getattr(v, "unit", None) or ""))}
    assert problems == {}
    assert description_problem(md.description, "") is None


# ---- the eval JSON's names carry their units ----------------------------------------------------

def test_the_eval_json_has_unit_suffixed_names_beside_the_old_ones(capsys) -> None:
    import math

    from rlfd.evaluation.evaluate import RESULT_KEYS, UNIT_NAMES

    assert main(["eval", str(ROOT / "examples" / "pretrained" / "sgac-case1"), "--quiet"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert list(result) == list(RESULT_KEYS) and result["format_version"] == 2
    assert {"final_heading_error_deg", "max_yaw_rate_deg_s", "final_position_error_m", "final_speed_m_s",
            "max_speed_m_s", "heading_change_deg"} == set(UNIT_NAMES)
    assert result["final_heading_error_deg"] == pytest.approx(math.degrees(result["final_heading_error"]), rel=1e-12)
    for name in ("final_position_error", "final_speed", "max_yaw_rate", "max_speed", "heading_change"):
        assert result[name] == result[next(k for k, (old, _) in UNIT_NAMES.items() if old == name)]


def test_final_test_json_keeps_the_old_names_and_its_readers_work(tmp_path: Path, capsys) -> None:
    from rlfd.sweep.sweep_report import final_test

    assert main([*TRAIN, "--out", str(tmp_path / "run")]) == 0
    capsys.readouterr()
    actor = json.loads((tmp_path / "run" / "final_test.json").read_text())["actor"]
    assert actor["format_version"] == 2 and {"max_yaw_rate", "max_yaw_rate_deg_s", "final_heading_error"} <= set(actor)
    assert final_test(tmp_path / "run")["final"]["max_yaw_rate"] == actor["max_yaw_rate"]


# ---- docs/cli.md is generated from the parsers ---------------------------------------------------

def test_the_shipped_cli_page_equals_a_fresh_generation() -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location("cli_reference", ROOT / "scripts" / "cli_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert (ROOT / "docs" / "cli.md").read_text() == module.reference(), "run: python scripts/cli_reference.py"


# ---- 10: an exported .ssp runs as the system says in plain fmpy ----------------------------------

def test_the_fmpy_lines_of_docs_export_berth_from_the_exported_ssp(tmp_path: Path, capsys, monkeypatch) -> None:
    import contextlib
    import io
    import re
    import shutil

    pytest.importorskip("fmpy")
    shutil.copy(ROOT / "examples" / "systems" / "closed_loop.ssd", tmp_path / "closed_loop.ssd")
    monkeypatch.chdir(tmp_path)
    assert main(["export", str(ROOT / "examples" / "pretrained" / "sgac-governor-case1"), "--out", "controller.fmu"]) == 0
    assert main(["export-system", "closed_loop.ssd", "--format", "ssp", "--out", "ssp"]) == 0
    capsys.readouterr()
    from fmpy.ssp.simulation import simulate_ssp

    result = simulate_ssp("ssp/closed_loop.ssp", stop_time=150, step_size=1.0)  # no parameter_set
    assert abs(result["vessel.X"][-1] - 0.65) < 0.05 and abs(result["vessel.Y"][-1] - 1.0) < 0.05  # it ended at X = -11.5 m
    page = (ROOT / "docs" / "export.md").read_text()
    (snippet,) = re.findall(r"<!-- fmpy-example -->\n```python\n(.*?)```\n<!-- /fmpy-example -->", page, re.S)
    assert len(snippet.strip().splitlines()) == 3
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(snippet, "docs/export.md", "exec"), {})
    assert printed.getvalue() == "X = 0.65 m, Y = 1.01 m\n"
