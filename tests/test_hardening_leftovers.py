"""The leftovers of issue 31 (hardening) that earlier passes noted and left (docs/reliability.md): each test is
one of them, fixed at its root, and fails on the code before the fix.

1. stderr's informational lines (notes, warnings, outcomes, the final test) are one line whatever the names
   in them (``fmu.errors.note``);
2. a TensorBoard subfolder of a run name near 255 bytes stays a name the file system takes;
3. one function makes an output's folders (``fmu.files.new_folder``; ``fmu.fmi.build.created_folder`` is gone);
4. the co-simulation master's external inputs are finite real numbers (``Stepper.set_external``);
5. ``BatchedBerthingEnv.reset(states=...)`` takes finite real states of its shape only;
6. (experiments/hostile_pass_7.py: a sweep whose run fails ends with exit 1, docs/scaling.md);
7. nothing is written through a symbolic link to a folder inside a run directory.
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fmu.errors import UserError
from rlfd.cli import main

ROOT = Path(__file__).resolve().parents[1]
TRAIN = ["train", "--algo", "td3", "--case", "1", "--seed", "0", "--backend", "twin", "--quiet",
         "--warmup-steps", "50", "--batch-size", "16"]
HOSTILE = "r\x1b[2J\nrun\u2028x\r\t"  # a newline, a CR, a tab, an ANSI escape and U+2028 in a folder's name


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run of 2 episodes (with its checkpoint), trained once for the module."""
    run = tmp_path_factory.mktemp("trained") / "run"
    assert main([*TRAIN, "--episodes", "2", "--out", str(run)]) == 0
    return run


def copied(trained: Path, folder: Path, name: str = "run") -> Path:
    return Path(shutil.copytree(trained, folder / name))


def snapshot(folder: Path) -> dict[str, bytes | None]:
    """Every entry below ``folder``: its bytes, None for a folder."""
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


