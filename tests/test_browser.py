"""The offline viewer in a real browser: headless Chromium renders the HTML with software WebGL.

The page's URL fragment ``#t=SECONDS`` pauses the animation at that trajectory time; its top-down
orthographic camera maps the harbor plane linearly to pixels (``top_down_pixel``). At two times the
ship's deck (an unlit mesh in the ship's exact colour) must appear where the trajectory puts it, and
the yellow bow marker ahead of it, on the bow side.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fmu.trajectory import read_trajectory
from visualization.synthetic import write_synthetic_trajectory
from visualization.meshes import pose_polygon
from visualization.layout import layout_of
from visualization.playback import export_html, top_down_pixel
from visualization.layout import hull_from_sidecar
from visualization.scene import BOW_COLOUR, BOW_RADIUS, SHIP_COLOURS, ship_reference_centroid

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs Debian's chromium)")

WIDTH, HEIGHT = 1000, 640
TOLERANCE_PX = 3.0


def _chromium(profile: Path, size: tuple[int, int], url: str, *action: str) -> subprocess.CompletedProcess:
    """Headless Chromium on ``url``; ``--virtual-time-budget`` lets a live page receive its scene first."""
    cmd = [
        CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
        "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
        f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}", "--virtual-time-budget=3000", *action, url,
    ]
    return subprocess.run(cmd, check=True, capture_output=True, timeout=60, text=True)


def screenshot(page: Path | str, fragment: str, out: Path, profile: Path, size: tuple[int, int] = (WIDTH, HEIGHT)) -> np.ndarray:
    url = page if isinstance(page, str) else page.resolve().as_uri()
    _chromium(profile, size, f"{url}#{fragment}", f"--screenshot={out}")
    image = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert image.shape == (size[1], size[0], 3)
    return image


def blob(image: np.ndarray, colour: int, tolerance: int = 6) -> np.ndarray:
    """(n, 2) pixel-centre coordinates (x right, y down) of the pixels of one colour."""
    rgb = np.array([(colour >> 16) & 0xFF, (colour >> 8) & 0xFF, colour & 0xFF])
    mask = np.all(np.abs(image - rgb) <= tolerance, axis=2)
    rows, cols = np.nonzero(mask)
    return np.column_stack([cols + 0.5, rows + 0.5])


@pytest.fixture(scope="module")
def page(tmp_path_factory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("browser")
    traj = write_synthetic_trajectory(folder / "case1.csv", case=1, steps=60)
    return export_html([traj], folder / "berth.html", speed=2.0), traj


def test_ship_is_drawn_where_the_trajectory_puts_it(page, tmp_path):
    html, traj_path = page
    traj = read_trajectory(traj_path)
    layout = layout_of(traj.sidecar, traj.path)
    deck_centroid = ship_reference_centroid(traj)
    centres = []
    for k in (12, 40):  # trajectory times (s); the page's speed factor 2 must not change what #t means
        image = screenshot(html, f"t={k}&legend=hide", tmp_path / f"t{k}.png", tmp_path / "profile")
        assert len(np.unique(image.reshape(-1, 3), axis=0)) > 50, "nothing rendered"
        x, y, psi = traj["X"][k], traj["Y"][k], traj["psi"][k]
        expected = top_down_pixel(layout, *pose_polygon(deck_centroid[None, :], x, y, psi)[0], WIDTH, HEIGHT)
        deck = blob(image, SHIP_COLOURS[0])
        assert len(deck) > 30, f"t={k}: ship colour not found"
        found = deck.mean(axis=0)
        assert np.hypot(*(found - expected)) < TOLERANCE_PX, (k, found, expected)
        bow = blob(image, BOW_COLOUR, tolerance=40)
        assert len(bow) > 3, f"t={k}: bow marker not found"
        marker = np.array([[hull_from_sidecar(traj.sidecar).bow_offset + BOW_RADIUS, 0.0]])  # just ahead of the bow
        bow_px = top_down_pixel(layout, *pose_polygon(marker, x, y, psi)[0], WIDTH, HEIGHT)
        assert np.hypot(*(bow.mean(axis=0) - bow_px)) < TOLERANCE_PX, (k, bow.mean(axis=0), bow_px)
        centres.append(found)
    assert np.hypot(*(centres[1] - centres[0])) > 20, "the ship did not move between the two times"


# ---- the live and the offline page fit the whole harbour, with the legend (issue 32) -------------------

SIZES = ((1200, 800), (1600, 900))


def wall_box(image: np.ndarray) -> tuple[float, float, float, float]:
    """Bounding box (x0, y0, x1, y1 in pixels) of the grey wall pixels (lit grey: r, g, b close, mid-dark)."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    grey = (abs(r - g) < 14) & (abs(g - b) < 18) & (r > 60) & (r < 175)
    assert grey.sum() > 500, "no walls found"
    cols = np.flatnonzero(grey.sum(axis=0) > 0.5 * grey.sum(axis=0).max())  # the side walls: long grey columns
    rows = np.flatnonzero(grey.sum(axis=1) > 0.5 * grey.sum(axis=1).max())  # the top and bottom walls
    return float(cols.min()), float(rows.min()), float(cols.max() + 1), float(rows.max() + 1)


