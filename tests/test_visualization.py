"""The meshcat scene, the offline HTML export, the server and `berth view` errors."""

from __future__ import annotations

import json
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from refusals import fetch_when_served, serve_on_a_free_port
import umsgpack

from fmu.trajectory import read_trajectory
from rlfd.cli import main
from visualization.synthetic import write_synthetic_trajectory
from fmu.harbor.geometry import signed_area
from visualization.meshes import centroid, extrude, flat_mesh, wall_segments
from fmu.harbor.harbor import paper_harbor
from visualization.layout import layout_of
from visualization.playback import export_html
from visualization.scene import ROOT, SHIP_COLOURS, build_scene, lighter
from viz_helpers import make_run, rewrite


@pytest.fixture(scope="module")
def traj_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("traj")
    for case in (1, 2):
        write_synthetic_trajectory(folder / f"case{case}.csv", case=case, steps=90)
    return folder


def run_cli(args: list[str], capsys) -> tuple[int, str, str]:
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


# --- geometry -------------------------------------------------------------------------------------


def test_flat_mesh_covers_a_non_convex_outline_exactly():
    u_shape = np.array([[0, 0], [3, 0], [3, 3], [2, 3], [2, 1], [1, 1], [1, 3], [0, 3]], dtype=float)
    for poly in (u_shape, u_shape[::-1]):
        vertices, faces = flat_mesh(poly, 0.25)
        assert np.all(vertices[:, 2] == 0.25)
        tris = [vertices[f, :2] for f in faces]
        areas = [signed_area(t) for t in tris]
        assert min(areas) > 0  # every triangle counter-clockwise (facing up), none degenerate
        assert sum(areas) == pytest.approx(abs(signed_area(poly)))
        for t in tris:  # no triangle pokes into the notch of the U
            c = centroid(t)
            assert not (1 < c[0] < 2 and c[1] > 1)


def test_extrusion_is_a_closed_prism():
    square = np.array([[0, 0], [2, 0], [2, 1], [0, 1]], dtype=float)
    vertices, faces = extrude(square, 0.0, 0.5)
    assert faces.max() < len(vertices)
    assert set(np.round(vertices[:, 2], 6)) == {0.0, 0.5}
    # volume by the divergence theorem equals area x height when faces are consistently oriented outward
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    volume = np.sum(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6.0
    assert volume == pytest.approx(2 * 1 * 0.5)


def test_walls_lie_outside_the_water():
    water = paper_harbor().water
    walls = wall_segments(water, 0.2)
    assert len(walls) == 4
    for wall in walls:
        c = centroid(wall)
        assert not (0 < c[0] < 10 and 0 < c[1] < 6)


# --- scene -----------------------------------------------------------------------------------------


def _commands(rec):
    return [umsgpack.unpackb(data) for _, _, data in rec.commands]


def test_animation_keys_follow_the_trajectory_at_the_speed_factor(traj_dir):
    trajs = [read_trajectory(traj_dir / "case1.csv"), read_trajectory(traj_dir / "case2.csv")]
    rec, _, legend, duration = build_scene(trajs, speed=2.5)
    assert duration == pytest.approx(90.0)
    assert [item.colour for item in legend] == list(SHIP_COLOURS[:2])
    animation = [c for c in _commands(rec) if c["type"] == "set_animation"]
    assert len(animation) == 1
    clips = {a["path"]: a["clip"] for a in animation[0]["animations"]}
    assert set(clips) == {f"{ROOT}/ships/0", f"{ROOT}/ships/1"}
    for i, traj in enumerate(trajs):
        tracks = {t["name"]: t["keys"] for t in clips[f"{ROOT}/ships/{i}"]["tracks"]}
        times = [k["time"] for k in tracks[".position"]]
        np.testing.assert_allclose(times, traj["time"] / 2.5)
        positions = np.array([k["value"] for k in tracks[".position"]])
        np.testing.assert_allclose(positions[:, :2], np.column_stack([traj["X"], traj["Y"]]))
        quats = np.array([k["value"] for k in tracks[".quaternion"]])  # three.js order x, y, z, w
        yaw = 2 * np.arctan2(quats[:, 2], quats[:, 3])
        np.testing.assert_allclose(np.cos(yaw), np.cos(traj["psi"]), atol=1e-9)
        np.testing.assert_allclose(np.sin(yaw), np.sin(traj["psi"]), atol=1e-9)


def test_scene_draws_harbor_obstacles_zone_and_contacts(tmp_path, traj_dir):
    harbor = paper_harbor().to_dict()
    del harbor["approach"]  # the paper's region covers the water the pier takes
    harbor["obstacles"] = [
        {"name": "L pier", "kind": "pier", "polygon": [[4, 6], [4, 4], [6, 4], [6, 4.4], [4.4, 4.4], [4.4, 6]]},
        {"name": "tanker", "kind": "moored_ship", "polygon": [[7, 0], [9, 0], [9, 0.5], [7, 0.5]]},
    ]
    src = read_trajectory(traj_dir / "case1.csv")
    path = rewrite(traj_dir / "case1.csv", tmp_path / "crash.csv", lambda c: {**c, "contact": (np.arange(len(c["time"])) == 30).astype(float)})
    side = src.sidecar | {"harbor": harbor}
    path.with_suffix(".json").write_text(json.dumps(side))
    rec, layout, _, _ = build_scene([read_trajectory(path)])
    paths = [p for _, p, _ in rec.commands]
    assert f"{ROOT}/harbor/obstacles/0-L pier" in paths and f"{ROOT}/harbor/obstacles/1-tanker" in paths
    assert f"{ROOT}/harbor/zone" in paths
    contacts = [c for c in _commands(rec) if c["path"].startswith(f"{ROOT}/contacts/0/") and c["type"] == "set_transform"]
    assert len(contacts) == 1
    matrix = np.array(contacts[0]["matrix"]).reshape(4, 4).T
    np.testing.assert_allclose(matrix[:2, 3], [src["X"][30], src["Y"][30]])
    assert len(layout.obstacles) == 2


def test_path_colour_never_equals_the_ship_colour():
    for colour in SHIP_COLOURS:
        assert lighter(colour) != colour


def test_malformed_harbor_is_a_user_error():
    from fmu.errors import UserError

    with pytest.raises(UserError, match=r"x\.json: harbor.*obstacles\[0\]"):
        layout_of({"harbor": {**paper_harbor().to_dict(), "obstacles": [{"name": "bad", "kind": "pier", "polygon": [[0, 0], [1, 1]]}]}}, "x.csv")


# --- offline HTML ------------------------------------------------------------------------------------


def test_static_html_is_self_contained(traj_dir, tmp_path):
    out = export_html([traj_dir / "case1.csv", traj_dir / "case2.csv"], tmp_path / "berth.html", speed=2)
    page = out.read_text()
    assert "MeshCat.Viewer" in page and "handle_command_bytearray" in page
    assert not re.search(r"<script[^>]+src\s*=", page, re.I)
    assert not re.search(r"<link[^>]+href\s*=", page, re.I)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page, re.I)
    assert not re.search(r"""(fetch|import)\s*\(\s*["']https?://""", page)
    assert "case1 · scripted · case 1 · berthed" in page and "case2" in page  # the legend


