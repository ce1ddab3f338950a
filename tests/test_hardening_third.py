"""The third hostile pass (issue 31, docs/reliability.md): outputs that are inputs under other names,
degenerate geometry and degenerate arguments on the newest surfaces. Each test is a case that broke a
promise (one line on stderr and exit status 2 for a user mistake, nothing written outside --out,
nothing good destroyed, no hang, no silent wrong result) on the code after the second pass."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from test_hardening_second import _refused


# ---- berth nmpc --map / berth eval --map: the success map is checked against every input ------------

@pytest.fixture
def pose_file(tmp_path: Path) -> Path:
    path = tmp_path / "p.csv"
    path.write_text("X,Y,psi_deg\n10,5,180\n")
    return path


def test_nmpc_map_is_not_written_over_its_pose_file(pose_file: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """`berth nmpc --starts p.csv --map m.png` called check_map_path without the pose file: every
    `--map` ended in a TypeError traceback, a hard link m.png of the pose file included."""
    pytest.importorskip("casadi")
    os.link(pose_file, tmp_path / "m.png")
    _refused(["nmpc", "--starts", str(pose_file), "--map", str(tmp_path / "m.png"), "--horizon", "2"], tmp_path,
             capsys, "would replace")


def test_a_success_map_that_is_a_directory_is_refused_before_the_test(pose_file: Path, tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """`--map m.png` naming a directory ran the whole pose test and then failed in four lines."""
    pytest.importorskip("casadi")
    (tmp_path / "m.png").mkdir()
    _refused(["nmpc", "--starts", str(pose_file), "--map", str(tmp_path / "m.png"), "--horizon", "2"], tmp_path,
             capsys, "is a directory")


# ---- names too long for the file system ----------------------------------------------------------

def test_a_name_too_long_for_the_file_system_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """`--out xxx...x.csv` with a name over 255 bytes: Path.is_dir raises ENAMETOOLONG (Python 3.11
    ignores only a missing file), a traceback."""
    monkeypatch.chdir(tmp_path)
    _refused(["simulate", "--case", "1", "--steps", "3", "--out", "x" * 300 + ".csv"], tmp_path, capsys,
             "file name too long")


# ---- berth eval --traj-out and berth robustness --out: an output never replaces an input -----------

CURRENT = '{"current": {"speed": 0.01, "direction_deg": 90}}'


@pytest.mark.parametrize("traj_out", ["o", "o/../o", "link"])
def test_eval_does_not_write_a_sidecar_over_its_disturbance_file(traj_out: str, tiny_run: Path, tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """`berth eval RUN --traj-out o --disturbance o/case1_episode000.json` replaced the disturbance spec
    with the first episode's sidecar (also through `o/../o` or a link to o)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "o").mkdir()
    (tmp_path / "link").symlink_to("o")
    (tmp_path / "o" / "case1_episode000.json").write_text(CURRENT)
    _refused(["eval", str(tiny_run), "--quiet", "--traj-out", traj_out, "--disturbance", "o/case1_episode000.json"],
             tmp_path, capsys, "--traj-out: ")


@pytest.mark.parametrize("out", [".", "sub"])
def test_robustness_does_not_write_its_cells_over_its_pose_file(out: str, tiny_run: Path, tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    """`berth robustness RUN --starts cells.csv --out .` replaced the pose file with the table of cells."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    poses = tmp_path / out / "cells.csv"
    poses.write_text("X,Y,psi_deg\n5,3,180\n")
    _refused(["robustness", str(tiny_run), "--out", out, "--starts", str(poses), "--speeds", "0", "--directions", "1",
              "--quiet"], tmp_path, capsys, "would replace")


# ---- arguments no path can hold -------------------------------------------------------------------

@pytest.mark.parametrize("argv, says", [
    (["simulate", "--case", "1", "--steps", "2", "--out", "a\0.csv"], "--out: holds a NUL"),
    (["simulate", "--case", "1", "--steps", "2", "--disturbance", "d\0.json", "--out", "a.csv"], "--disturbance: holds a NUL"),
    (["plot", "t.csv", "--out", "p\0"], "--out: holds a NUL"),
    (["train", "--algo", "sgac", "--case", "1", "--episodes", "1", "--seed", "0", "--out", "n\0"], "--out: holds a NUL"),
])
def test_an_argument_holding_nul_is_one_line(argv: list[str], says: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """`main([..., "--out", "a\\0.csv"])` (in-process; a shell cannot pass NUL) ended in `ValueError:
    embedded null byte` from the first os call on it."""
    monkeypatch.chdir(tmp_path)
    _refused(argv, tmp_path, capsys, says)


# ---- the Python API ---------------------------------------------------------------------------------

def test_saving_a_model_to_an_empty_path_is_refused(tiny_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`Model.load(run).save("")` wrote config.json and checkpoints/ into the current folder: Path("")
    is "." (the empty --out of the second pass, in the API)."""
    from fmu.errors import UserError
    from rlfd.api import Model
    from test_bad_input import _snapshot

    model = Model.load(tiny_run)
    monkeypatch.chdir(tmp_path)
    before = _snapshot(tmp_path)
    with pytest.raises(UserError, match="empty"):
        model.save("")
    assert _snapshot(tmp_path) == before


# ---- harbour files: a berth no run can reach ----------------------------------------------------------

def test_a_berth_target_outside_its_zone_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A harbour whose berth.target lies outside berth.zone was accepted: the reward drives the ship to
    a pose that never counts as berthed, so every run of it fails, silently."""
    import json

    harbour = json.loads((Path(__file__).parents[1] / "examples" / "harbors" / "paper.json").read_text())
    harbour["berth"]["target"]["X"] = 5.0
    (tmp_path / "h.json").write_text(json.dumps(harbour))
    _refused(["simulate", "--case", "1", "--harbor", str(tmp_path / "h.json"), "--steps", "2", "--out",
              str(tmp_path / "o.csv")], tmp_path, capsys, "berth.target: reference point (5, 1) is outside berth.zone")
