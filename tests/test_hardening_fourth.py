"""The third hostile pass's open judgement calls, closed as defects (issue 31, docs/reliability.md):
unbounded test episodes, runs written into other runs, Python-only number spellings, output files
whose folder is made silently, inputs broadcast by numpy, a compiler that hangs, and the viewer's
subnet-directed broadcast address. Each test failed on the code after the third pass."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fmu.errors import UserError
from refusals import assert_one_line
from rlfd.cli import main
from test_bad_input import _snapshot
from test_hardening_second import _berth, _refused, traj_file  # noqa: F401 (fixtures)


# ---- 1. a count of test episodes is bounded (rlfd.config.MAX_TEST_EPISODES) -------------------------

def _no_episode(*args: object, **kwargs: object) -> None:
    raise AssertionError("a test episode ran: the count was not refused first")


def test_eval_refuses_more_episodes_than_the_bound_before_any_runs(tiny_run: Path, tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """`berth eval RUN --episodes 100000000000` started the episodes: it would have run for ever."""
    import rlfd.evaluation.evaluate

    monkeypatch.setattr(rlfd.evaluation.evaluate, "run_episode", _no_episode)
    line = _refused(["eval", str(tiny_run), "--quiet", "--episodes", "100000000000"], tiny_run, capsys, "--episodes: ")
    assert "100,000" in line


def test_model_evaluate_has_the_same_bound(monkeypatch: pytest.MonkeyPatch) -> None:
    import rlfd.envs.episode
    from rlfd.api import TD3
    from rlfd.config import MAX_TEST_EPISODES
    from rlfd.envs.berthing import BerthingEnv

    monkeypatch.setattr(rlfd.envs.episode, "run_episode", _no_episode)
    with pytest.raises(UserError, match="100,000"):
        TD3(BerthingEnv(case=1, backend="twin"), warmup_steps=50, batch_size=16).evaluate(MAX_TEST_EPISODES + 1)


def test_the_evaluations_of_training_have_the_same_bound() -> None:
    """`berth train --eval-episodes 100000000000` was accepted: its first evaluation never ended."""
    from rlfd.config import ConfigError, make_config

    with pytest.raises(ConfigError, match="eval_episodes"):
        make_config("td3", case=1, episodes=1, seed=0, eval_episodes=10**11)


def test_the_pose_count_and_the_cells_share_the_bound() -> None:
    from rlfd.config import MAX_TEST_EPISODES
    from rlfd.evaluation.pose_test import MAX_POSES
    from rlfd.evaluation.robustness import MAX_CELLS

    assert MAX_POSES == MAX_CELLS == MAX_TEST_EPISODES


# ---- 2. and 5. a run is never written inside another run directory ----------------------------------

@pytest.mark.parametrize("inside", ["eval", "checkpoints", "a/b"])
def test_train_refuses_an_out_inside_a_run_directory(inside: str, tiny_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`berth train --out RUN/eval` trained a second run among the first one's files."""
    (tiny_run / "eval").mkdir(exist_ok=True)
    _refused(["train", "--algo", "td3", "--case", "1", "--episodes", "1", "--seed", "0", "--backend", "twin", "--quiet",
              "--out", str(tiny_run / inside)], tiny_run, capsys, f"is inside the run directory {tiny_run.resolve()}")


def test_train_refuses_an_out_inside_a_run_directory_through_a_link(tiny_run: Path, tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "link").symlink_to(tiny_run)
    _refused(["train", "--algo", "td3", "--case", "1", "--episodes", "1", "--seed", "0", "--backend", "twin", "--quiet",
              "--out", str(tmp_path / "link" / "new")], tiny_run, capsys, "is inside the run directory")


@pytest.mark.parametrize("target", ["sub", "sub.zip", "eval/deeper", "."])
def test_model_save_refuses_a_path_inside_or_over_a_train_run(target: str, tiny_run: Path) -> None:
    """Model.save(RUN/sub) and Model.save(RUN) wrote config.json and last.pt among another run's files
    (over its config and checkpoint for RUN itself, its metrics.csv left beside them)."""
    from rlfd.api import TD3
    from rlfd.envs.berthing import BerthingEnv

    before = _snapshot(tiny_run)
    model = TD3(BerthingEnv(case=1, backend="twin"), warmup_steps=50, batch_size=16)
    with pytest.raises(UserError, match="is inside the run directory|which a saved model does not"):
        model.save(tiny_run / target if target != "." else tiny_run)
    assert _snapshot(tiny_run) == before