def refused(capsys: pytest.CaptureFixture[str], argv: list[str], says: str) -> str:
    """``berth ARGV`` ends with exit 2 and one stderr line holding ``says``."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and says in err, err
    return err


# ---- 1. stderr's informational lines are one line --------------------------------------------------------

def test_a_note_is_one_line_whatever_the_name_in_it(capsys: pytest.CaptureFixture[str]) -> None:
    from fmu.errors import note

    note(f"berth train: {HOSTILE}: no checkpoint yet")
    err = capsys.readouterr().err
    assert err == "berth train: r\\x1b[2J\\nrun\\u2028x\\r\\t: no checkpoint yet\n"
    written: list[str] = []
    note(f"done   {HOSTILE} (3 s)", written.append)  # a progress bar's write
    assert written == ["done   r\\x1b[2J\\nrun\\u2028x\\r\\t (3 s)"]


def test_the_resume_note_and_the_final_test_line_of_a_hostile_run_name_are_one_line_each(
        trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / HOSTILE
    run.mkdir()
    shutil.copy(trained / "config.json", run / "config.json")  # no checkpoint: the run starts again, with a note
    assert main([*TRAIN, "--episodes", "2", "--out", str(run), "--resume"]) == 0
    lines = capsys.readouterr().err.splitlines()  # before: the note was 3 lines and cleared the screen
    assert len(lines) == 2, lines
    assert lines[0].endswith("r\\x1b[2J\\nrun\\u2028x\\r\\t: no checkpoint yet (the run stopped before its first one); "
                             "starting it again from episode 0"), lines[0]
    assert lines[1].startswith("berth train: final test: 1 episode: "), lines[1]


def test_every_line_on_stderr_goes_through_note() -> None:
    """The notes, warnings and outcomes of every command (and their progress bars' lines): no print or bar
    write on stderr beside fmu.errors.note, which keeps a line one line. rlfd/__init__.py's excepthook prints
    ``berth: interrupted`` (a fixed name) while berth starts, before fmu is imported."""
    direct = re.compile(r"(print\(|\.write\()[^#\n]*file=sys\.stderr")
    found = [f"{path.relative_to(ROOT)}:{n}" for package in ("fmu", "rlfd", "visualization")
             for path in sorted((ROOT / package).rglob("*.py")) if path.name != "errors.py"
             and path.relative_to(ROOT).as_posix() != "rlfd/__init__.py"
             for n, line in enumerate(path.read_text().splitlines(), 1) if direct.search(line) and "note(" not in line
             and "``" not in line]  # not a docstring's ``print(file=sys.stderr)``
    assert not found, found
    simulate = (ROOT / "rlfd/commands/simulate_cmd.py").read_text()
    assert "file=sys.stderr" not in simulate and "note(f\"berth simulate: {case}" in simulate


# ---- 2. a TensorBoard subfolder stays within 255 bytes ---------------------------------------------------

def test_a_tensorboard_subfolder_of_a_long_run_name_is_at_most_255_bytes(tmp_path: Path) -> None:
    from rlfd.training.train import tensorboard_run

    logs, run = tmp_path / "tb", tmp_path / ("a" * 254)
    first = tensorboard_run(logs, run, resume=False)
    assert len(os.fsencode(first.name)) <= 255 and first.name.endswith("_1"), first.name  # was 256: ENAMETOOLONG
    first.mkdir(parents=True)
    assert tensorboard_run(logs, run, resume=True) == first  # a resumed run continues it
    second = tensorboard_run(logs, run, resume=False)
    assert second.name.endswith("_2") and len(os.fsencode(second.name)) <= 255
    for n in range(2, 11):
        (logs / tensorboard_run(logs, run, resume=False).name).mkdir()
    assert tensorboard_run(logs, run, resume=True).name.endswith("_10")
    assert tensorboard_run(logs, tmp_path / ("a" * 253), resume=False).name.endswith("_1")  # another name


def test_a_short_run_name_keeps_its_tensorboard_subfolders(tmp_path: Path) -> None:
    from rlfd.training.train import tensorboard_run

    logs = tmp_path / "tb"
    for name in ("run_1", "run_7", "run_x", "other_9", "run_2_3"):
        (logs / name).mkdir(parents=True)
    assert tensorboard_run(logs, tmp_path / "run", resume=False) == logs / "run_8"
    assert tensorboard_run(logs, tmp_path / "run", resume=True) == logs / "run_7"


def test_train_logs_a_long_run_name_for_tensorboard(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("tensorboard")
    run = tmp_path / ("a" * 254)
    assert main([*TRAIN, "--episodes", "1", "--out", str(run), "--tensorboard", str(tmp_path / "tb")]) == 0, \
        capsys.readouterr().err  # was exit 2: "aaa...: cannot write (File name too long)"
    (logged,) = (tmp_path / "tb").iterdir()
    assert logged.name.endswith("_1") and any(logged.iterdir())


# ---- 3. one function makes an output's folders -------------------------------------------------------------

def test_the_fmu_build_and_the_export_make_their_folders_with_new_folder(tmp_path: Path) -> None:
    import fmu.fmi.build as build
    from rlfd.export.output import _atomic_output

    assert not hasattr(build, "created_folder")  # fmu.files.new_folder is the one
    with pytest.raises(UserError, match=r"goes up \('\.\.'\) out of"):  # make_folder's check, now the export's too
        with _atomic_output(tmp_path / "new" / "sub" / ".." / "c.onnx", ".onnx") as partial:
            partial.write_bytes(b"x")
    assert not (tmp_path / "new").exists()  # it made new/sub only to leave it again
    with pytest.raises(RuntimeError):
        with _atomic_output(tmp_path / "a" / "b" / "c.onnx", ".onnx") as partial:
            partial.write_bytes(b"x")
            raise RuntimeError("failed")
    assert not (tmp_path / "a").exists()  # the folders it made go again
    with _atomic_output(tmp_path / "a" / "b" / "c.onnx", ".onnx") as partial:
        partial.write_bytes(b"x")
    assert (tmp_path / "a" / "b" / "c.onnx").read_bytes() == b"x"


# ---- 4. the master's external inputs are finite real numbers ---------------------------------------------

@pytest.fixture(scope="module")
def system() -> Iterator[Any]:
    from fmu.cosim.ssp import load_system

    master = load_system(ROOT / "examples" / "systems" / "vessel_harbor.ssd")
    yield master
    master.close()


@pytest.mark.parametrize("values", [np.array([0.5 + 1j, 0.0]), 0.5j, np.array(["0.5", "0"]), "0.5", None, [None, 0.0],
                                    [float("nan"), 0.0], float("inf"), [0.1, 0.2, 0.3], np.zeros((2, 2))])
def test_an_external_input_that_is_not_finite_real_numbers_is_refused(system: Any, values: Any) -> None:
    system.reset()
    handle = system.external_handle(["tau_u", "tau_r"])
    before = system.output(handle).copy()
    with pytest.raises(UserError, match="^external input tau_u, tau_r must be (2 finite|real) numbers"):
        system.set_external(handle, values)  # a complex's imaginary part was dropped, "0.5" read, None made NaN
    assert np.array_equal(system.output(handle), before)


def test_an_external_input_still_takes_numbers_one_for_all_or_one_each(system: Any) -> None:
    system.reset()
    handle = system.external_handle(["tau_u", "tau_r"])
    for values, want in ((0.25, [0.25, 0.25]), ([0.5, -0.5], [0.5, -0.5]), (np.float32(1), [1.0, 1.0]),
                         (np.array([1, 0]), [1.0, 0.0]), ([True, False], [1.0, 0.0])):
        system.set_external(handle, values)
        assert system.output(handle).tolist() == want


# ---- 5. the batched env's reset states -----------------------------------------------------------------------

@pytest.mark.parametrize("states", [[float("nan")] * 6, np.full((2, 6), np.inf), [[0.0] * 6, [0.0] * 5 + [np.nan]],
                                    np.zeros((3, 6)), np.zeros(5), "x", np.zeros(6, dtype=complex)])
def test_batched_reset_states_that_are_not_finite_numbers_of_its_shape_are_refused(states: Any) -> None:
    from rlfd.envs.batched import BatchedBerthingEnv

    env = BatchedBerthingEnv(2)
    with pytest.raises(UserError, match=r"^states must be"):
        env.reset(states=states)  # NaN ran NaN episodes; a wrong shape was numpy's broadcast error


def test_batched_reset_still_takes_one_state_for_all_or_one_each() -> None:
    from rlfd.envs.batched import BatchedBerthingEnv

    env = BatchedBerthingEnv(2)
    start = [0.1, 0.0, 0.0, 5.0, -3.0, 0.2]
    one, each = env.reset(states=start), env.reset(states=[start, start])
    assert np.array_equal(one, each) and np.array_equal(env.state, [start, start])
    assert np.array_equal(env.reset(), env.reset(states=env.harbor.start_state(1)))
    env.state[0, 0] = 9.0
    assert start[0] == 0.1  # a copy, not a view of the caller's states


# ---- 7. nothing is written through a link to a folder inside a run ----------------------------------------

def linked_out(run: Path, name: str, outside: Path) -> Path:
    """``run/name`` made a symbolic link to the empty folder ``outside`` (it takes what ``run/name`` held)."""
    outside.mkdir(exist_ok=True)
    link = run / name
    if link.is_dir():
        for entry in link.iterdir():
            shutil.move(str(entry), outside / entry.name)
        link.rmdir()
    link.symlink_to(outside, target_is_directory=True)
    return link


def test_resume_refuses_a_checkpoints_folder_that_is_a_link(trained: Path, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    run = copied(trained, tmp_path)
    link = linked_out(run, "checkpoints", tmp_path / "elsewhere")
    before, run_before = snapshot(tmp_path / "elsewhere"), snapshot(run)
    refused(capsys, [*TRAIN, "--episodes", "3", "--out", str(run), "--resume"], f"{link}: is a symbolic link inside {run}")
    assert snapshot(tmp_path / "elsewhere") == before  # last.pt and the snapshots were rewritten there
    assert snapshot(run) == run_before


def test_eval_refuses_trajectories_through_a_link_inside_the_run(trained: Path, tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    run = copied(trained, tmp_path)
    link = linked_out(run, "eval", tmp_path / "x")
    refused(capsys, ["eval", str(run), "--quiet", "--traj-out", str(link)], f"{link}: is a symbolic link inside {run}")
    assert not any((tmp_path / "x").iterdir())  # case1_episode000.csv and .json were written there
    refused(capsys, ["eval", str(run), "--quiet", "--traj-out", str(link / "deeper")], f"{link}: is a symbolic link")
    assert not any((tmp_path / "x").iterdir())


@pytest.mark.parametrize("argv", [["export", "RUN", "--format", "onnx", "--out", "LINK/c.onnx"],
                                  ["robustness", "RUN", "--out", "LINK", "--cases", "1", "--speeds", "0", "--directions", "1",
                                   "--quiet"],
                                  ["eval", "RUN", "--quiet", "--starts", "2", "--map", "LINK/m.png"]])
def test_export_robustness_and_eval_map_refuse_an_output_through_a_link_inside_the_run(
        trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    run = copied(trained, tmp_path)
    link = linked_out(run, "out", tmp_path / "x")
    argv = [str(link) + arg[4:] if arg.startswith("LINK") else str(run) if arg == "RUN" else arg for arg in argv]
    refused(capsys, argv, f"{link}: is a symbolic link inside {run}")
    assert not any((tmp_path / "x").iterdir())


def test_a_link_above_the_run_or_an_output_outside_it_is_the_users_own(trained: Path, tmp_path: Path) -> None:
    from fmu.files import check_no_link_inside

    run = copied(trained, tmp_path / "real")
    (tmp_path / "alias").symlink_to(tmp_path / "real", target_is_directory=True)
    outside = tmp_path / "mine"
    outside.mkdir()
    (tmp_path / "out-link").symlink_to(outside, target_is_directory=True)
    check_no_link_inside(tmp_path / "alias" / "run" / "eval", [run])  # the link is above the run
    check_no_link_inside(tmp_path / "out-link" / "eval", [run])  # the output is not in the run
    check_no_link_inside(run / "new" / "eval", [run])  # no link at all
    (run / "eval").symlink_to(outside, target_is_directory=True)
    for spelled in (run / "eval", tmp_path / "alias" / "run" / "eval" / "x", run / "checkpoints" / ".." / "eval"):
        with pytest.raises(UserError, match="is a symbolic link inside"):
            check_no_link_inside(spelled, [tmp_path / "alias" / "run"])


SWEEP = """title = "tiny"
algos = ["td3"]
cases = [1]
seeds = [0]
episodes = 2
backend = "twin"
run_dir = "{algo}-case{case}-seed{seed}"
[settings]
warmup_steps = 50
batch_size = 16
"""


@pytest.mark.parametrize("link", ["td3-case1-seed0", "td3-case1-seed0/checkpoints"])
def test_a_sweep_run_through_a_link_inside_the_sweep_folder_fails_and_writes_nothing_there(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], link: str) -> None:
    (tmp_path / "s.toml").write_text(SWEEP)
    out, outside = tmp_path / "o", tmp_path / "elsewhere"
    (out / link).parent.mkdir(parents=True)
    outside.mkdir()
    (out / link).symlink_to(outside, target_is_directory=True)
    assert main(["sweep", str(tmp_path / "s.toml"), "--out", str(out), "--quiet", "--workers", "1"]) == 1
    err = capsys.readouterr().err  # the sweep's status for a failed run (docs/scaling.md)
    assert f"berth sweep: failed: td3-case1-seed0: {out / link}: is a symbolic link inside {out}" in err, err
    assert not any(outside.iterdir())  # the run was trained there
