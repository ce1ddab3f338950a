"""The sixth hostile pass (issue 31, docs/reliability.md; the harness is experiments/hostile_pass_6.py):
each test is a case that broke a promise (one line on stderr and exit status 2 for a user mistake,
nothing written outside --out, nothing good destroyed) on the code after the fifth pass, fixed at its
root: names with control characters, names of 242-255 bytes, --out of '.' and '/', a sidecar over a
file that is none, a folder left by a refused --out, outputs of the wrong kind."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import pytest

from test_hardening_second import _berth, _copy_trajectory, _refused, traj_file  # noqa: F401 (a fixture)

ROOT = Path(__file__).resolve().parents[1]
PRETRAINED = ROOT / "examples" / "pretrained" / "sgac-case1"
SIMULATE = ["simulate", "--case", "1", "--steps", "3"]
TRAIN = ["train", "--algo", "td3", "--case", "1", "--episodes", "2", "--seed", "0", "--backend", "twin",
         "--warmup-steps", "50", "--batch-size", "16", "--checkpoint-every", "1", "--eval-every", "2", "--quiet"]
ODD = {"newline": ("a\nb", "a\\nb"), "cr": ("a\rb", "a\\rb"), "tab": ("a\tb", "a\\tb"),
       "ansi": ("a\x1b[31mred", "a\\x1b[31mred"), "line-separator": ("a\u2028b", "a\\u2028b"),
       "right-to-left": ("a\u202eb", "a\\u202eb")}


# ---- an error naming a file whose name holds a control character is still one line ------------------------

@pytest.mark.parametrize("odd, shown", ODD.values(), ids=ODD)
def test_an_error_naming_an_odd_file_is_one_line(odd: str, shown: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """`--harbor $'a\\nb.json'` printed the name as it is: two lines on stderr (a carriage return or an ANSI
    escape redrew the line)."""
    monkeypatch.chdir(tmp_path)
    line = _refused([*SIMULATE, f"--harbor={odd}.json", "--out", "o.csv"], tmp_path, capsys, f"{shown}.json: no such")
    assert odd not in line


@pytest.mark.parametrize("odd, shown", [ODD["newline"], ODD["cr"]])
def test_an_os_error_naming_an_odd_file_is_one_line(odd: str, shown: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """A name too long for the system (an OSError the CLI reports itself, not a UserError) holding a newline."""
    monkeypatch.chdir(tmp_path)
    _refused([*SIMULATE, f"--out={odd}{'y' * 300}.csv"], tmp_path, capsys, f"{shown}yyy")


def test_a_usage_error_naming_an_odd_argument_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _refused([*SIMULATE, "--out", "o.csv", "x\ny"], tmp_path, capsys, "unrecognized arguments: x\\ny")


def test_a_user_error_is_one_line_for_the_api_too() -> None:
    from fmu.errors import FMUError, UserError, one_line
    from rlfd.config import ConfigError

    assert one_line("plain: é, 'quoted' \\ back") == "plain: é, 'quoted' \\ back"
    assert str(UserError("a\nb\r\x1b[0m\x85\u2029.json: no such file")) == "a\\nb\\r\\x1b[0m\\x85\\u2029.json: no such file"
    assert str(FMUError("vessel", 1.0, "line one\nline two")) == "vessel at t=1 s: line one\\nline two"
    error = ConfigError("harbor", "a\nb.json: no such file")
    assert error.reason == "a\\nb.json: no such file" and "\n" not in str(error)


# ---- outputs with names of up to 255 bytes: the temporary beside them is short ----------------------------

@pytest.mark.parametrize("size", [242, 250, 255])
def test_an_output_of_a_long_name_is_written(size: int, tmp_path: Path) -> None:
    """The temporary beside NAME was ".NAME.<random>.tmp": 14 bytes more than NAME, over 255 from 242 on."""
    from fmu.files import atomic_output, atomic_write

    first, second = tmp_path / ("n" * (size - 4) + ".txt"), tmp_path / ("é" * ((size - 4) // 2) + ".bin")
    atomic_write(first, "text")
    with atomic_output(second) as partial:
        partial.write_bytes(b"bytes")
    assert first.read_text() == "text" and second.read_bytes() == b"bytes"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([first.name, second.name])


def test_commands_write_outputs_of_250_bytes(traj_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    _copy_trajectory(traj_file, tmp_path)
    page, trajectory = "p" * 245 + ".html", "t" * 246 + ".csv"  # the trajectory's sidecar: 251 bytes
    for argv in (["view", "t.csv", "--html", page], [*SIMULATE, "--out", trajectory]):
        status, err = _berth(argv, capsys)
        assert status == 0, err
    assert {page, trajectory, trajectory[:-4] + ".json"} <= {p.name for p in tmp_path.iterdir()}


@pytest.mark.parametrize("size", [250, 255])
def test_a_report_page_of_a_long_name_has_its_figures(size: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """The page's figure is named after it (PAGE_curves.png): 258 bytes for a page of 250; cut, with a hash."""
    from test_hardening_export_sweep import report_folder

    monkeypatch.chdir(tmp_path)
    report_folder(tmp_path)
    page = "p" * (size - 3) + ".md"
    status, err = _berth(["sweep", "s.toml", "--report", "runs", "--out", page], capsys)
    assert status == 0, err
    figures = sorted((tmp_path / "figures").iterdir())
    assert len(figures) == 1 and len(os.fsencode(figures[0].name)) <= 255 and figures[0].name.endswith("_curves.png")
    assert f"(figures/{figures[0].name})" in (tmp_path / page).read_text()