def test_model_save_still_replaces_an_earlier_save(tmp_path: Path) -> None:
    from rlfd.api import TD3
    from rlfd.envs.berthing import BerthingEnv

    model = TD3(BerthingEnv(case=1, backend="twin"), warmup_steps=50, batch_size=16)
    model.save(tmp_path / "m")
    assert model.save(tmp_path / "m") == tmp_path / "m" and (tmp_path / "m" / "config.json").is_file()


# ---- 3. numbers are decimals, not Python's spellings ---------------------------------------------

@pytest.mark.parametrize("text", ["1_0", "inf", "-Infinity", "nan", "1e400", "\u0661", "0x10", ""])
def test_parse_number_refuses_what_only_python_reads(text: str) -> None:
    from fmu.parsing import parse_number

    with pytest.raises(ValueError):
        parse_number(text)


@pytest.mark.parametrize("text, value", [("10", 10.0), (" -1.5 ", -1.5), (".5", 0.5), ("5.", 5.0), ("2E3", 2000.0)])
def test_parse_number_reads_decimals_as_before(text: str, value: float) -> None:
    from fmu.parsing import parse_number

    assert parse_number(text) == float(text) == value


def test_parse_number_of_integers() -> None:
    from fmu.parsing import parse_number

    assert parse_number(" 3", int) == 3
    for text in ("1_0", "1.0", "1e1"):
        with pytest.raises(ValueError):
            parse_number(text, int)


