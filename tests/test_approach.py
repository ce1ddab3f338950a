"""The approach region (docs/harbor-format.md, "approach"): validated, drawn from reproducibly,
trained from, and tested over (``berth eval --starts``, ``berth simulate --start``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fmu.harbor.approach import held_out_poses, pose_problem
from fmu.errors import UserError
from fmu.harbor.harbor import Harbor, load_harbor, paper_harbor
from fmu.vessel import PAPER_HULL
from rlfd.cli import main

ROOT = Path(__file__).resolve().parent.parent
HARBORS = ROOT / "examples" / "harbors"
GOVERNED = ROOT / "examples" / "pretrained" / "sgac-governor-case1"


@pytest.mark.parametrize("name", ["paper", "slip", "quay_moored"])
def test_every_shipped_harbour_has_a_valid_approach_region(name: str) -> None:
    harbor = load_harbor(HARBORS / f"{name}.json")
    assert harbor.approach is not None and harbor.to_dict()["version"] == 3
    poses = held_out_poses(harbor, harbor.approach, 50, PAPER_HULL)
    assert harbor.approach.contains(poses[:, 3:5]).all()
    assert all(pose_problem(harbor, *p[3:], PAPER_HULL) is None for p in poses)
    assert np.all((poses[:, 5] >= 0) & (poses[:, 5] <= 2 * math.pi)) and np.all(poses[:, :3] == 0)


def test_the_held_out_poses_are_the_same_every_time_and_not_a_training_draw() -> None:
    harbor = paper_harbor()
    a = held_out_poses(harbor, harbor.approach, 20, PAPER_HULL)
    np.testing.assert_array_equal(a, held_out_poses(harbor, harbor.approach, 20, PAPER_HULL))
    assert not np.array_equal(a, held_out_poses(harbor, harbor.approach, 20, PAPER_HULL, salt=1))


def test_training_episodes_start_from_poses_of_the_region_drawn_reproducibly() -> None:
    from rlfd.config import make_config
    from rlfd.envs.factory import make_env

    env = make_env(make_config("sgac", starts="approach", backend="twin"))
    env.reset(seed=7)
    first = [env.state.copy()] + [env.reset()[1] and env.state.copy() for _ in range(30)]
    env.reset(seed=7)
    again = [env.state.copy()] + [env.reset()[1] and env.state.copy() for _ in range(30)]
    np.testing.assert_array_equal(np.array(first), np.array(again))
    poses = np.array(first)
    assert env.harbor.approach.contains(poses[:, 3:5]).all()
    assert len({round(p[5], 6) for p in poses}) == len(poses)  # headings drawn, not one case's


def _region(**changes: object) -> dict:
    data = json.loads((HARBORS / "paper.json").read_text())
    data["approach"] = {**data["approach"], **changes}
    return data


@pytest.mark.parametrize("changes, says", [
    ({"polygon": [[-1, 1], [5, 1], [5, 3], [-1, 3]]}, "not inside the water"),
    ({"polygon": [[0.3, 1], [5, 1], [5, 3], [0.3, 3]]}, "closer than redundancy_distance"),
    ({"heading_deg": [90, 10]}, "above high"),
    ({"heading_deg": [0, 400]}, "more than a full turn"),
    ({"heading_deg": [0]}, "pair"),
    ({"surge_speed": [0, 2.0]}, "surge limit"),
    ({"polygon": [[1, 1], [5, 1], [1, 3], [5, 3]]}, "polygon"),
    ({"extra": 1}, "unknown key"),
])
def test_a_bad_region_is_refused_in_one_line(changes: dict, says: str) -> None:
    with pytest.raises(UserError, match=says) as info:
        Harbor.from_dict(_region(**changes), source="h.json")
    assert "\n" not in str(info.value) and "approach" in str(info.value)


def test_a_region_over_an_obstacle_is_refused() -> None:
    data = json.loads((HARBORS / "slip.json").read_text())
    data["approach"]["polygon"] = [[1.0, 0.8], [11.2, 0.8], [11.2, 6.2], [1.0, 6.2]]
    with pytest.raises(UserError, match="pier|obstacle|closer"):
        Harbor.from_dict(data, source="slip.json")


def test_simulate_from_an_arbitrary_pose(tmp_path: Path) -> None:
    out = tmp_path / "s.csv"
    assert main(["simulate", "--start", "5,3,200", "--steps", "3", "--out", str(out)]) == 0
    first = out.read_text().splitlines()[1].split(",")
    header = out.read_text().splitlines()[0].split(",")
    row = dict(zip(header, first))
    assert float(row["X"]) == 5.0 and float(row["Y"]) == 3.0 and math.isclose(float(row["psi"]), math.radians(200))


@pytest.mark.parametrize("start, says", [("0.2,3,200", "redundancy"), ("5,3", "X,Y,PSI_DEG"), ("5,3,nan", "finite")])
def test_a_bad_start_is_one_line(start: str, says: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["simulate", "--start", start, "--out", str(tmp_path / "s.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0] and "--start" in err[0]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("content, says", [
    ("x,y,psi\n1,2,3\n", "header"), ("X,Y,psi_deg\n5,3\n", "line 2"), ("X,Y,psi_deg\n5,3,abc\n", "not a number"),
    ("X,Y,psi_deg\n0.1,3,0\n", "redundancy"), ("X,Y,psi_deg\n", "no poses"),
])
def test_a_bad_pose_file_is_one_line(content: str, says: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "p.csv").write_text(content)
    assert main(["eval", str(GOVERNED), "--starts", str(tmp_path / "p.csv"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0]


def test_the_pose_tests_success_rate_is_a_count_of_per_pose_simulations_of_the_exported_fmu(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    harbor = paper_harbor()
    poses = held_out_poses(harbor, harbor.approach, 6, PAPER_HULL)
    poses[0, 3:] = (9.0, 5.0, math.radians(270.0))  # case 1's pose: the controller's own case succeeds
    texts = [f"{float(p[3])!r},{float(p[4])!r},{math.degrees(p[5])!r}" for p in poses]
    lines = ["X,Y,psi_deg"] + texts
    (tmp_path / "poses.csv").write_text("\n".join(lines) + "\n")
    assert main(["eval", str(GOVERNED), "--starts", str(tmp_path / "poses.csv"), "--quiet"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["poses"] == 6 and result["results"][0]["success"]
    fmu = tmp_path / "c.fmu"
    assert main(["export", str(GOVERNED), "--out", str(fmu), "--feedthrough"]) == 0
    outcomes = []
    for i, p in enumerate(poses):
        out = tmp_path / f"p{i}.csv"
        assert main(["simulate", "--start", texts[i], "--controller", str(fmu),
                     "--out", str(out)]) == 0
        outcomes.append(json.loads(out.with_suffix(".json").read_text())["outcome"])
    assert [o["success"] for o in outcomes] == [r["success"] for r in result["results"]]
    assert result["success_rate"] == sum(o["success"] for o in outcomes) / 6
    low, high = result["success_interval_95"]
    assert low <= result["success_rate"] <= high
    assert sum(result["reasons"].values()) == 6


def test_the_success_map_draws_every_pose_by_outcome(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from visualization.success_map import plot_success_map

    out = tmp_path / "map.png"
    assert main(["eval", str(GOVERNED), "--starts", "8", "--map", str(out), "--quiet"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    fig = plot_success_map(paper_harbor(), result["results"], "t")
    ax = fig.axes[0]
    drawn = sum(len(line.get_xdata()) for line in ax.lines if (line.get_gid() or "").endswith(":poses"))
    assert drawn == 8  # every pose once, in its outcome's group
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "approach region" in labels and any(label.startswith("failed") for label in labels)
    assert ax.get_xlabel() == "X (m)" and ax.get_ylabel() == "Y (m)"


@pytest.mark.parametrize("argv, says", [(["--map", "m.png"], "--starts"), (["--starts", "3", "--map", "m.jpg"], ".png")])
def test_a_bad_map_request_is_one_line(argv: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["eval", str(GOVERNED), *argv, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0]
    assert list(tmp_path.iterdir()) == []


def test_robustness_takes_the_pose_set(tmp_path: Path) -> None:
    from rlfd.evaluation.robustness import read_cells

    poses = tmp_path / "p.csv"
    poses.write_text("X,Y,psi_deg\n9.0,5.0,270\n6.0,3.0,180\n")
    out = tmp_path / "rob"
    assert main(["robustness", str(GOVERNED), "--starts", str(poses), "--speeds", "0,10", "--directions", "2",
                 "--out", str(out), "--quiet"]) == 0
    cells = read_cells(out / "cells.csv")
    assert len(cells) == 2 * 2 * 2 and {c.case for c in cells} == {0}
    assert sorted({(c.start_X, c.start_Y, c.start_psi_deg) for c in cells}) == [(6.0, 3.0, 180.0), (9.0, 5.0, 270.0)]
    still = [c for c in cells if c.speed_percent == 0 and c.start_X == 9.0]
    assert all(c.success for c in still)  # case 1's own pose, in still water


# ---- the success map's folder, the pose counts and files, the poses outside the water ------------

def test_a_success_map_that_cannot_be_written_leaves_the_test_on_stdout(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """A full disk at the end printed `cannot write the success map` and nothing on stdout: the test was lost."""
    import errno
    import os

    from visualization import success_map

    class FullDisk:
        def savefig(self, *args: object, **kwargs: object) -> None:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(success_map, "plot_success_map", lambda *args: FullDisk())
    assert main(["eval", str(GOVERNED), "--starts", "2", "--map", str(tmp_path / "map.png"), "--quiet"]) == 2
    captured = capsys.readouterr()
    assert json.loads(captured.out)["poses"] == 2
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "cannot write the success map" in err[0] and "No space left" in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_a_map_folder_that_cannot_be_written_is_refused_before_the_test(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """A read-only folder for --map was found only after every pose had run."""
    import errno
    import os
    import tempfile

    from rlfd.evaluation import pose_test

    folder = tmp_path / "ro"
    folder.mkdir()
    real = tempfile.mkstemp

    def read_only(*args, dir=None, **kwargs):  # noqa: A002 - tempfile's own name
        if dir is not None and Path(dir).resolve() == folder.resolve():
            raise OSError(errno.EROFS, os.strerror(errno.EROFS))
        return real(*args, dir=dir, **kwargs)

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    monkeypatch.setattr(pose_test, "run_poses", lambda *a, **k: pytest.fail("the poses ran before the map was refused"))
    assert main(["eval", str(GOVERNED), "--starts", "2", "--map", str(folder / "map.png"), "--quiet"]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert captured.out == "" and len(err) == 1 and "Read-only file system" in err[0] and "--map" in err[0], err
    assert list(folder.iterdir()) == []


@pytest.mark.parametrize("count", ["-1", "-5", "1.5", "+3", "0"])
def test_a_number_that_is_no_pose_count_is_told_so(count: str, capsys: pytest.CaptureFixture) -> None:
    """`--starts -1` said `-1: no such pose file`."""
    assert main(["eval", str(GOVERNED), "--starts", count, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "must be a pose count in [1, 100,000] or a CSV file" in err[0], err


def test_a_pose_file_beyond_the_bound_is_refused_before_any_pose_is_checked(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """100,001 rows were refused only after every pose had been checked against the harbour (about 2 minutes)."""
    from rlfd.evaluation import pose_test

    checked = []
    monkeypatch.setattr(pose_test, "pose_problem", lambda *pose: checked.append(pose))
    path = tmp_path / "p.csv"
    path.write_text("X,Y,psi_deg\n" + "5,3,0\n" * (pose_test.MAX_POSES + 1))
    assert main(["eval", str(GOVERNED), "--starts", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "more than 100,000 poses" in err[0] and checked == [], (err, len(checked))
    path.write_text("X,Y,psi_deg\n" + "5,3,0\n\n" * pose_test.MAX_POSES)  # at the bound, blank lines aside
    assert len(pose_test.read_poses(path, paper_harbor(), PAPER_HULL)) == pose_test.MAX_POSES


@pytest.mark.parametrize("harbor, start, says", [
    ([], "50,3,200", "the bow is outside the water area"),
    (["--harbor", "slip"], "2,1.6,0", "the bow is on obstacles[0] 'pier_south'"),
    ([], "-5,3,0", "the bow is outside the water area"),  # a leading '-': a value of --start, not an option
])
def test_a_start_off_the_water_is_said_so(harbor: list[str], start: str, says: str, tmp_path: Path,
                                          capsys: pytest.CaptureFixture) -> None:
    """A pose outside the water said `the bow is -40 m from a wall or obstacle, closer than the redundancy distance`."""
    assert main(["simulate", *harbor, "--start", start, "--out", str(tmp_path / "s.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0] and err[0].startswith("berth simulate: error: --start: ") and " m from" not in err[0], err


def test_a_pose_file_row_off_the_water_is_said_so(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "p.csv").write_text("X,Y,psi_deg\n9,5,270\n50,3,200\n")
    assert main(["eval", str(GOVERNED), "--starts", str(tmp_path / "p.csv"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "line 3: pose (50, 3, 200 deg): the bow is outside the water area" in err[0], err


@pytest.mark.parametrize("command", ["simulate", "nmpc"])
def test_a_start_pose_with_a_negative_x_is_a_value(command: str) -> None:
    """`--start -5,3,0` was `unrecognized arguments: -5,3,0` (argparse read it as an option)."""
    from rlfd.cli import build_parser

    args = build_parser().parse_args([command, "--start", "-5,-3.5,-1e2", "--out", "s.csv"])
    assert args.start == "-5,-3.5,-1e2"


def test_a_harbour_file_without_an_approach_region_is_named(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """`--starts approach --harbor FILE.json` said `harbour 'paper' has no approach region`, the file not named."""
    from rlfd.evaluation.pose_test import pose_set

    data = json.loads((HARBORS / "paper.json").read_text())
    del data["approach"]
    path = tmp_path / "plain.json"
    path.write_text(json.dumps(data))
    assert main(["train", "--algo", "td3", "--case", "1", "--episodes", "1", "--seed", "0", "--backend", "twin",
                 "--quiet", "--harbor", str(path), "--starts", "approach", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{path.resolve()}: harbour 'paper' has no approach region" in err[0], err
    with pytest.raises(UserError, match="plain.json: harbour 'paper' has no approach region"):
        pose_set("3", load_harbor(path), PAPER_HULL)


def test_the_pose_counts_are_said_in_good_grammar() -> None:
    """`1 held-out poses`."""
    from rlfd.evaluation.pose_test import pose_set
    from visualization.success_map import map_title

    harbor = paper_harbor()
    assert pose_set("1", harbor, PAPER_HULL)[1] == "1 held-out pose of paper's approach region"
    assert pose_set("2", harbor, PAPER_HULL)[1] == "2 held-out poses of paper's approach region"
    one = {"success_rate": 1.0, "poses": 1, "success_interval_95": [0.2, 1.0]}
    assert map_title(one, "t").startswith("t: 1 of 1 start pose succeeds (100 %")
    assert map_title({**one, "poses": 2}, "t").startswith("t: 2 of 2 start poses succeed (100 %")


@pytest.fixture(scope="module")
def approach_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A two-episode TD3 run on the twin, trained from the paper harbour's approach region."""
    run = tmp_path_factory.mktemp("approach") / "run"
    assert main(["train", "--algo", "td3", "--case", "1", "--seed", "0", "--episodes", "2", "--backend", "twin", "--warmup-steps", "50",
                 "--batch-size", "16", "--starts", "approach", "--out", str(run), "--quiet"]) == 0
    return run