def test_a_bounded_name_is_the_name_where_it_fits() -> None:
    from fmu.names import bounded_name

    assert bounded_name("page", "_curves.png") == "page_curves.png"
    long_a, long_b = bounded_name("a" * 250 + "x", "_case1.png"), bounded_name("a" * 250 + "y", "_case1.png")
    assert long_a != long_b and all(len(os.fsencode(n)) == 255 and n.endswith("_case1.png") for n in (long_a, long_b))
    assert len(os.fsencode(bounded_name("é" * 200, ".png"))) <= 255


def test_a_killed_writers_temporary_of_a_long_name_is_still_cleared(tmp_path: Path) -> None:
    from fmu.files import TEMP_SUFFIX, remove_stale_temporaries, temporary_prefix

    name = "m" * 255
    stale = [tempfile.mkstemp(dir=tmp_path, prefix=temporary_prefix(tmp_path / n), suffix=TEMP_SUFFIX)
             for n in (name, "metrics.csv")]
    for fd, _ in stale:
        os.close(fd)
    assert all(len(os.fsencode(Path(p).name)) < 80 for _, p in stale)
    (tmp_path / "keep.csv").write_text("x")
    assert remove_stale_temporaries(tmp_path) == 2
    assert [p.name for p in tmp_path.iterdir()] == ["keep.csv"]


# ---- simulate --out of a folder ('.', '/') -------------------------------------------------------------

@pytest.mark.parametrize("out", [".", "./", "/", "..", "../sub"])
def test_simulate_out_of_a_folder_is_one_line(out: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    """`berth simulate --out .` (or /) was a traceback: Path('.').with_suffix has no name to work on."""
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path / "sub")
    root_before = sorted(os.listdir("/"))
    _refused([*SIMULATE, "--out", out], tmp_path, capsys, f"{out.rstrip('/') or '/'}")
    assert sorted(os.listdir("/")) == root_before