@pytest.mark.parametrize("argv, says", [
    (["simulate", "--start", "1_0,5,180", "--steps", "2", "--out", "t.csv"], "--start: must be X,Y,PSI_DEG (three finite decimal"),
    (["simulate", "--start", "10,5,infinity", "--steps", "2", "--out", "t.csv"], "--start: must be X,Y,PSI_DEG (three finite"),
    (["simulate", "--case", "1", "--actions", "a.csv", "--out", "t.csv"], "a.csv: line 2: '0_5,0' is not two decimal numbers"),
])
def test_a_python_only_number_on_the_command_line_is_one_line(argv: list[str], says: str, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    """`--start 1_0,2,270` started at X = 10 (float() reads underscores); an actions file's 0_5 was 5."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a.csv").write_text("tau_u,tau_r\n0_5,0\n")
    _refused(argv, tmp_path, capsys, says)


def test_robustness_lists_refuse_underscores(tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`berth robustness --speeds 1_0` tested at 10 %."""
    _refused(["robustness", str(tiny_run), "--out", str(tmp_path / "o"), "--speeds", "1_0", "--quiet"], tmp_path, capsys,
             "--speeds: ")


def test_a_pose_file_refuses_underscores(tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    poses = tmp_path / "p.csv"
    poses.write_text("X,Y,psi_deg\n1_0,5,180\n")
    _refused(["eval", str(tiny_run), "--starts", str(poses), "--quiet"], tmp_path, capsys, "p.csv: line 2: not a number")


# ---- 4. the folder of an output file must exist (fmu.files.check_output_file) -------------------------

@pytest.mark.parametrize("mode, name", [("--html", "v.html"), ("--video", "v.gif")])
def test_view_refuses_a_missing_folder_for_its_file(mode: str, name: str, traj_file: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """`berth view --html no/v.html` made no/, where `berth simulate --out no/t.csv` refuses it."""
    _refused(["view", str(traj_file), mode, str(tmp_path / "no" / name)], tmp_path, capsys,
             f"{mode}: {tmp_path / 'no' / name}: the folder {tmp_path / 'no'} does not exist")


# ---- 6. set_inputs takes one value per input ---------------------------------------------------------

SHAPES = {"one": lambda n: (1,), "one-more": lambda n: (n + 1,), "column": lambda n: (n, 1), "scalar": lambda n: ()}


@pytest.mark.parametrize("fmi_version", [2, 3])
@pytest.mark.parametrize("shape", SHAPES)
def test_set_inputs_refuses_another_shape(fmi_version: int, shape: str, vessel_fmu_path: Path,
                                          tmp_path_factory: pytest.TempPathFactory) -> None:
    """A 1-element array was broadcast to every input by np.copyto (or extra values dropped)."""
    from fmu.fmi.runtime import FMUInstance
    from fmu.fmi.runtime3 import FMU3Instance

    if fmi_version == 2:
        instance = FMUInstance(vessel_fmu_path)
    else:
        from fmu.fmi.models import build_vessel_fmu

        instance = FMU3Instance(build_vessel_fmu(tmp_path_factory.mktemp("v3"), use_cache=True, fmi_version=3))
    try:
        instance.setup(0.0)
        n = len(instance.input_names)
        with pytest.raises(UserError, match=rf"set_inputs takes {n} values.*shape \("):
            instance.set_inputs(np.zeros(SHAPES[shape](n)))
        instance.set_inputs(np.zeros(n))  # the right shape still steps
        instance.do_step(0.0, 1.0)
    finally:
        instance.free()


# ---- 7. a compiler that hangs ends in one line ---------------------------------------------------------

def test_a_hanging_compiler_is_stopped_in_one_line(tmp_path: Path) -> None:
    """`CC=<a compiler that hangs> berth fmu build` waited for ever."""
    compiler = tmp_path / "hang-cc"
    compiler.write_text("#!/bin/sh\nsleep 600\n")
    compiler.chmod(0o755)
    env = {**os.environ, "CC": str(compiler), "USV_BERTHING_CC_TIMEOUT": "1", "USV_BERTHING_CACHE": str(tmp_path / "cache")}
    try:
        done = subprocess.run([sys.executable, "-m", "rlfd.cli", "fmu", "build", "--out", str(tmp_path / "out")], env=env,
                              capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail("berth fmu build hung with a compiler that hangs")
    assert_one_line(done.returncode, done.stderr, f"C compiler {compiler} did not finish Vessel within 1 s",
                    not (tmp_path / "out").exists())


@pytest.mark.parametrize("value", ["0", "-5", "soon", "1_0"])
def test_a_bad_compile_timeout_is_one_line(value: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from fmu.fmi.compiler import compile_timeout

    monkeypatch.setenv("USV_BERTHING_CC_TIMEOUT", value)
    with pytest.raises(UserError, match="USV_BERTHING_CC_TIMEOUT: must be a number of seconds"):
        compile_timeout()


# ---- 8. the viewer refuses a subnet-directed broadcast address ----------------------------------------

def _broadcast_addresses() -> list[str]:
    """The broadcast address of each IPv4 interface but the loopback (``ip -o -4 addr``)."""
    if shutil.which("ip") is None:
        return []
    out = subprocess.run(["ip", "-o", "-4", "addr"], capture_output=True, text=True, timeout=10).stdout
    return [m.group(2) for m in re.finditer(r"^\d+:\s+(\S+)\s+inet \S+ brd (\S+)", out, re.M) if m.group(1) != "lo"]


def test_serve_refuses_the_broadcast_address_of_an_interface() -> None:
    """10.x.y.255 of a /24 on this machine: Linux lets a server bind to it and no browser can reach it."""
    from visualization.playback import check_listen_address

    addresses = _broadcast_addresses()
    if not addresses:
        pytest.skip("no IPv4 interface with a broadcast address but lo")
    for address in addresses:
        with pytest.raises(UserError, match="not an address"):
            check_listen_address(address, 7000)


@pytest.mark.parametrize("argv, flag", [
    (["train", "--algo", "sgac", "--case", "1", "--seed", "0", "--episodes", "1_0"], "--episodes"),
    (["train", "--algo", "sgac", "--case", "1", "--seed", "0", "--episodes", "2", "--horizon", "1_0"], "--horizon"),
    (["train", "--algo", "sgac", "--case", "1", "--seed", "0", "--episodes", "2", "--gamma", "0_9"], "--gamma"),
    (["train", "--algo", "sgac", "--case", "1", "--seed", "0", "--episodes", "2", "--lr", "nan"], "--lr"),
    (["eval", "RUN", "--episodes", "1_0"], "--episodes"),
    (["view", "t.csv", "--speed", "1_0"], "--speed"),
    (["sweep", "s.toml", "--workers", "\u0661"], "--workers"),
    (["simulate", "--case", "1_0"], "--case"),
])
def test_every_numeric_flag_reads_a_decimal_only(argv: list[str], flag: str, tmp_path, capsys) -> None:
    """argparse's int()/float() read '1_0' as 10 and '١' as 1: each flag goes through fmu.parsing.parse_number."""
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as stop:  # argparse's own refusal: exit status 2, one line
        main([*argv, "--out", str(out)] if argv[0] == "train" else argv)
    line = assert_one_line(stop.value.code, capsys.readouterr().err, flag, unchanged=not out.exists())
    assert "not a decimal number" in line
