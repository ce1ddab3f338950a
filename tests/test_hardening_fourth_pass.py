"""The fourth hostile pass (issue 31, docs/reliability.md; the harness is experiments/hostile_pass_4.py):
each test is a case that broke a promise (one line on stderr and exit status 2 for a user mistake,
nothing written outside --out, nothing good destroyed by a failed run, no hang, no silent wrong
result) on the code after the third pass, fixed at its root."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from test_bad_input import _snapshot
from test_hardening_second import _berth, _refused


# ---- a group of outputs is renamed only when every member is synced -----------------------------

def _failing_fsync(monkeypatch: pytest.MonkeyPatch, nth: int) -> None:
    """os.fsync fails with ENOSPC on its ``nth`` call (a full disk seen at the sync, as delayed allocation does)."""
    real, calls = os.fsync, [0]

    def fsync(fd: int) -> None:
        calls[0] += 1
        if calls[0] == nth:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(fd)
    monkeypatch.setattr(os, "fsync", fsync)


def _count_fsyncs(monkeypatch: pytest.MonkeyPatch, run) -> int:
    real, calls = os.fsync, [0]

    def fsync(fd: int) -> None:
        calls[0] += 1
        real(fd)
    with monkeypatch.context() as m:
        m.setattr(os, "fsync", fsync)
        run()
    return calls[0]


@pytest.mark.parametrize("argv_of", [
    lambda: ["simulate", "--case", "2", "--steps", "4", "--out", "o.csv"],
    lambda: ["plot", "o.csv", "p.csv", "--out", "figs"],
], ids=["trajectory-and-sidecar", "figures"])
def test_a_full_disk_at_any_sync_leaves_the_whole_group_as_it_was(argv_of, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """A trajectory and its sidecar (and a command's figures) were each synced and renamed in turn
    (nested fmu.files.atomic_output): ENOSPC at the CSV's sync came after the sidecar was renamed,
    so a failed `berth simulate` left the old CSV with the new run's sidecar."""
    monkeypatch.chdir(tmp_path)
    for name, case in (("o.csv", "1"), ("p.csv", "3")):
        assert _berth(["simulate", "--case", case, "--steps", "3", "--out", name], capsys)[0] == 0
    assert _berth(["plot", "o.csv", "--out", "figs"], capsys)[0] == 0
    argv = argv_of()
    scratch = tmp_path / "count"
    scratch.mkdir()
    for name in ("o.csv", "o.json", "p.csv", "p.json"):
        (scratch / name).write_bytes((tmp_path / name).read_bytes())
    monkeypatch.chdir(scratch)
    syncs = _count_fsyncs(monkeypatch, lambda: _berth(argv, capsys))
    monkeypatch.chdir(tmp_path)
    assert syncs >= 2
    for nth in range(1, syncs + 1):
        with monkeypatch.context() as m:
            _failing_fsync(m, nth)
            _refused(argv, tmp_path, capsys, "no space left on device")


# ---- numbers on the command line -----------------------------------------------------------------

@pytest.mark.parametrize("argv", [
    ["simulate", "--case", "1", "--steps", "\u0661", "--out", "o.csv"],  # Arabic-Indic one: int() reads 1
    ["simulate", "--case", "\uff11", "--steps", "2", "--out", "o.csv"],  # full-width one
    ["simulate", "--case", "1", "--steps", "1_0", "--out", "o.csv"],  # int() reads 10
    ["view", "t.csv", "--html", "o.html", "--speed", "1_0"],
    ["plot", "t.csv", "--out", "o", "--hull-every", "\u0663"],
    ["train", "--algo", "td3", "--case", "1", "--episodes", "2", "--seed", "0", "--out", "r", "--lr", "1_0e-3"],
    ["train", "--algo", "td3", "--case", "1", "--episodes", "\u0662", "--seed", "0", "--out", "r"],
], ids=lambda argv: f"{argv[0]}-{argv[-1].encode('unicode_escape').decode()}")
def test_a_number_flag_takes_ascii_digits_only(argv: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """argparse's type=int and type=float are Python's int() and float(): `--steps ١` ran 1 step,
    `--case １` case 1, `--lr 1_0e-3` a learning rate of 0.01, silently (fmu.parsing.int_flag, float_flag)."""
    monkeypatch.chdir(tmp_path)
    _refused(argv, tmp_path, capsys, "not a decimal number")


def test_a_simulation_seed_is_one_its_sidecar_can_hold(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """`berth simulate --seed 99...9` (40 digits) wrote a sidecar that berth plot and view then refused
    (integers of over 19 digits); the seed has a run's range, [0, 2**32 - 1] (fmu.task.MAX_SEED)."""
    monkeypatch.chdir(tmp_path)
    _refused(["simulate", "--case", "1", "--steps", "2", "--seed", "9" * 40, "--out", "o.csv"], tmp_path, capsys,
             "--seed: must be a whole number in [0, 4294967295]")
    assert _berth(["simulate", "--case", "1", "--steps", "2", "--seed", str(2**32 - 1), "--out", "o.csv"], capsys)[0] == 0


# ---- settings a run's files can hold -------------------------------------------------------------

TINY = ["--episodes", "2", "--seed", "0", "--backend", "twin", "--warmup-steps", "50", "--batch-size", "16", "--quiet"]


@pytest.mark.parametrize("flags, says", [
    (["--noise-clip", "1e308"], "--noise-clip: must be within"),  # a RuntimeError traceback from torch (float overflow)
    (["--termination-penalty=-1e39"], "--termination-penalty: must be within"),  # -inf in the float32 replay buffer
    (["--episodes", str(2**63)], "--episodes: must be within"),  # config.json that no reader of ours takes back
])
def test_a_setting_must_fit_the_run_that_holds_it(flags: list[str], says: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """rlfd.config checked numbers for finiteness only: 1e308 overflowed torch's float32, and an
    integer of 20 digits was written into config.json, which fmu.files.read_json (at most 19 digits)
    then refused in berth eval, --resume and the sweep's --status."""
    monkeypatch.chdir(tmp_path)
    _refused(["train", "--algo", "td3", "--case", "1", "--out", "r", *TINY, *flags], tmp_path, capsys, says)


def test_a_sweep_of_more_episodes_than_config_json_holds_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """`berth sweep s.toml --set episodes=9223372036854775808` started a run that would never end, with
    a config.json its own --status could not read."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text('algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n')
    _refused(["sweep", "s.toml", "--out", "o", "--quiet", "--set", f"episodes={2**63}"], tmp_path, capsys,
             "episodes: must be within")


# ---- files that cannot end, and names that are not UTF-8 -----------------------------------------

def test_an_actions_file_that_never_ends_is_refused_at_the_size_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """read_actions read its file with csv.reader alone: `--actions /dev/zero` (or any endless stream)
    was read into memory for ever. It reads through fmu.files.read_text now, with its size limit."""
    (tmp_path / "a.csv").symlink_to("/dev/zero")  # beside the folder compared (_snapshot would read it)
    (tmp_path / "w").mkdir()
    monkeypatch.chdir(tmp_path / "w")
    _refused(["simulate", "--case", "1", "--steps", "3", "--actions", "../a.csv", "--out", "o.csv"], tmp_path / "w",
             capsys, "more than the limit")


NOT_UTF8 = os.fsdecode(b"caf\xe9")  # a Latin-1 folder name, as Python holds it (a lone surrogate)


def test_a_sweep_report_in_a_folder_whose_name_is_not_utf8(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    """The page quotes the runs' folders: a name that is not UTF-8 ended `berth sweep --report` in a
    UnicodeEncodeError traceback; it shows as U+FFFD (fmu.names.shown_text), as on the figures."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text('algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n'
                                     "[settings]\nwarmup_steps = 50\nbatch_size = 16\n")
    assert _berth(["sweep", "s.toml", "--out", NOT_UTF8, "--quiet", "--workers", "1"], capsys)[0] == 0
    status, err = _berth(["sweep", "s.toml", "--report", NOT_UTF8, "--out", "page.md"], capsys)
    assert status == 0 and "Traceback" not in err, err
    assert "caf\ufffd" in (tmp_path / "page.md").read_text(encoding="utf-8")


def test_a_system_in_a_folder_whose_name_is_not_utf8_is_exported(vessel_fmu_path: Path, tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """lxml takes a base URL of UTF-8 only: every .ssd below a folder named in Latin-1 was refused as
    'not well-formed XML (utf-8 codec can't encode ...)'."""
    import shutil

    monkeypatch.chdir(tmp_path)
    folder = tmp_path / NOT_UTF8
    folder.mkdir()
    ssd = (Path(__file__).parent.parent / "examples" / "systems" / "vessel_harbor.ssd").read_text()
    shutil.copy(vessel_fmu_path, folder / "vessel.fmu")
    (folder / "s.ssd").write_text(ssd.replace('source="usv-berthing:vessel"', 'source="vessel.fmu"'))
    status, err = _berth(["export-system", f"{NOT_UTF8}/s.ssd", "--out", "o"], capsys)
    assert status == 0, err
    assert (tmp_path / "o" / "SystemStructure.ssd").is_file()


# ---- a full disk outside --out ---------------------------------------------------------------------

def test_a_full_disk_in_a_scratch_folder_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """`berth export` compiles in a scratch folder of $TMPDIR: ENOSPC when making it (os.mkdir) was
    not any writer's error and ended in a traceback. rlfd.cli.main takes a full disk (ENOSPC, EDQUOT)
    from anywhere as one line, as it did a name too long for the system."""
    import tempfile

    monkeypatch.chdir(tmp_path)

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert _berth(["train", "--algo", "td3", "--case", "1", "--out", "run", *TINY], capsys)[0] == 0
    before = _snapshot(tmp_path)
    monkeypatch.setattr(tempfile, "mkdtemp", full)
    status, err = _berth(["export", "run", "--out", "c.fmu"], capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1 and "No space left on device" in err, err
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize("cell", ["\u0661", "0_1", "\uff10.5"])
def test_a_number_in_an_actions_file_is_written_in_ascii(cell: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """float() read an Arabic-Indic ١ in an actions CSV as full thrust, silently (fmu.parsing.parse_number,
    also behind the pose files and the number flags)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a.csv").write_text(f"tau_u,tau_r\n{cell},0\n")
    _refused(["simulate", "--case", "1", "--steps", "1", "--actions", "a.csv", "--out", "o.csv"], tmp_path, capsys,
             "is not two decimal numbers")


@pytest.mark.parametrize("direction", ["1e308", "[0, 1e308]", "-1e6"])
def test_a_disturbance_direction_is_an_angle(direction: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """`direction_deg: 1e308` ran: radians(1e308) keeps no fraction of a turn, so the current came from
    a direction no one chose, silently. It is bounded as a start pose's angle is (1e5 deg)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "w.json").write_text(f'{{"current": {{"speed": 0.05, "direction_deg": {direction}}}}}')
    _refused(["simulate", "--case", "1", "--steps", "2", "--disturbance", "w.json", "--out", "o.csv"], tmp_path, capsys,
             "current.direction_deg: must be within")


@pytest.mark.parametrize("spelling", ["o/environment-field.fmu", "./o/environment-field.fmu", "o/../o/environment-field.fmu"])
def test_fmu_build_does_not_write_the_fmu_over_its_current_field(spelling: str, tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """`berth fmu build --model environment --current-field o/environment-field.fmu --out o` replaced
    the field file with the FMU compiled from it."""
    import json

    from fmu.environment.environment import CurrentField

    monkeypatch.chdir(tmp_path)
    (tmp_path / "o").mkdir()
    field = CurrentField(0.0, 0.0, 1.0, 1.0, ((0.01, 0.02), (0.0, 0.01)), ((0.0, 0.0), (0.01, 0.0)))
    (tmp_path / "o" / "environment-field.fmu").write_text(json.dumps(field.to_dict()))
    _refused(["fmu", "build", "--model", "environment", "--current-field", spelling, "--out", "o"], tmp_path, capsys,
             "would replace")


@pytest.mark.parametrize("nth", [1, 2])
def test_a_run_that_fails_before_training_leaves_no_run_directory(nth: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """A full disk while `berth train` wrote config.json (before the first episode) left r/ with its
    .lock, an empty checkpoints/ and maybe config.json: the folder a fresh run then refused to use.
    What the call created is removed, as after a failure before the first checkpoint."""
    monkeypatch.chdir(tmp_path)
    _failing_fsync(monkeypatch, nth)
    _refused(["train", "--algo", "td3", "--case", "1", "--out", "r", *TINY], tmp_path, capsys, "no space left on device")


@pytest.mark.parametrize("harbor", [5, 2.5, ["paper"]])
def test_a_gym_harbor_that_is_no_file_or_name_is_a_user_error(harbor: object) -> None:
    """`gymnasium.make("USVBerthing-v0", harbor=5)` ended in Path's TypeError: the one resolver
    (fmu.harbor.harbor.resolve_harbor) now checks the type as the settings' checks do."""
    import gymnasium

    import rlfd  # noqa: F401 (registers the env)
    from fmu.errors import UserError

    with pytest.raises(UserError, match="harbor: must be"):
        gymnasium.make("USVBerthing-v0", harbor=harbor, backend="twin")
