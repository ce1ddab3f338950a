"""usv-berthing visualization: meshcat playback, offline HTML and matplotlib figures.

Reads trajectory CSV + JSON sidecars and run directories; imports neither torch nor ``rlfd``.
The facade (imported lazily, so ``import visualization`` stays light):

    export_html(inputs, out_html, speed=1.0) -> Path      # offline viewer (berth view --html)
    serve(inputs, host="127.0.0.1", port=7000, speed=1.0)  # meshcat server (berth view --serve)
    write_video(inputs, out, speed=1.0) -> Path           # berth view --video (.mp4 or .gif)
    write_figures(inputs, out_dir, hull_every=10) -> list[Path]   # berth plot
    write_synthetic_trajectory(path, case=1, steps=150) -> Path   # scripted demo trajectory (numpy twin)

``inputs`` mixes trajectory CSV paths and run directories (their eval/ trajectories).
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from visualization.mplbackend import check_matplotlib_backend

_FACADE = {
    "export_html": "visualization.playback",
    "serve": "visualization.playback",
    "write_figures": "visualization.plots",
    "write_video": "visualization.video",
    "write_synthetic_trajectory": "visualization.synthetic",
}

__all__ = sorted(_FACADE)


def __getattr__(name: str) -> Any:
    if name in _FACADE:
        return getattr(import_module(_FACADE[name]), name)
    raise AttributeError(f"module 'visualization' has no attribute {name!r}")


check_matplotlib_backend()  # before any module of this package imports matplotlib
