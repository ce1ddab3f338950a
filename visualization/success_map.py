"""The success map of a pose test (``berth eval RUN --starts N --map FILE.png``, docs/training.md).

The harbour plane with each tested start pose as a small hull arrow at the bow, pointing along the
heading, coloured and marked by its outcome: succeeded (within the operating limits), berthed but a
limit broken, or failed; the approach region outlined; a handful of trajectories drawn over it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from fmu.errors import counted
from fmu.harbor.harbor import Harbor
from visualization.frame import draw_harbor
from visualization.plots import _figure

OUTCOMES = (  # (key, legend label, colour, marker)
    ("succeeded", "succeeded", "tab:green", "o"),
    ("limits", "berthed, a limit broken", "tab:orange", "s"),
    ("failed", "failed", "tab:red", "X"),
)
ARROW = 0.35  # m: the length of a pose's arrow


def outcome_of(result: dict[str, Any]) -> str:
    if result["success"]:
        return "succeeded"
    return "limits" if result["berthed"] else "failed"


def plot_success_map(harbor: Harbor, results: Sequence[dict[str, Any]], title: str,
                     trajectories: Sequence[tuple[np.ndarray, np.ndarray, bool]] = ()) -> Figure:
    """``results``: the pose test's per-pose records (X, Y, psi_deg, success, berthed);
    ``trajectories``: (X, Y, succeeded) of a few of them."""
    lo, hi = harbor.water.min(0), harbor.water.max(0)
    width = 9.0
    fig = _figure(width, max(3.5, width * (hi[1] - lo[1]) / (hi[0] - lo[0]) + 1.2))
    ax = fig.add_subplot(1, 1, 1)
    draw_harbor(ax, harbor)
    if harbor.approach is not None:
        ring = np.vstack([harbor.approach.polygon, harbor.approach.polygon[:1]])
        ax.plot(ring[:, 0], ring[:, 1], color="tab:blue", lw=1.2, ls=":", label="approach region", gid="map:region")
    for x, y, ok in trajectories:
        ax.plot(x, y, color="tab:green" if ok else "tab:red", lw=0.9, alpha=0.7, gid="map:trajectory")
    for key, label, colour, marker in OUTCOMES:
        group = [r for r in results if outcome_of(r) == key]
        if not group:
            continue
        x = np.array([r["X"] for r in group])
        y = np.array([r["Y"] for r in group])
        psi = np.radians([r["psi_deg"] for r in group])
        ax.quiver(x, y, ARROW * np.cos(psi), ARROW * np.sin(psi), color=colour, angles="xy", scale_units="xy",
                  scale=1.0, width=0.003, headwidth=4, gid=f"map:{key}")
        ax.plot(x, y, ls="none", marker=marker, ms=4, color=colour, label=f"{label} ({len(group)})", gid=f"map:{key}:poses")
    ax.set_xlim(lo[0] - 0.2, hi[0] + 0.2)
    ax.set_ylim(lo[1] - 0.2, hi[1] + 0.2)
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    return fig


def map_title(summary: dict[str, Any], label: str) -> str:
    low, high = summary["success_interval_95"]
    poses = summary["poses"]
    return (f"{label}: {summary['success_rate'] * poses:.0f} of {counted(poses, 'start pose')} "
            f"{'succeeds' if poses == 1 else 'succeed'} "
            f"({100 * summary['success_rate']:.0f} %, 95 % interval {100 * low:.0f}-{100 * high:.0f} %)\n"
            "arrow: the bow and the heading at the start; colour: the outcome")

