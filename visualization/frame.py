"""The harbour plane as one RGB frame (matplotlib Agg, no pyplot state), and a window that shows frames.

``USVBerthing-v0`` renders with these (docs/viewer.md, "Rendering the environment"): ``render_mode
"rgb_array"`` returns :meth:`FrameRenderer.frame` (water, walls and obstacles, the redundancy
outline, the berth zone and target, the hull at its pose and its track), ``"human"`` shows the same
frames in a :class:`FrameWindow`. The harbour is drawn once per renderer; a frame only moves the
hull and extends the track.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon as PolygonPatch

from fmu.harbor.harbor import Harbor
from fmu.vessel import PAPER_HULL, Hull
from visualization.layout import bounds, redundancy_box, zone_polygon
from visualization.meshes import as_polygon, pose_polygon

FRAME_SIZE = (640, 480)  # width, height in pixels (even: video encoders need it)
DPI = 80


def draw_harbor(ax, layout: Harbor) -> None:
    """Water outline, obstacles, redundancy box (dashed), berth zone and target pose."""
    water = np.vstack([layout.water, layout.water[:1]])
    ax.plot(water[:, 0], water[:, 1], color="0.25", lw=1.5, gid="harbor:water")
    for obstacle in layout.obstacles:
        ax.add_patch(PolygonPatch(obstacle.polygon, closed=True, facecolor="0.6", edgecolor="0.3", label=None))
    box = redundancy_box(layout)
    if box is not None:
        loop = np.vstack([box, box[:1]])
        ax.plot(loop[:, 0], loop[:, 1], color="0.55", lw=0.8, ls="--", gid="harbor:redundancy")
    ax.add_patch(PolygonPatch(zone_polygon(layout), closed=True, facecolor="tab:green", alpha=0.3, edgecolor="tab:green", label="berth zone"))
    ax.plot([layout.target[0]], [layout.target[1]], marker="*", color="tab:green", ms=10, ls="none", gid="harbor:target")
    ax.set_aspect("equal")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")


class FrameRenderer:
    """Frames of one harbour and hull: :meth:`frame` of a track of poses (X, Y, psi) -> (H, W, 3) uint8."""

    def __init__(self, harbor: Harbor, hull: Hull = PAPER_HULL, size: tuple[int, int] = FRAME_SIZE) -> None:
        width, height = size
        self.figure = Figure(figsize=(width / DPI, height / DPI), dpi=DPI)
        self.canvas = FigureCanvasAgg(self.figure)
        ax = self.figure.add_axes((0.09, 0.1, 0.88, 0.82))
        ax.set_facecolor("0.85")  # land
        ax.add_patch(PolygonPatch(harbor.water, closed=True, facecolor="#dcebf7", edgecolor="none", gid="water"))
        draw_harbor(ax, harbor)
        xmin, ymin, xmax, ymax = bounds(harbor)
        ax.set_xlim(xmin - 0.3, xmax + 0.3)
        ax.set_ylim(ymin - 0.3, ymax + 0.3)
        self.axes, self.name = ax, harbor.name
        self.body = as_polygon(hull.polygon())
        (self.track,) = ax.plot([], [], color="tab:blue", lw=1.2, gid="track")
        self.hull = PolygonPatch(self.body, closed=True, facecolor="tab:blue", edgecolor="navy", lw=1.0, gid="hull")
        ax.add_patch(self.hull)

    def frame(self, poses: np.ndarray, step: int | None = None) -> np.ndarray:
        """The harbour with the hull at the last pose of ``poses`` ((n, 3): X, Y, psi) and the track through them."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        x, y, psi = poses[-1]
        self.hull.set_xy(pose_polygon(self.body, x, y, psi))
        self.track.set_data(poses[:, 0], poses[:, 1])
        self.axes.set_title(self.name if step is None else f"{self.name}: step {step}", fontsize=10)
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


class FrameWindow:
    """Frames shown in a matplotlib window (pyplot), updated in place. Without an interactive backend
    (no display: see :func:`display_problem`) it shows nothing."""

    def __init__(self, title: str = "USVBerthing-v0") -> None:
        self.title, self.figure, self.image = title, None, None

    def show(self, frame: np.ndarray) -> None:
        if display_problem() is not None:
            return
        from matplotlib import pyplot as plt

        if self.figure is None:
            self.figure = plt.figure(self.title, figsize=(FRAME_SIZE[0] / DPI, FRAME_SIZE[1] / DPI), dpi=DPI)
            ax = self.figure.add_axes((0.0, 0.0, 1.0, 1.0))
            ax.set_axis_off()
            self.image = ax.imshow(frame)
        else:
            self.image.set_data(frame)
        plt.pause(0.001)  # draws and runs the window's event loop for a moment

    def close(self) -> None:
        if self.figure is not None:
            from matplotlib import pyplot as plt

            plt.close(self.figure)
            self.figure = None


def display_problem() -> str | None:
    """Why matplotlib cannot open a window (its backend is not an interactive one), or None."""
    import matplotlib
    from matplotlib.backends import BackendFilter, backend_registry

    backend = matplotlib.get_backend()
    if backend.lower() in backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE):
        return (f"render_mode 'human' shows the frames in a matplotlib window, and matplotlib's backend {backend!r} "
                "cannot open one (no display?): nothing is shown; render_mode 'rgb_array' returns them")
    return None