def test_plot_of_the_current_folder_is_a_run_or_trajectories(traj_file: Path, tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    """`berth plot . --out figs` in a folder of trajectories was a traceback (the sidecar of '.')."""
    monkeypatch.chdir(tmp_path)
    _copy_trajectory(traj_file, tmp_path)
    status, err = _berth(["plot", ".", "--out", "figs"], capsys)
    assert status == 0, err
    assert (tmp_path / "figs" / "harbor_plane.png").is_file()


# ---- the sidecar of a trajectory never replaces a file that is not a sidecar --------------------------------

@pytest.mark.parametrize("content", [(ROOT / "examples" / "harbors" / "slip.json").read_text(), "{", "",
                                     '{"format": "usv-berthing-harbor"}', "[1, 2]"])
def test_simulate_does_not_write_its_sidecar_over_another_file(content: str, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    """`berth simulate --out examples/harbors/slip.csv` replaced the shipped harbour slip.json with its sidecar."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "slip.json").write_text(content)
    _refused([*SIMULATE, "--out", "slip.csv"], tmp_path, capsys, "--out: slip.csv: its sidecar slip.json")
    assert (tmp_path / "slip.json").read_text() == content


def test_simulate_replaces_an_earlier_trajectory_and_its_sidecar(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    for steps in ("3", "4"):
        status, err = _berth([*SIMULATE[:-1], steps, "--out", "t.csv"], capsys)
        assert status == 0, err
    assert json.loads((tmp_path / "t.json").read_text())["outcome"]["steps"] == 4


# ---- a refused --out leaves no folder it made -----------------------------------------------------------------

@pytest.mark.parametrize("argv", [TRAIN, ["plot", "t.csv"]], ids=["train", "plot"])
@pytest.mark.parametrize("out", ["sub/..", "a/b/../.."])
def test_an_out_going_up_from_a_missing_folder_makes_nothing(argv: list[str], out: str, traj_file: Path, tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    """`berth train --out sub/..` made sub/ and then failed on sub/.. (it exists: '.'); it left sub/."""
    monkeypatch.chdir(tmp_path)
    _copy_trajectory(traj_file, tmp_path)
    _refused([*argv, "--out", out], tmp_path, capsys, f"{out}: goes up ('..')")


def test_a_run_stopped_before_its_first_checkpoint_leaves_no_parent_it_made(tmp_path: Path,
                                                                            monkeypatch: pytest.MonkeyPatch,
                                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """Ctrl-C before the first checkpoint removed the run directory but not the parents it made with it."""
    import rlfd.training.train as training

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(training, "write_run_dir", interrupted)
    status, err = _berth([*TRAIN, "--out", "a/b/run"], capsys)
    assert status == 130, err
    assert list(tmp_path.iterdir()) == []


def test_make_folder_removes_what_it_made_when_a_mkdir_fails(tmp_path: Path) -> None:
    from fmu.files import make_folder

    (tmp_path / "file").write_text("x")
    with pytest.raises(FileExistsError):
        make_folder(tmp_path / "file")
    with pytest.raises(FileExistsError):
        make_folder(tmp_path, exist_ok=False)
    with pytest.raises(OSError):  # "made" is made, its child's name is too long: "made" goes again
        make_folder(tmp_path / "made" / ("z" * 300))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    assert make_folder(tmp_path / "new" / "deeper") == tmp_path / "new" and make_folder(tmp_path / "new") is None


# ---- view --html writes a page, eval --traj-out only into a folder of trajectories ---------------------------

@pytest.mark.parametrize("target", ["README.md", "metrics.csv", "page"])
def test_view_html_must_be_an_html_file(target: str, traj_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    """`berth view RUN --html RUN/README.md` replaced the run's README with the viewer page."""
    monkeypatch.chdir(tmp_path)
    _copy_trajectory(traj_file, tmp_path)
    (tmp_path / "README.md").write_text("notes\n")
    _refused(["view", "t.csv", "--html", target], tmp_path, capsys, f"--html: {target}: the viewer page's name must end in .html")


def test_view_html_may_end_in_htm(traj_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    _copy_trajectory(traj_file, tmp_path)
    status, err = _berth(["view", "t.csv", "--html", "v.HTM"], capsys)
    assert status == 0 and (tmp_path / "v.HTM").read_bytes().startswith(b"<!DOCTYPE html>"), err


@pytest.mark.parametrize("folder", [".", "checkpoints", ".."], ids=["the-run", "its-checkpoints", "the-runs-folder"])
def test_eval_traj_out_refuses_a_folder_of_other_files(folder: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    """`berth eval RUN --traj-out RUN` (or RUN/checkpoints, or examples/pretrained) filled it with episode files."""
    run = tmp_path / "runs" / "run"
    shutil.copytree(PRETRAINED, run)
    monkeypatch.chdir(run)
    _refused(["eval", str(run), "--quiet", "--traj-out", folder], tmp_path, capsys,
             f"--traj-out: {folder}: holds ")


def test_eval_traj_out_refuses_a_folder_with_a_symbolic_link(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "case1_episode000.csv").symlink_to(PRETRAINED / "metrics.csv")
    _refused(["eval", str(PRETRAINED), "--quiet", "--traj-out", str(tmp_path / "o")], tmp_path, capsys,
             "holds case1_episode000.csv")


def test_eval_traj_out_rewrites_an_earlier_one(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The shipped eval/ folders are earlier --traj-out outputs: evaluating into one again is allowed."""
    from rlfd.evaluation.evaluate import check_traj_out

    for shipped in sorted((ROOT / "examples" / "pretrained").glob("*/eval")):
        check_traj_out(shipped)
    out = tmp_path / "eval"
    shutil.copytree(PRETRAINED / "eval", out)
    (out / ".case1_episode000.csv.k3_x9.tmp").write_text("a killed writer's")
    status, err = _berth(["eval", str(PRETRAINED), "--quiet", "--traj-out", str(out)], capsys)
    assert status == 0, err
    assert (out / "case1_episode000.csv").read_bytes() == (PRETRAINED / "eval" / "case1_episode000.csv").read_bytes()