def test_eval_of_a_run_from_the_region_starts_where_case_says(approach_run: Path, tmp_path: Path) -> None:
    """``--case 2`` starts from case 2 also for a run trained from the region (it drew a pose instead)."""
    from fmu.trajectory import read_trajectory

    assert main(["eval", str(approach_run), "--case", "2", "--traj-out", str(tmp_path / "o"), "--quiet"]) == 0
    traj = read_trajectory(tmp_path / "o" / "case2_episode000.csv")
    first = [float(traj[name][0]) for name in ("X", "Y", "psi")]
    assert first == pytest.approx(list(paper_harbor().start_state(2)[3:]))
    assert traj.sidecar["case"] == 2
    from visualization.scene import trajectory_label

    assert trajectory_label(traj).startswith("td3 · trained from the approach region · seed 0")  # not "trained on case 1"


def test_eval_of_a_run_from_the_region_files_its_drawn_starts_as_start_poses(approach_run: Path, tmp_path: Path) -> None:
    """Without ``--case`` its episodes start from poses drawn from the region, as its training tests did: the
    trajectories are start_episode<N>, their sidecars name no case, and berth plot files them as start poses."""
    from fmu.trajectory import read_trajectory

    assert main(["eval", str(approach_run), "--episodes", "2", "--traj-out", str(tmp_path / "o"), "--quiet"]) == 0
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == [
        "start_episode000.csv", "start_episode000.json", "start_episode001.csv", "start_episode001.json"]
    harbor = paper_harbor()
    for i in range(2):
        traj = read_trajectory(tmp_path / "o" / f"start_episode00{i}.csv")
        assert traj.sidecar["case"] is None
        assert (traj.sidecar["controller"]["case"], traj.sidecar["controller"]["starts"]) == (None, "approach")
        x, y, psi = (float(traj[name][0]) for name in ("X", "Y", "psi"))
        assert pose_problem(harbor, x, y, psi, PAPER_HULL) is None and harbor.approach.contains(np.array([[x, y]])).all()
    assert main(["eval", str(approach_run), "--episodes", "2", "--traj-out", str(tmp_path / "o"), "--quiet"]) == 0
    assert main(["plot", str(tmp_path / "o" / "start_episode000.csv"), "--out", str(tmp_path / "p")]) == 0
    assert (tmp_path / "p" / "time_histories_start.png").is_file()


