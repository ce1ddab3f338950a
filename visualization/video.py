"""``berth view --video FILE.mp4|FILE.gif``: the viewer's scene as a video, one frame per trajectory step.

The frames are a top view of the harbour plane drawn by matplotlib (Agg), not meshcat renders:
rendering the WebGL scene needs a browser (headless Chromium and a frame-by-frame capture), which a
plain ``pip install`` does not bring. The frame holds what the viewer's top view shows: water,
walls and obstacles, the berth zone and target, the scale grid and north arrow, the current and
wind (``visualization.scene.weathers``, the same arrows inside the water), each ship's path with
its start and end markers and its hull at the frame's time, the legend and the clock (with the
runs that ended early by then). GIF is written by Pillow; MP4 by imageio with imageio-ffmpeg
(the ``video`` extra, docs/viewer.md).
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon as PolygonPatch

from fmu.errors import UserError
from fmu.files import check_output_file, check_suffix, scratch_folder
from fmu.trajectory import Trajectory
from visualization.layout import bounds, hull_of, layout_of
from visualization.meshes import as_polygon, pose_polygon
from visualization.output import write_files
from visualization.runs import input_files, load_trajectories
from visualization.scene import (CONTACT_COLOUR, CURRENT_COLOUR, CURRENT_DRIFT, SHIP_COLOURS, WIND_SCALE,
                                 ARROW_SPAN, arrows_inside, grid_step, run_end, trajectory_labels, weather_text, weathers)

FORMATS = (".mp4", ".gif")
MAX_FPS = 50.0  # frames per second at most: a faster --speed skips steps
VIDEO_WIND_COLOUR = 0x666666  # the wind on the figure's white (the viewer's near-white is for its blue water)
WIDTH_PX = 960  # frame width (even, as H.264 wants); the height follows the harbour's aspect
HEIGHT_PX = (120, 4 * WIDTH_PX)  # ... within these (a 10 km x 6 m harbour was 0 px high, 6 m x 10 km 1.4 million)
MAX_FRAMES = 20_000  # about 10 minutes of drawing; a longer video is refused (raise --speed to skip steps)


def _hex(colour: int) -> str:
    return f"#{colour:06x}"


def frame_rows(trajectories: list[Trajectory], speed: float) -> tuple[np.ndarray, float]:
    """The trajectory times (s) of the frames and the frame rate: one frame per 1 s step played
    ``speed`` times as fast (so ``speed`` frames per second), steps skipped beyond :data:`MAX_FPS`."""
    duration = max(float(t["time"][-1] - t["time"][0]) for t in trajectories)
    step = max(1, math.ceil(speed / MAX_FPS))
    frames = math.floor(duration / step + 1e-9) + 1
    if frames > MAX_FRAMES:
        raise UserError(f"the video would have {frames:,} frames ({duration:g} s played at x{speed:g}, more than "
                        f"{MAX_FRAMES:,}): raise --speed (beyond {MAX_FPS:g} steps are skipped)", field="speed")
    times = np.arange(0.0, duration + 1e-9, float(step))
    return times, max(speed / step, 1e-3)


class _Frames:
    """The static part drawn once, the ships and the clock moved per frame."""

    def __init__(self, trajectories: list[Trajectory]) -> None:
        from visualization.plots import draw_harbor

        self.trajectories = trajectories
        layout = layout_of(trajectories[0].sidecar, trajectories[0].path)
        xmin, ymin, xmax, ymax = bounds(layout)
        height = min(max(2 * round(WIDTH_PX * (ymax - ymin + 2.0) / (xmax - xmin + 1.0) / 2), HEIGHT_PX[0]), HEIGHT_PX[1])
        self.fig = Figure(figsize=(WIDTH_PX / 100, height / 100), dpi=100)
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.fig.add_axes((0.06, 0.06, 0.92, 0.78))
        self.ax = ax
        draw_harbor(ax, layout)
        step = grid_step(layout)
        ax.set_xticks(np.arange(math.ceil(xmin / step) * step, xmax + 1e-9, step))
        ax.set_yticks(np.arange(math.ceil(ymin / step) * step, ymax + 1e-9, step))
        ax.grid(alpha=0.35)
        ax.set_xlim(xmin - 0.3, xmax + 0.6)
        ax.set_ylim(ymin - 0.3, ymax + 0.3)
        ax.annotate("N", xy=(xmax + 0.4, ymax), xytext=(xmax + 0.4, ymax - 0.8), ha="center",
                    arrowprops={"arrowstyle": "->"}, fontsize=9)
        labels = trajectory_labels(trajectories)
        rows = []
        span = ARROW_SPAN * min(xmax - xmin, ymax - ymin)
        for k, weather in enumerate(weathers(trajectories)):
            for speed, direction_deg, what, colour, scale in (
                    (weather.current_speed, weather.current_direction_deg, "current", CURRENT_COLOUR, CURRENT_DRIFT),
                    (weather.wind_speed, weather.wind_direction_deg, "wind", VIDEO_WIND_COLOUR, WIND_SCALE)):
                if speed <= 0:
                    continue
                direction = math.radians(direction_deg)
                length = min(scale * speed, span * (1.5 if what == "wind" else 1.0))
                grid = np.array([[xmin + (xmax - xmin) * a, ymin + (ymax - ymin) * b]
                                 for a in np.linspace(0.2, 0.8, 4) + (0.1 if what == "wind" else 0.0)
                                 for b in (0.3 + 0.05 * k, 0.7 - 0.05 * k)])
                starts = arrows_inside(layout, grid - 0.5 * length * np.array([math.cos(direction), math.sin(direction)]),
                                       direction, length)
                for start in starts[: 1 if what == "wind" else None]:
                    ax.annotate("", xy=start + length * np.array([math.cos(direction), math.sin(direction)]), xytext=start,
                                arrowprops={"arrowstyle": "->", "color": _hex(colour), "lw": 1.4})
                rows.append(weather_text(speed, direction_deg, what))
        self.ships = []
        for i, (traj, label) in enumerate(zip(trajectories, labels)):
            colour = _hex(SHIP_COLOURS[i % len(SHIP_COLOURS)])
            ax.plot(traj["X"], traj["Y"], color=colour, lw=1.0, alpha=0.7, label=f"ship {i + 1}: {label}")
            ax.plot([traj["X"][0]], [traj["Y"][0]], "o", mfc="none", color=colour, ms=8)
            ax.plot([traj["X"][-1]], [traj["Y"][-1]], "s", mfc="none", ms=8,
                    color=_hex(CONTACT_COLOUR) if run_end(traj) else colour)
            patch = PolygonPatch(np.zeros((3, 2)), closed=True, facecolor=colour, edgecolor="black", lw=0.6)
            ax.add_patch(patch)
            self.ships.append((traj, as_polygon(hull_of(traj).polygon()), patch))
        ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.01), fontsize=7, frameon=False, ncol=1)
        note = "; ".join(rows + [f"grid {step:g} m", "o start, \u25a1 end (red: ended early)"])
        self.fig.text(0.98, 0.975, note, ha="right", va="top", fontsize=7)
        self.clock = self.fig.text(0.98, 0.93, "", ha="right", va="top", fontsize=9)

    def draw(self, t: float, duration: float) -> np.ndarray:
        """The frame at trajectory time ``t`` as an (h, w, 3) uint8 array."""
        ended = []
        for i, (traj, hull, patch) in enumerate(self.ships):
            k = int(min(np.searchsorted(traj["time"] - traj["time"][0], t + 1e-9, side="right") - 1, len(traj) - 1))
            patch.set_xy(pose_polygon(hull, traj["X"][k], traj["Y"][k], traj["psi"][k]))
            end, reason = float(traj["time"][-1] - traj["time"][0]), run_end(traj)
            if reason and t >= end - 1e-9:
                ended.append(f"ship {i + 1} ended: {reason} at t = {end:.1f} s")
        self.clock.set_text("  ".join([f"t = {t:.1f} s of {duration:.1f} s", *ended]))
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def video_bytes(trajectories: list[Trajectory], suffix: str, speed: float) -> bytes:
    """The video file's bytes (``.gif`` or ``.mp4``) of the trajectories at ``speed``."""
    times, fps = frame_rows(trajectories, speed)
    frames = _Frames(trajectories)
    duration = float(times[-1])
    images = (frames.draw(float(t), duration) for t in times)
    if suffix == ".gif":
        from PIL import Image

        pictures = [Image.fromarray(image).quantize(colors=128) for image in images]
        buffer = io.BytesIO()
        pictures[0].save(buffer, format="GIF", save_all=True, append_images=pictures[1:],
                         duration=max(20, round(1000.0 / fps)), loop=0)
        return buffer.getvalue()
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the writer's ffmpeg)
    except ImportError:
        raise UserError("writing MP4 needs imageio and imageio-ffmpeg (pip install 'usv-berthing[video]'); "
                        "a .gif needs only Pillow", field="video") from None
    with scratch_folder("berth-video-") as folder:
        path = folder / "video.mp4"
        with imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=2,
                                ffmpeg_log_level="error") as writer:
            for image in images:
                writer.append_data(image)
        return path.read_bytes()


def write_video(inputs: Iterable[str | os.PathLike], out: str | os.PathLike, speed: float = 1.0) -> Path:
    """Write the video of the trajectories (CSV files and/or run directories) to ``out`` (.mp4 or .gif)."""
    from visualization.playback import check_speed

    out = Path(out)
    suffix = check_suffix(out, FORMATS, "the video", field="video").suffix.lower()
    check_output_file(out, field="video")  # its folder must exist (docs/reliability.md)
    check_speed(speed)
    trajectories = load_trajectories(inputs)
    data = video_bytes(trajectories, suffix, speed)
    write_files(out.parent, {out.name: data}, "video", inputs=input_files(trajectories))
    return out
