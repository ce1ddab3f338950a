"""The paper's figures: drawn line data against the input, seed grouping, `berth plot` and its errors."""

from __future__ import annotations

import math

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fmu.trajectory import read_trajectory
from rlfd.cli import main
from visualization.plots import plot_harbor_plane, plot_learning_curves, plot_time_histories, write_figures
from visualization.runs import read_run
from viz_helpers import make_run


def lines_by_gid(fig) -> dict[str, object]:
    return {line.get_gid(): line for ax in fig.axes for line in ax.get_lines() if line.get_gid()}


@pytest.fixture()
def runs(tmp_path) -> list[Path]:
    return [
        make_run(tmp_path, "sgac_s0", "sgac", 1, 0, [-300.0, -200.0, -100.0, -50.0]),
        make_run(tmp_path, "sgac_s1", "sgac", 1, 1, [-280.0, -220.0, -120.0]),  # one episode fewer
        make_run(tmp_path, "td3_s0", "td3", 1, 0, [-310.0, -305.0, -290.0], with_eval=False),
        make_run(tmp_path, "sgac_c3", "sgac", 3, 0, [-200.0, -150.0]),
    ]


def test_harbor_plane_draws_each_path_and_hull_outlines(runs):
    trajs = [read_trajectory(p) for p in sorted((runs[0] / "eval").glob("*.csv")) + sorted((runs[3] / "eval").glob("*.csv"))]
    fig = plot_harbor_plane(trajs, hull_every=20)
    lines = lines_by_gid(fig)
    for traj in trajs:
        line = lines[f"path:{traj.path.stem}"]
        np.testing.assert_array_equal(line.get_xdata(), traj["X"])
        np.testing.assert_array_equal(line.get_ydata(), traj["Y"])
        hulls = [p for p in fig.axes[0].patches if (p.get_gid() or "").startswith(f"hull:{traj.path.stem}:")]
        assert len(hulls) == len(set(range(0, len(traj), 20)) | {len(traj) - 1})  # every 20 steps and the final pose
        final = hulls[-1].get_xy()
        assert final[0] == pytest.approx([traj["X"][-1], traj["Y"][-1]])  # the outline starts at the bow
    water = lines["harbor:water"]
    assert (min(water.get_xdata()), max(water.get_xdata()), min(water.get_ydata()), max(water.get_ydata())) == (0, 10, 0, 6)


def test_time_histories_plot_the_six_signals(runs):
    traj = read_trajectory(next((runs[0] / "eval").glob("*.csv")))
    lines = lines_by_gid(plot_time_histories(traj))
    stem = traj.path.stem
    for name in ("u", "v", "X", "Y", "tau_u", "tau_r"):
        np.testing.assert_array_equal(lines[f"{name}:{stem}"].get_xdata(), traj["time"])
        np.testing.assert_array_equal(lines[f"{name}:{stem}"].get_ydata(), traj[name])
    np.testing.assert_allclose(lines[f"r:{stem}"].get_ydata(), np.degrees(traj["r"]))  # deg/s, like its limit line
    np.testing.assert_allclose(np.cos(np.radians(lines[f"psi:{stem}"].get_ydata())), np.cos(traj["psi"]), atol=1e-12)
    limit = 5.0  # deg/s: the paper harbor's yaw-rate limit, drawn on r (Figs. 6-11)
    assert lines[f"limit:r:{stem}:+"].get_ydata()[0] == pytest.approx(limit)
    assert lines[f"limit:r:{stem}:-"].get_ydata()[0] == pytest.approx(-limit)


def test_learning_curves_average_seeds_of_the_same_learner_and_case(runs):
    lines = lines_by_gid(plot_learning_curves([read_run(r) for r in runs]))
    assert set(k for k in lines if k.startswith("return:")) == {"return:sgac:1", "return:td3:1", "return:sgac:3"}
    sgac = lines["return:sgac:1"]
    np.testing.assert_array_equal(sgac.get_xdata(), [0, 1, 2])  # episodes both seeds have
    np.testing.assert_allclose(sgac.get_ydata(), [-290.0, -210.0, -110.0])
    np.testing.assert_allclose(lines["return:td3:1"].get_ydata(), [-310.0, -305.0, -290.0])
    np.testing.assert_allclose(lines["final_distance:sgac:3"].get_ydata(), [5.0, 2.5])


def test_plot_cli_writes_and_prints_the_figures(runs, tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["plot", *map(str, runs), "--out", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    expected = {out / n for n in ("harbor_plane.png", "time_histories_case1.png", "time_histories_case3.png", "learning_curves.png")}
    assert {Path(p) for p in printed} == expected
    for path in expected:
        width, height = Image.open(path).size
        assert width > 400 and height > 300


def test_write_figures_without_trajectories_still_draws_learning_curves(runs, tmp_path):
    written = write_figures([runs[2]], tmp_path / "only_curves")
    assert [p.name for p in written] == ["learning_curves.png"]


def test_plot_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad_run"
    bad.mkdir()
    (bad / "metrics.csv").write_text("episode,return\n0,1\n")
    not_run = tmp_path / "empty"
    not_run.mkdir()
    for path, message in ((bad, "header must be exactly"), (not_run, "neither metrics.csv nor trajectories"), (tmp_path / "nope", "no such")):
        code = main(["plot", str(path), "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and message in err and str(path) in err, err


def test_a_pose_tests_json_is_told_apart_from_a_trajectory(tmp_path, capsys):
    """`berth plot pt.json` said `pt.json: missing column(s) time, u, v, ...` (the JSON read as a trajectory CSV)."""
    test = sorted((Path(__file__).resolve().parent.parent / "docs" / "results" / "harbour" / "tests").glob("*.json"))[0]
    assert main(["plot", str(test), "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"berth plot: error: {test}: a pose test (berth eval --starts), not a trajectory"), err
    assert "berth eval RUN --starts N --map map.png" in err[0] and "missing column" not in err[0]
    assert list(tmp_path.iterdir()) == []


def _from_start(folder: Path, name: str, start: str) -> Path:
    out = folder / f"{name}.csv"
    assert main(["simulate", "--start", start, "--steps", "3", "--out", str(out)]) == 0
    return out


def test_trajectories_from_a_start_pose_are_named_after_it(tmp_path, capsys):
    """They were drawn as time_histories_caseNone.png, "Time histories, case None: 2 episodes"."""
    same = [_from_start(tmp_path, "a", "5,3,200"), _from_start(tmp_path, "b", "5,3,200")]
    other = _from_start(tmp_path, "c", "6,2,90.5")
    out = tmp_path / "figs"
    assert main(["plot", *map(str, same), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["harbor_plane.png", "time_histories_start.png"]
    title = lambda paths: plot_time_histories([read_trajectory(p) for p in paths])._suptitle.get_text()  # noqa: E731
    assert title(same) == "Time histories from the start pose (5, 3, 200 deg): 2 episodes"
    assert title([*same, other]) == "Time histories from 2 start poses: 3 episodes"
    assert title([other]).startswith("Time histories from the start pose (6, 2, 90.5 deg): ")


def test_a_trajectorys_sidecar_is_told_apart_from_its_csv(tmp_path, capsys):
    path = _from_start(tmp_path, "a", "5,3,200")
    capsys.readouterr()
    assert main(["plot", str(path.with_suffix(".json")), "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"berth plot: error: {path.with_suffix('.json')}: a trajectory's sidecar, not a trajectory: give its CSV, {path}"]