def test_robustness_of_a_run_from_the_region_starts_each_case_cell_at_its_case(approach_run: Path,
                                                                               capsys: pytest.CaptureFixture) -> None:
    """berth robustness --cases 2 tests from case 2, as berth eval --case 2 does (its cells of every case began at
    one pose drawn from the region); without a case the env keeps the run's starts (its training tests)."""
    from rlfd.config import load_run_config
    from rlfd.envs.factory import make_env
    from rlfd.evaluation.robustness import evaluate_cells

    assert make_env(load_run_config(approach_run)).starts == "approach"
    assert main(["eval", str(approach_run), "--case", "2", "--quiet"]) == 0
    from_case_2 = json.loads(capsys.readouterr().out)["final_position_error_m"]
    cells = {case: evaluate_cells([approach_run], cases=(case,), speeds_percent=(0.0,), directions=1, progress=False)[0]
             for case in (2, 3)}
    assert cells[2].final_position_error == pytest.approx(from_case_2)
    assert cells[3].final_position_error != pytest.approx(from_case_2)


def test_robustness_own_case_of_a_run_from_the_region_is_one_line(approach_run: Path, tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture) -> None:
    assert main(["robustness", str(approach_run), "--own-case", "--directions", "1", "--speeds", "0", "--quiet",
                 "--out", str(tmp_path / "grid")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "trained from its harbour's approach region, not from one case" in err
    assert not (tmp_path / "grid").exists()


def test_the_fmu_of_a_run_from_the_region_says_so_and_names_no_case(approach_run: Path, tmp_path: Path) -> None:
    from fmpy import read_model_description

    from fmu.fmi.annotations import read_provenance

    fmu = tmp_path / "c.fmu"
    assert main(["export", str(approach_run), "--out", str(fmu)]) == 0
    info = read_provenance(fmu)
    assert info["starts"] == "approach" and info["case"] is None
    description = read_model_description(str(fmu)).description
    assert "trained from the approach region" in description and "case" not in description


def test_training_from_the_region_needs_no_case_and_a_resume_keeps_the_runs(tmp_path: Path,
                                                                            capsys: pytest.CaptureFixture) -> None:
    base = ["train", "--algo", "td3", "--seed", "0", "--backend", "twin", "--warmup-steps", "50", "--batch-size", "16",
            "--quiet"]
    assert main([*base, "--episodes", "1", "--out", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--case: give the start case" in err and not (tmp_path / "none").exists()
    assert main([*base, "--episodes", "1", "--starts", "approach", "--out", str(tmp_path / "region")]) == 0
    assert json.loads((tmp_path / "region" / "config.json").read_text())["case"] == 1
    assert main([*base, "--episodes", "1", "--case", "2", "--out", str(tmp_path / "two")]) == 0
    assert main([*base, "--episodes", "2", "--resume", "--out", str(tmp_path / "two")]) == 0
    config = json.loads((tmp_path / "two" / "config.json").read_text())
    assert (config["case"], config["episodes"], config["starts"]) == (2, 2, "case")


def test_learning_curves_of_a_run_from_the_region_are_labelled_so(approach_run: Path) -> None:
    from visualization.runs import group_labels, group_runs, read_run

    assert group_labels(group_runs([read_run(approach_run)])) == ["td3, the approach region (1 seed)"]
