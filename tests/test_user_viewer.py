"""What a new user meets in `berth view` and `berth plot` (issue 32): labels that name the run, runs
grouped only when their settings agree, every run drawn, units on every axis, one viewer page live
and offline, current and wind from every trajectory, the video."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from refusals import fetch_when_served, serve_on_a_free_port

from fmu.trajectory import read_trajectory, write_trajectory
from rlfd.cli import main
from visualization.plots import plot_harbor_plane, plot_learning_curves, plot_time_histories, render_figures
from visualization.runs import read_run
from visualization.scene import build_scene
from viz_helpers import make_run

GOVERNED = {"limit_handling": "governor", "governor_margin": 0.9, "horizon": 10, "mpbe_optimizer": "shooting"}
LEGACY = {"horizon": 3}  # a config.json from before limit handling: no limit_handling key means none


def lines_by_gid(fig) -> dict[str, object]:
    return {line.get_gid(): line for ax in fig.axes for line in ax.get_lines() if line.get_gid()}


def training_run(root: Path, name: str, seed: int, settings: dict, returns: list[float]) -> Path:
    """A run directory whose eval/ trajectory is recorded like `berth eval` writes it (file name
    case1_episode000.csv, the controller record without limit_handling, as the shipped runs have)."""
    run = make_run(root, name, "sgac", 1, seed, returns, with_eval=True)
    (run / "config.json").write_text(json.dumps({"algo": "sgac", "case": 1, "seed": seed, "episodes": 700, **settings}))
    source = next((run / "eval").glob("*.csv"))
    traj = read_trajectory(source)
    sidecar = {k: v for k, v in traj.sidecar.items() if k not in ("format", "version", "csv")}
    sidecar["controller"] = {"algo": "sgac", "case": 1, "seed": seed, "episodes": 700, "run_dir": str(run), "backend": "fmu"}
    write_trajectory(run / "eval" / "case1_episode000.csv", traj.columns, sidecar)
    source.unlink()
    source.with_suffix(".json").unlink()
    return run


@pytest.fixture()
def governed_and_not(tmp_path) -> tuple[Path, Path]:
    return (training_run(tmp_path, "sgac-governor-case1", 9, GOVERNED, [-300.0, -200.0, -100.0]),
            training_run(tmp_path, "sgac-case1", 0, LEGACY, [-250.0, -150.0, -120.0]))


# ---- item 6: labels name the run; no silent merging; every run drawn ----------------------------------


def test_trajectory_labels_name_the_run_not_the_file(governed_and_not):
    trajs = [read_trajectory(run / "eval" / "case1_episode000.csv") for run in governed_and_not]
    labels = [line.get_label() for line in plot_harbor_plane(trajs).axes[0].get_lines() if (line.get_gid() or "").startswith("path:")]
    assert [item.label for item in build_scene(trajs)[2]] == labels  # the viewer's legend says the same
    assert labels[0] != labels[1], labels
    assert "seed 9" in labels[0] and "governed" in labels[0] and "ungoverned" not in labels[0]
    assert "seed 0" in labels[1] and "ungoverned" in labels[1]
    assert all(label.startswith("sgac") and "case 1" in label for label in labels)


def test_learning_curves_keep_governed_and_ungoverned_runs_apart(governed_and_not):
    fig = plot_learning_curves([read_run(run) for run in governed_and_not])
    lines = [line for line in fig.axes[0].get_lines() if (line.get_gid() or "").startswith("return:")]
    assert len(lines) == 2, [line.get_label() for line in lines]
    labels = sorted(line.get_label() for line in lines)
    assert all("(1 seed)" in label for label in labels), labels
    assert any("limit_handling governor" in label for label in labels) and any("limit_handling none" in label for label in labels)
    assert any("horizon 10" in label for label in labels) and any("horizon 3" in label for label in labels)
    np.testing.assert_allclose(sorted(line.get_ydata()[0] for line in lines), [-300.0, -250.0])  # not their mean


def test_seeds_of_the_same_settings_are_still_averaged(tmp_path):
    runs = [training_run(tmp_path, f"s{seed}", seed, GOVERNED, [-100.0 * (seed + 1)]) for seed in (0, 1)]
    lines = lines_by_gid(plot_learning_curves([read_run(run) for run in runs]))
    assert lines["return:sgac:1"].get_label() == "sgac, case 1 (2 seeds)"
    np.testing.assert_allclose(lines["return:sgac:1"].get_ydata(), [-150.0])


def test_time_histories_draw_every_run_of_the_case(governed_and_not):
    figures, notes = render_figures(list(governed_and_not))
    trajs = [read_trajectory(run / "eval" / "case1_episode000.csv") for run in governed_and_not]
    fig = plot_time_histories(trajs)
    u_lines = [line for line in fig.axes[0].get_lines() if (line.get_gid() or "").startswith("u:")]
    assert len(u_lines) == 2
    assert "time_histories_case1.png" in figures and not notes


def test_too_many_runs_for_one_figure_are_named_on_stderr(tmp_path, capsys):
    from visualization.plots import TIME_HISTORY_RUNS
    from visualization.synthetic import write_synthetic_trajectory

    paths = [write_synthetic_trajectory(tmp_path / "in" / f"t{i:02d}.csv", case=1, steps=5) for i in range(TIME_HISTORY_RUNS + 1)]
    assert main(["plot", *map(str, paths), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "left out: t10.csv" in err[0], err


# ---- item 7: units ---------------------------------------------------------------------------------------


def _spun(tmp_path: Path) -> Path:
    """A trajectory whose heading went round twice and a half (psi up to ~900 deg) before berthing."""
    from visualization.synthetic import write_synthetic_trajectory

    source = read_trajectory(write_synthetic_trajectory(tmp_path / "src.csv", case=1, steps=30))
    columns = {k: np.array(v) for k, v in source.columns.items()}
    columns["psi"] = columns["psi"] + 4 * math.pi
    sidecar = {k: v for k, v in source.sidecar.items() if k not in ("format", "version", "csv")}
    return write_trajectory(tmp_path / "spun.csv", columns, sidecar)


def test_time_histories_units_are_the_limit_lines_and_the_targets(tmp_path):
    traj = read_trajectory(_spun(tmp_path))
    fig = plot_time_histories(traj)
    by_label = {ax.get_ylabel(): ax for ax in fig.axes}
    assert set(by_label) >= {"u (m/s)", "v (m/s)", "r (deg/s)", "X of the bow (m)", "Y of the bow (m)", "psi (deg)",
                             "tau_u (N)", "tau_r (N m)"}
    lines = lines_by_gid(fig)
    stem = traj.path.stem
    np.testing.assert_allclose(lines[f"r:{stem}"].get_ydata(), np.degrees(traj["r"]))
    assert lines[f"limit:r:{stem}:+"].get_ydata()[0] == pytest.approx(5.0)  # deg/s, the axis's unit
    psi = lines[f"psi:{stem}"].get_ydata()
    target = 180.0  # the paper berth's heading
    assert np.all(np.abs(psi - target) <= 180.0 + 1e-9), psi.max()
    np.testing.assert_allclose(lines[f"tau_u:{stem}"].get_ydata(), traj["tau_u"])
    np.testing.assert_allclose(lines[f"tau_r:{stem}"].get_ydata(), traj["tau_r"])
    for ax in fig.axes:
        if ax.get_xlabel():
            assert ax.get_xlabel() == "time (s)"


def test_learning_curve_axes_have_units(governed_and_not):
    fig = plot_learning_curves([read_run(run) for run in governed_and_not])
    assert fig.axes[1].get_ylabel() == "final distance to target (m)"
    assert "(" in fig.axes[0].get_ylabel()


def test_polar_plot_says_its_base_direction_convention_and_radial_quantity():
    from visualization.plots import plot_polar_success

    cells = [{"speed_percent": p, "direction_deg": d, "seed": 0, "feasible": True, "success": 1.0, "berthed": 1.0}
             for p in (5.0, 10.0) for d in (0.0, 90.0, 180.0, 270.0)]
    ax = plot_polar_success(cells, title="sgac").axes[0]
    assert "0.25 m/s" in ax.get_title() and "top speed" in ax.get_title()  # the base of the percentages
    assert "towards" in ax.get_title() and "counter-clockwise from +X" in ax.get_title()  # the direction convention
    assert "success rate" in ax.get_ylabel()  # the radial quantity
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(label.startswith("5 % of 0.25 m/s") for label in legend), legend


# ---- items 4 and 5: one viewer page; current and wind from every trajectory ---------------------------


def weather_pair(folder: Path) -> tuple[Path, Path]:
    """A still-water trajectory and one under a current and wind that ended at a contact at t = 28 s."""
    from visualization.synthetic import write_synthetic_trajectory

    still = write_synthetic_trajectory(folder / "a.csv", case=1, steps=60)
    source = read_trajectory(write_synthetic_trajectory(folder / "src.csv", case=2, steps=60))
    columns = {k: np.array(v)[:29] for k, v in source.columns.items()}
    sidecar = {k: v for k, v in source.sidecar.items() if k not in ("format", "version", "csv")}
    sidecar["disturbance"] = {"current_speed": 0.025, "current_direction_deg": 135.0, "wind_speed": 1.0,
                              "wind_direction_deg": 270.0, "gust_std": 0.0}
    sidecar["outcome"] = {"success": False, "berthed": False, "terminated_reason": "contact", "steps": 28}
    return still, write_trajectory(folder / "cur.csv", columns, sidecar)


def _scene_objects(trajs):
    import umsgpack

    rec, layout, legend, _ = build_scene(trajs)
    return rec, layout, legend, {path: umsgpack.unpackb(data) for kind, path, data in rec.commands if kind == "set_object"}


@pytest.mark.parametrize("order", ["still first", "current first"])
def test_current_and_wind_come_from_every_trajectory_inside_the_water(tmp_path, order):
    from visualization.scene import ARROW_CLEARANCE, ROOT, WATER_COLOUR

    still, current = weather_pair(tmp_path)
    paths = [still, current] if order == "still first" else [current, still]
    rec, layout, _, objects = _scene_objects([read_trajectory(p) for p in paths])
    drawn = {path.rsplit("/", 1)[-1]: obj for path, obj in objects.items() if path.startswith(f"{ROOT}/weather/")}
    assert set(drawn) == {"current", "wind"}, sorted(objects)
    water = np.array([(WATER_COLOUR >> s) & 0xFF for s in (16, 8, 0)])
    for name, obj in drawn.items():
        obj = obj["object"]
        xyz = np.frombuffer(obj["geometries"][0]["data"]["attributes"]["position"]["array"].data, dtype=np.float32).reshape(-1, 3)
        assert len(xyz) >= 6
        assert np.all(layout.reference_clearance(xyz[:, :2].astype(float)) > 0.5 * ARROW_CLEARANCE), name  # not over the walls
        colour = obj["materials"][0]["color"]
        rgb = np.array([(colour >> s) & 0xFF for s in (16, 8, 0)])
        assert abs(rgb.mean() - water.mean()) > 80, (name, hex(colour))  # stands out on the water
    rows = [item.label for item in rec.legend]
    assert any(r.startswith("current 0.025 m/s towards 135\u00b0 (from 315\u00b0)") for r in rows), rows
    assert any(r.startswith("wind 1 m/s towards 270\u00b0 (from 90\u00b0)") for r in rows), rows


def test_a_run_that_ended_early_says_so_on_the_page(tmp_path):
    from visualization.playback import export_html

    still, current = weather_pair(tmp_path)
    page = export_html([still, current], tmp_path / "v.html").read_text()
    assert "ended: contact at t = 28.0 s" in page  # the legend
    config = json.loads(page.split("var BERTH = ", 1)[1].split(";\n", 1)[0])
    assert config["ships"][1] == {"name": "ship 2", "end": 28.0, "ended": "contact"}  # the clock's "ended" line
    assert config["ships"][0]["ended"] is None and config["duration"] == 60.0
    for part in ('id="berth-legend"', 'id="berth-clock"', 'id="berth-camera"', "grid 1 m", "north arrow", "start"):
        assert part in page, part


def test_live_and_offline_pages_are_one_page(tmp_path):
    from visualization.playback import _scene_for, viewer_page

    still, current = weather_pair(tmp_path)
    trajectories, rec, layout, legend, duration = _scene_for([still, current], 1.0)
    offline = viewer_page(rec, layout, legend, 1.0, duration, "t")
    live = viewer_page(rec, layout, legend, 1.0, duration, "t", live=True)

    def without_scene(page: str) -> str:
        head, rest = page.split("var BERTH = ", 1)
        config, tail = rest.split(";\n", 1)
        config = {k: v for k, v in json.loads(config).items() if k != "live"}
        return head + json.dumps(config) + tail.split("var commands = ", 1)[0] + tail.split("var commands = ", 1)[1].split(";\n", 1)[1]

    assert without_scene(offline) == without_scene(live)


def test_the_server_says_nothing_per_connection_or_request(tmp_path):
    import subprocess
    import time
    import urllib.error
    import urllib.request

    from tornado.ioloop import IOLoop
    from tornado.websocket import websocket_connect

    still, current = weather_pair(tmp_path)
    proc, port, url = serve_on_a_free_port(["view", str(still), str(current), "--serve"], stderr=subprocess.PIPE)
    try:
        assert url == f"http://127.0.0.1:{port}/static/"
        page = fetch_when_served(url)
        assert 'id="berth-legend"' in page and '"live": true' in page and "ended: contact at t = 28.0 s" in page
        urllib.request.urlopen(f"http://127.0.0.1:{port}/favicon.ico", timeout=2).close()
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(f"http://127.0.0.1:{port}/static/no-such-file.js", timeout=2)

        async def receive() -> int:
            socket_ = await websocket_connect(f"ws://127.0.0.1:{port}/")
            count = 0
            while count < json.loads(page.split("var BERTH = ", 1)[1].split(";\n", 1)[0])["commands"]:
                assert await socket_.read_message() is not None
                count += 1
            socket_.close()
            return count

        assert IOLoop.current().run_sync(receive, timeout=10) > 10  # the whole scene, in the recorded order
        time.sleep(0.3)
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    lines = err.strip().splitlines()
    assert len(lines) == 3 and lines[-1].startswith("playing 2 trajectories"), lines  # the legend and the playing line
    assert not any("opened" in line or "closed" in line or "404" in line or "favicon" in line for line in lines)


# ---- the video -------------------------------------------------------------------------------------------


def test_video_gif_is_written_and_its_frames_read_back(tmp_path, capsys):
    from PIL import Image

    still, current = weather_pair(tmp_path)
    out = tmp_path / "berth.gif"  # (its folder must exist: tests/test_hardening_fourth.py)
    assert main(["view", str(still), str(current), "--video", str(out), "--speed", "20"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    with Image.open(out) as video:
        assert video.n_frames == 61  # one per 1 s step of the longer run (60 s)
        width, height = video.size
        assert width == 960 and height % 2 == 0 and height > 400
        video.seek(40)
        frame = np.asarray(video.convert("RGB"))
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 10


def test_video_mp4_is_written_and_its_frames_read_back(tmp_path, capsys):
    imageio = pytest.importorskip("imageio.v3", reason="the video extra (imageio, imageio-ffmpeg) is not installed")
    pytest.importorskip("imageio_ffmpeg")
    still, _ = weather_pair(tmp_path)
    out = tmp_path / "berth.mp4"
    assert main(["view", str(still), "--video", str(out), "--speed", "30"]) == 0
    frames = imageio.imread(out, plugin="FFMPEG", index=None)
    assert frames.shape[0] == 61 and frames.shape[2] == 960 and frames.shape[3] == 3


def test_video_of_an_unknown_format_is_one_line_and_writes_nothing(tmp_path, capsys):
    still, _ = weather_pair(tmp_path)
    assert main(["view", str(still), "--video", str(tmp_path / "out" / "berth.avi")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--video" in err and ".mp4 or .gif" in err
    assert not (tmp_path / "out").exists()