def test_view_cli_writes_html_for_a_run_directory(tmp_path, capsys):
    run = make_run(tmp_path, "run", "sgac", 1, 0, [-100.0, -90.0])
    code, out, err = run_cli(["view", str(run), "--html", str(tmp_path / "v.html"), "--speed", "3"], capsys)
    assert code == 0, err
    assert out.strip() == str(tmp_path / "v.html")
    assert "case1_seed0" in (tmp_path / "v.html").read_text()


# --- bad input -----------------------------------------------------------------------------------------


def _bad_inputs(traj_dir: Path, tmp_path: Path) -> dict[str, tuple[Path, str]]:
    good = traj_dir / "case1.csv"
    missing = tmp_path / "missing.csv"
    text = good.read_text().splitlines()
    keep = [i for i, name in enumerate(text[0].split(",")) if name != "psi"]
    missing.write_text("\n".join(",".join(row.split(",")[i] for i in keep) for row in text) + "\n")
    shutil.copy(good.with_suffix(".json"), missing.with_suffix(".json"))
    empty = tmp_path / "empty.csv"
    empty.write_text(text[0] + "\n")
    shutil.copy(good.with_suffix(".json"), empty.with_suffix(".json"))

    def nan_pose(columns):
        columns["Y"][7] = np.nan
        return columns

    nan = rewrite(good, tmp_path / "nan.csv", nan_pose)
    run = tmp_path / "run_without_eval"
    run.mkdir()
    (run / "metrics.csv").write_text("episode,steps,return,success,final_distance,lambda,wall_time\n")
    return {
        "missing columns": (missing, "missing column(s) psi"),
        "no rows": (empty, "no rows"),
        "NaN pose": (nan, "column Y is not finite at row 8"),
        "run dir without trajectories": (run, "no trajectories"),
    }


def test_bad_inputs_are_one_line_errors(traj_dir, tmp_path, capsys):
    for what, (path, message) in _bad_inputs(traj_dir, tmp_path).items():
        code, out, err = run_cli(["view", str(path), "--html", str(tmp_path / "x.html")], capsys)
        assert code == 2, what
        assert err.count("\n") == 1 and message in err and str(path) in err, (what, err)
        assert "Traceback" not in err
    assert not (tmp_path / "x.html").exists()


def test_serve_on_a_busy_port_is_a_one_line_error(traj_dir, capsys):
    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        port = blocker.getsockname()[1]
        code, out, err = run_cli(["view", str(traj_dir / "case1.csv"), "--serve", "--port", str(port)], capsys)
    assert code == 2
    assert err.count("\n") == 1 and "--port: " in err and f":{port} is already in use" in err


def test_serve_prints_the_url_and_serves_the_viewer(traj_dir):
    berth = Path(sys.executable).with_name("berth")  # the console script itself
    proc, port, url = serve_on_a_free_port(["view", str(traj_dir / "case1.csv"), "--serve"], command=[str(berth)],
                                           stderr=subprocess.PIPE)
    try:
        assert url == f"http://127.0.0.1:{port}/static/"
        body = fetch_when_served(url)
        assert "MeshCat.Viewer" in body and "viewer.connect" in body
    finally:
        proc.terminate()
        proc.wait(timeout=10)
