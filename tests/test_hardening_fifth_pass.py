"""The fifth hostile pass (issue 31, docs/reliability.md; the harness is experiments/hostile_pass_5.py):
each test is a case that broke a promise (one line on stderr and exit status 2 for a user mistake,
nothing written outside --out, nothing good destroyed by a failed run, no hang, no silent wrong
result) on the code after the fourth pass, fixed at its root."""

from __future__ import annotations

import json
import os
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from test_hardening_second import _berth, _refused, traj_file  # noqa: F401 (a fixture)

PAPER = Path(__file__).resolve().parents[1] / "examples" / "harbors" / "paper.json"


@pytest.fixture
def deadline() -> Iterator[None]:
    """The test fails (instead of hanging the suite) when it outlives 20 s."""
    def expired(signum: int, frame: object) -> None:
        raise TimeoutError("hung for 20 s")
    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(20)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


# ---- a FIFO as an input is read without waiting for a writer ----------------------------------------

@pytest.mark.parametrize("flag", ["--harbor", "--actions"])
def test_a_fifo_nobody_writes_to_is_an_empty_input(flag: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str], deadline: None) -> None:
    monkeypatch.chdir(tmp_path)
    os.mkfifo(tmp_path / "in.json")  # the open waited for ever for a writer
    status, err = _berth(["simulate", "--case", "1", "--steps", "3", flag, "in.json", "--out", "o.csv"], capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1 and "in.json" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.json"]


def test_a_pipe_with_a_writer_is_still_read(tmp_path: Path) -> None:
    from fmu.files import read_text

    read, written = os.pipe()
    os.write(written, b"hello\n")
    os.close(written)
    assert read_text(f"/dev/fd/{read}", "test file") == "hello\n"
    os.close(read)


# ---- a JSON key given twice is refused, not read as its last value -------------------------------------

def test_a_harbour_key_given_twice_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    text = PAPER.read_text().rstrip().rstrip("}") + ', "redundancy_distance": 0.1}\n'  # silently 0.1
    (tmp_path / "h.json").write_text(text)
    line = _refused(["simulate", "--case", "1", "--steps", "3", "--harbor", "h.json", "--out", "o.csv"], tmp_path, capsys)
    assert "redundancy_distance" in line and "twice" in line


def test_a_disturbance_key_given_twice_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    spec = '{"current": {"speed": 0.01, "direction_deg": 0, "direction_deg": 180}}'
    line = _refused(["simulate", "--case", "1", "--steps", "3", "--disturbance", spec, "--out", "o.csv"], tmp_path, capsys)
    assert "direction_deg" in line


def test_json_without_twins_reads_as_before() -> None:
    from fmu.parsing import parse_json

    assert parse_json('{"a": {"b": [1, {"c": 2}]}, "d": 1.5}', "x") == json.loads('{"a": {"b": [1, {"c": 2}]}, "d": 1.5}')


# ---- an output that is a device, FIFO or socket is refused, never replaced -------------------------------

@pytest.mark.parametrize("kind", ["device", "fifo"])
def test_an_output_that_is_a_device_or_fifo_is_not_replaced(kind: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    import stat

    monkeypatch.chdir(tmp_path)
    target = tmp_path / "o.csv"
    if kind == "device":
        if os.geteuid() != 0:
            pytest.skip("mknod of a device needs root")
        os.mknod(target, 0o666 | stat.S_IFCHR, os.makedev(1, 3))  # /dev/null's device: replaced by a regular file
    else:
        os.mkfifo(target)
    status, err = _berth(["simulate", "--case", "1", "--steps", "3", "--out", "o.csv"], capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1 and "not a regular file" in err, err
    mode = os.lstat(target).st_mode
    assert stat.S_ISCHR(mode) if kind == "device" else stat.S_ISFIFO(mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.csv"]


# ---- a loop of symbolic links is one line ------------------------------------------------------------------

@pytest.mark.parametrize("argv", [["train", "--algo", "td3", "--case", "1", "--out", "loop", "--episodes", "2", "--seed", "0",
                                   "--backend", "twin", "--quiet"]])
def test_an_output_through_a_symlink_loop_is_one_line(argv: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture[str], traj_file: Path) -> None:
    import shutil

    monkeypatch.chdir(tmp_path)
    shutil.copy(traj_file, tmp_path / "t.csv")
    shutil.copy(traj_file.with_suffix(".json"), tmp_path / "t.json")
    (tmp_path / "loop").symlink_to("loop")  # Path.resolve() raised RuntimeError: a traceback
    status, err = _berth(argv, capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1 and "symbolic links" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["loop", "t.csv", "t.json"]


# ---- a checkpoint of another shape is one line, from train --resume and Model.load ---------------------------

@pytest.fixture(scope="module")
def two_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Two tiny td3 runs whose actors differ in shape (one observes the drift)."""
    import contextlib
    import io

    from rlfd.cli import main

    folder = tmp_path_factory.mktemp("runs")
    tiny = ["--episodes", "2", "--seed", "0", "--backend", "twin", "--warmup-steps", "50", "--batch-size", "16",
            "--checkpoint-every", "1", "--eval-every", "2", "--quiet"]
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["train", "--algo", "td3", "--case", "1", "--out", str(folder / "plain"), *tiny]) == 0
        assert main(["train", "--algo", "td3", "--case", "1", "--out", str(folder / "drift"), *tiny, "--observe-drift"]) == 0
    return folder / "plain", folder / "drift"


def _with_other_checkpoint(two_runs: tuple[Path, Path], tmp_path: Path) -> Path:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(two_runs[0], run)
    shutil.copy(two_runs[1] / "checkpoints/last.pt", run / "checkpoints/last.pt")
    return run


def test_resume_from_a_checkpoint_of_another_shape_is_one_line(two_runs: tuple[Path, Path], tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    """Another run's last.pt is refused by the settings it stores; one that stores this run's settings, by its
    weights (torch's size mismatches were several lines)."""
    from rlfd.runs.checkpoint import LAST, load_checkpoint, save_checkpoint

    monkeypatch.chdir(tmp_path)
    run = _with_other_checkpoint(two_runs, tmp_path)
    argv = ["train", "--algo", "td3", "--case", "1", "--out", "run", "--episodes", "3", "--seed", "0", "--backend", "twin",
            "--quiet", "--resume"]
    status, err = _berth(argv, capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert "in observe_drift (now false, trained with true)" in err
    save_checkpoint(run / LAST, {**load_checkpoint(run / LAST), "config": load_checkpoint(two_runs[0] / LAST)["config"]})
    status, err = _berth(argv, capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert "does not match this run" in err and "size mismatch" in err


def test_model_load_of_a_checkpoint_of_another_shape_is_a_user_error(two_runs: tuple[Path, Path], tmp_path: Path) -> None:
    from fmu.errors import UserError
    from rlfd.api import Model

    run = _with_other_checkpoint(two_runs, tmp_path)
    with pytest.raises(UserError, match="does not match this run"):  # was torch's RuntimeError
        Model.load(run)


# ---- a config.json whose algo is not a string is one line -----------------------------------------------------

@pytest.mark.parametrize("algo", [["td3"], {"name": "td3"}])
def test_a_config_algo_that_is_not_a_string_is_one_line(algo: object, two_runs: tuple[Path, Path], tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    monkeypatch.chdir(tmp_path)
    shutil.copytree(two_runs[0], tmp_path / "run")
    data = json.loads((tmp_path / "run/config.json").read_text())
    data["algo"] = algo  # TypeError: unhashable type
    (tmp_path / "run/config.json").write_text(json.dumps(data))
    assert "algo" in _refused(["eval", "run", "--quiet"], tmp_path, capsys)


# ---- the gym env's reset option reach is a number in [0, 1] -------------------------------------------------

@pytest.mark.parametrize("reach", [None, "0.5", float("nan"), -0.5, 2.0])
def test_a_reset_reach_that_is_not_a_number_in_0_1_is_a_user_error(reach: object) -> None:
    import gymnasium

    import rlfd  # noqa: F401 (registers the env)
    from fmu.errors import UserError

    env = gymnasium.make("USVBerthing-v0", backend="twin", starts="approach")
    with pytest.raises(UserError, match="reach"):  # None was float()'s TypeError; nan, -0.5 and 2 were taken silently
        env.reset(seed=0, options={"reach": reach})
    env.reset(seed=0, options={"reach": 0.5})
    env.close()


@pytest.mark.parametrize("existing", [False, True])
def test_an_interrupted_eval_traj_out_leaves_the_folder_as_it_was(existing: bool, tmp_path, monkeypatch) -> None:
    """The episodes of one `berth eval --traj-out DIR` are one group (docs/reliability.md): stopped at
    its second episode, DIR is as before, an older run's episodes kept and no new one beside them."""
    import rlfd.evaluation.evaluate as evaluate
    from rlfd.cli import main as berth

    run = Path(__file__).resolve().parent.parent / "examples" / "pretrained" / "sgac-governor-case1"
    out = tmp_path / "traj"
    if existing:
        out.mkdir()
        (out / "case1_episode001.csv").write_text("older\n")
        (out / "case1_episode001.json").write_text('{"format": "usv-berthing-trajectory"}\n')  # a sidecar's
    before = sorted((p.name, p.read_bytes()) for p in out.iterdir()) if existing else None
    real, calls = evaluate.run_episode, []

    def stopped(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(evaluate, "run_episode", stopped)
    assert berth(["eval", str(run), "--episodes", "3", "--traj-out", str(out), "--quiet"]) != 0  # Ctrl-C: 130
    if existing:
        assert sorted((p.name, p.read_bytes()) for p in out.iterdir()) == before
    else:
        assert not out.exists()