@pytest.fixture(scope="module")
def live_and_offline(tmp_path_factory):
    """The offline file and a live `berth view --serve` (127.0.0.1 only) of one trajectory."""
    from refusals import serve_on_a_free_port

    folder = tmp_path_factory.mktemp("pages")
    traj = write_synthetic_trajectory(folder / "case1.csv", case=1, steps=30)
    offline = export_html([traj], folder / "berth.html")
    proc, port, url = serve_on_a_free_port(["view", str(traj), "--serve", "--host", "127.0.0.1"], stderr=subprocess.DEVNULL)
    try:
        assert url == f"http://127.0.0.1:{port}/static/"
        yield {"offline": offline, "live": url}, read_trajectory(traj)
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("mode", ["offline", "live"])
def test_the_whole_harbour_is_in_the_frame_and_centred(live_and_offline, mode, size, tmp_path):
    from visualization.scene import WALL_THICKNESS

    pages, traj = live_and_offline
    image = screenshot(pages[mode], "t=10&legend=hide", tmp_path / "shot.png", tmp_path / "profile", size)
    x0, y0, x1, y1 = wall_box(image)
    layout = layout_of(traj.sidecar, traj.path)
    w = layout.water
    outer = WALL_THICKNESS  # the walls lie outside the water, as thick as this
    left, top = top_down_pixel(layout, w[:, 0].min() - outer, w[:, 1].max() + outer, *size)
    right, bottom = top_down_pixel(layout, w[:, 0].max() + outer, w[:, 1].min() - outer, *size)
    assert 0 < x0 and 0 < y0 and x1 < size[0] and y1 < size[1], (mode, (x0, y0, x1, y1))  # every wall inside the frame
    assert abs(x0 - left) < 6 and abs(x1 - right) < 6 and abs(y0 - top) < 6 and abs(y1 - bottom) < 6, \
        (mode, (x0, y0, x1, y1), (left, top, right, bottom))
    assert abs((x0 + x1) / 2 - size[0] / 2) < 4 and abs((y0 + y1) / 2 - size[1] / 2) < 4  # centred


@pytest.mark.parametrize("mode", ["offline", "live"])
def test_both_pages_show_the_legend_clock_and_camera_button(live_and_offline, mode, tmp_path):
    pages, _ = live_and_offline
    url = pages[mode] if isinstance(pages[mode], str) else pages[mode].resolve().as_uri()
    dom = _chromium(tmp_path / "profile", SIZES[0], url + "#t=10", "--dump-dom").stdout
    assert 'data-berth-ready="1"' in dom, mode  # the page set itself up on the whole scene
    for part in ('id="berth-legend"', "scripted · case 1", "grid 1 m", "north arrow", 'id="berth-camera"'):
        assert part in dom, (mode, part)
    clock = dom.split('id="berth-clock">', 1)[1].split("<", 1)[0]
    assert clock.startswith("t = 10.0 s of 30.0 s"), clock
