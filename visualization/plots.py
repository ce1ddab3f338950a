"""The paper's figures with matplotlib (Agg, no pyplot state): harbor plane (Fig. 5), time histories
(Figs. 6-11), learning curves (Figs. 12-15), and the robustness polar plot. Each function returns the Figure; lines carry a ``gid``
(``path:<stem>``, ``<signal>:<stem>``, ``return:<algo>:<case>``) so callers and tests can find them.
"""

from __future__ import annotations

import io
import math
import os
import textwrap
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon as PolygonPatch

from fmu.errors import UserError, note
from fmu.names import safe_name
from fmu.trajectory import Trajectory, sidecar_path
from visualization.frame import draw_harbor
from visualization.meshes import as_polygon, pose_polygon
from visualization.layout import bounds, hull_of, layout_of
from visualization.output import write_files
from visualization.runs import Run, group_labels, group_runs, read_drawable, resolve_inputs
from visualization.scene import trajectory_labels

# (column, axis label) of the time histories; r and psi are drawn in degrees (:func:`shown_signal`).
SIGNALS: tuple[tuple[str, str], ...] = (
    ("u", "u (m/s)"), ("v", "v (m/s)"), ("r", "r (deg/s)"), ("X", "X of the bow (m)"), ("Y", "Y of the bow (m)"),
    ("psi", "psi (deg)"), ("tau_u", "tau_u (N)"), ("tau_r", "tau_r (N m)"),
)
TIME_HISTORY_RUNS = 10  # trajectories drawn in one time-history figure (one colour each); the rest are named on stderr


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def plot_harbor_plane(trajectories: Sequence[Trajectory], hull_every: int = 10) -> Figure:
    """Fig. 5: paths of the bow in the harbor plane with the hull outline every ``hull_every`` steps."""
    assert trajectories and hull_every >= 1
    layout = layout_of(trajectories[0].sidecar, trajectories[0].path)
    xmin, ymin, xmax, ymax = bounds(layout)
    fig = _figure(10.0, 10.0 * (ymax - ymin + 1.0) / (xmax - xmin + 1.0) + 0.8)
    ax = fig.add_subplot()
    draw_harbor(ax, layout)
    for i, (traj, label) in enumerate(zip(trajectories, trajectory_labels(list(trajectories)))):
        colour = f"C{i % 10}"
        stem = traj.path.stem
        ax.plot(traj["X"], traj["Y"], color=colour, lw=1.5, label=label, gid=f"path:{stem}")
        hull = as_polygon(hull_of(traj).polygon())
        rows = list(range(0, len(traj), hull_every))
        if rows[-1] != len(traj) - 1:
            rows.append(len(traj) - 1)
        for k in rows:
            outline = pose_polygon(hull, traj["X"][k], traj["Y"][k], traj["psi"][k])
            ax.add_patch(PolygonPatch(outline, closed=True, fill=False, edgecolor=colour, lw=0.8, gid=f"hull:{stem}:{k}"))
        contacts = np.flatnonzero(traj["contact"] > 0)
        if contacts.size:
            ax.plot(traj["X"][contacts], traj["Y"][contacts], "x", color="red", ms=8, gid=f"contact:{stem}")
    ax.set_xlim(xmin - 0.3, xmax + 0.3)
    ax.set_ylim(ymin - 0.3, ymax + 0.3)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.85)
    ax.set_title(f"Trajectories in the harbor plane ({layout.name}); hull every {hull_every} steps")
    fig.tight_layout()
    return fig


def shown_signal(traj: Trajectory, name: str, target_psi: float) -> np.ndarray:
    """A column as the time histories draw it: r in deg/s; psi in degrees on the target's branch
    (target + the wrapped error, so a heading that went round is not 900 deg against a 180 deg target)."""
    if name == "r":
        return np.degrees(traj["r"])
    if name == "psi":
        error = np.angle(np.exp(1j * (traj["psi"] - target_psi)))  # wrapped to (-pi, pi]
        return np.degrees(target_psi + error)
    return traj[name]


def plot_time_histories(trajectories: Trajectory | Sequence[Trajectory]) -> Figure:
    """Figs. 6-11: u, v, r, X, Y, psi and the actions tau_u, tau_r of each episode (the harbor of the
    first) against time, one colour per episode, the target as a dashed line and the harbor's
    yaw-rate limit as dotted lines on r, in the same unit (deg/s)."""
    trajs = [trajectories] if isinstance(trajectories, Trajectory) else list(trajectories)
    assert trajs
    layout = layout_of(trajs[0].sidecar, trajs[0].path)
    target_psi = float(layout.target[2])
    targets = {"u": 0.0, "v": 0.0, "r": 0.0, "X": layout.target[0], "Y": layout.target[1], "psi": math.degrees(target_psi)}
    fig = _figure(11.0, 9.5)
    axes = fig.subplots(4, 2, sharex=True).ravel()
    labels = trajectory_labels(trajs)
    for ax, (name, label) in zip(axes, SIGNALS):
        for i, traj in enumerate(trajs):
            ax.plot(traj["time"], shown_signal(traj, name, target_psi), color=f"C{i % 10}", lw=1.4,
                    gid=f"{name}:{traj.path.stem}", label=labels[i])
        if name in targets:
            ax.axhline(targets[name], color="tab:green", ls="--", lw=0.9)
        if name == "r":  # the harbor's yaw-rate operating limit (fmu.limits.OperatingLimits)
            limit = math.degrees(layout.limits.yaw_rate)
            stem = trajs[0].path.stem
            for sign in (1.0, -1.0):
                ax.axhline(sign * limit, color="tab:red", ls=":", lw=1.0, gid=f"limit:r:{stem}:{'+' if sign > 0 else '-'}")
            ax.text(0.99, 0.97, f"|r| limit {limit:.3g} deg/s", transform=ax.transAxes, ha="right",
                    va="top", fontsize=7, color="tab:red")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[-2:]:
        ax.set_xlabel("time (s)")
    fig.suptitle(time_history_title(trajs, labels))
    if len(trajs) > 1:
        axes[0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def learning_curve_stats(runs: Sequence[Run], column: str = "return") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Episodes shared by every run, and the mean, min and max over the runs (seeds) of ``column``."""
    count = min(len(run.metrics["episode"]) for run in runs)
    assert count > 0
    episodes = runs[0].metrics["episode"][:count]
    values = np.vstack([run.metrics[column][:count] for run in runs])
    with warnings.catch_warnings():  # an episode empty (NaN) or infinite in every seed is a gap, not a warning line
        warnings.simplefilter("ignore", RuntimeWarning)
        return episodes, np.nanmean(values, axis=0), np.nanmin(values, axis=0), np.nanmax(values, axis=0)


def plot_learning_curves(runs: Sequence[Run]) -> Figure:
    """Figs. 12-15: return and final distance per episode, one line per group of runs that differ
    only in their seed (``visualization.runs.group_runs``: mean over seeds, band from the worst to
    the best seed), labelled with what tells groups of one algo and case apart. Runs with no
    episode yet are left out."""
    groups = group_runs(r for r in runs if len(r.metrics["episode"]))
    if not groups:
        raise UserError("no episodes in any metrics.csv: nothing to plot as learning curves")
    fig = _figure(11.0, 7.0)
    ax_return, ax_distance = fig.subplots(2, 1, sharex=True)
    seen: dict[tuple[str, str], int] = {}
    for i, (group, label) in enumerate(zip(groups, group_labels(groups))):
        colour = f"C{i % 10}"
        key = (group[0].algo, group[0].case)
        seen[key] = seen.get(key, 0) + 1
        suffix = "" if seen[key] == 1 else f":{seen[key]}"  # gid of a second group of one algo and case
        for ax, column in ((ax_return, "return"), (ax_distance, "final_distance")):
            episodes, mean, low, high = learning_curve_stats(group, column)
            ax.plot(episodes, mean, color=colour, lw=1.4, label=label, gid=f"{column}:{key[0]}:{key[1]}{suffix}")
            if len(group) > 1:
                ax.fill_between(episodes, low, high, color=colour, alpha=0.2, lw=0)
    ax_return.set_ylabel("episode return (-)")
    ax_distance.set_ylabel("final distance to target (m)")
    ax_distance.set_xlabel("episode")
    ax_return.legend(fontsize=8)
    for ax in (ax_return, ax_distance):
        ax.grid(alpha=0.3)
    fig.suptitle("Learning curves: mean over seeds, band = min..max")
    fig.tight_layout()
    return fig


POLAR_SPEED_BASE = 0.25  # m/s: the hull's top speed through the water, tau_u / d11 (rlfd.evaluation.robustness.TOP_SPEED)


def plot_polar_success(cells: Sequence[dict], title: str = "") -> Figure:
    """Success against the current's direction (the direction it flows towards, counter-clockwise from
    +X like psi), one line per current speed in % of :data:`POLAR_SPEED_BASE` (dotted: berthed, the
    limits left out): the mean over seeds (each seed's rate over its start cases) with the spread
    over seeds as error bars; infeasible cells left out (``rlfd.evaluation.robustness``). ``cells`` are dicts
    with speed_percent, direction_deg, seed, feasible and success."""
    fig = _figure(9.0, 6.0)
    ax = fig.add_subplot(projection="polar")
    for percent in sorted({c["speed_percent"] for c in cells}):
        directions = sorted({c["direction_deg"] for c in cells if c["speed_percent"] == percent})
        angles = np.radians(directions + directions[:1])
        color = None
        for key, style in (("success", "-"), ("berthed", ":")):
            means, spreads = [], []
            for d in directions:
                mine = [c for c in cells if c["speed_percent"] == percent and c["direction_deg"] == d and c["feasible"]]
                rates = [np.mean([c[key] for c in mine if c["seed"] == s]) for s in sorted({c["seed"] for c in mine})]
                means.append(np.mean(rates) if rates else np.nan)
                spreads.append(np.std(rates) if len(rates) > 1 else 0.0)
            drawn = ax.errorbar(angles, means + means[:1], yerr=spreads + spreads[:1], marker="o" if key == "success" else ".",
                                linestyle=style, capsize=3, color=color,
                                label=f"{percent:g} % of {POLAR_SPEED_BASE:g} m/s ({POLAR_SPEED_BASE * percent / 100:.3f} m/s)"
                                + ("" if key == "success" else ", berthed"))
            color = drawn[0].get_color()  # berthed in the colour of its speed
    ax.set_ylim(0, 1.05)
    ax.set_rlabel_position(100.0)
    ax.set_ylabel("success rate (share of start cases)", labelpad=30)
    ax.set_title("Success (limits included) against the direction the current flows towards\n"
                 "(deg, counter-clockwise from +X); its speed in % of the hull's top speed "
                 f"{POLAR_SPEED_BASE:g} m/s\n" + textwrap.fill(title, 70), fontsize=9, pad=14)
    ax.legend(loc="center left", bbox_to_anchor=(1.12, 0.5), fontsize=7)  # beside the disc: long labels stay whole
    fig.tight_layout()
    return fig


def write_polar_success(cells: Sequence[dict], path: str | os.PathLike, title: str = "") -> Path:
    """:func:`plot_polar_success` written to ``path`` (PNG)."""
    return _save(plot_polar_success(cells, title), Path(path))


def time_history_title(trajs: Sequence[Trajectory], labels: Sequence[str]) -> str:
    """The time histories' title: whence (a case, a start pose, several start poses) and the episodes (the
    one episode's label; a case's label names its case)."""
    case = _case_of(trajs[0])
    if case is not None:
        return f"Time histories: {labels[0]}" if len(trajs) == 1 else f"Time histories, case {case}: {len(trajs)} episodes"
    poses = {_start_of(t) for t in trajs}
    whence = f"the start pose {poses.pop()}" if len(poses) == 1 else f"{len(poses)} start poses"
    return f"Time histories from {whence}: {labels[0] if len(trajs) == 1 else f'{len(trajs)} episodes'}"


def _case_of(traj: Trajectory) -> str | None:
    """The start case of a trajectory (``?`` if its sidecar does not say), None for one from a start pose
    (``berth simulate --start``)."""
    case = traj.sidecar.get("case", "?")
    return None if case is None else str(case)


def _start_of(traj: Trajectory) -> str:
    """A trajectory's first pose as ``(X, Y, psi deg)``, as ``berth simulate --start`` takes it."""
    x, y, psi = (float(traj[name][0]) for name in ("X", "Y", "psi"))
    return f"({x:.4g}, {y:.4g}, {math.degrees(psi):.4g} deg)"


def time_history_name(case: str | None, source: Path) -> str:
    """The time histories' file of a start case (``time_histories_case<N>.png``; a case from a file's sidecar
    ``source`` passes ``safe_name``) or of the start poses (``time_histories_start.png``)."""
    if case is None:
        return "time_histories_start.png"
    return safe_name(f"time_histories_case{case}.png", f"{source}: case")  # a name, never a path (docs/reliability.md)


def _image(fig: Figure, fmt: str = "png") -> bytes:
    """The figure drawn as a ``fmt`` file's bytes (nothing is written)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=110, format=fmt)
    return buffer.getvalue()


def _save(fig: Figure, path: Path) -> Path:
    return write_files(path.parent, {path.name: _image(fig, path.suffix.lstrip(".") or "png")}, "figure")[0]


def render_figures(inputs: Iterable[str | os.PathLike], hull_every: int = 10) -> tuple[dict[str, bytes], list[str]]:
    """The figures of :func:`write_figures` as PNG bytes by file name, and the notes on what was
    skipped: every input read, checked and drawn, nothing written."""
    if hull_every < 1:
        raise UserError(f"must be at least 1, got {hull_every}", field="hull_every")
    runs, traj_paths = resolve_inputs(inputs, with_runs=True)
    trajectories = [read_drawable(p) for p in traj_paths]
    figures: dict[str, bytes] = {}
    notes: list[str] = []
    if trajectories:
        of_case: dict[str | None, list[Trajectory]] = {}
        for traj in trajectories:
            of_case.setdefault(_case_of(traj), []).append(traj)
        names = {case: time_history_name(case, sidecar_path(trajs[0].path)) for case, trajs in of_case.items()}
        figures["harbor_plane.png"] = _image(plot_harbor_plane(trajectories, hull_every))
        for case, trajs in of_case.items():
            figures[names[case]] = _image(plot_time_histories(trajs[:TIME_HISTORY_RUNS]))
            if len(trajs) > TIME_HISTORY_RUNS:
                left = ", ".join(t.path.name for t in trajs[TIME_HISTORY_RUNS:])
                notes.append(f"{names[case]} draws the first {TIME_HISTORY_RUNS} of {len(trajs)} trajectories "
                             f"{'from start poses' if case is None else f'of case {case}'}; left out: {left}")
    else:
        notes.append("no eval trajectories found: skipping the harbor-plane and time-history figures")
    if any(len(r.metrics["episode"]) for r in runs):
        figures["learning_curves.png"] = _image(plot_learning_curves(runs))
    elif runs:
        notes.append("metrics.csv has no episodes yet: skipping the learning curves")
    return figures, notes


def write_figures(inputs: Iterable[str | os.PathLike], out_dir: str | os.PathLike, hull_every: int = 10) -> list[Path]:
    """Write the figures for run directories (and/or trajectory CSVs) into ``out_dir``; returns the paths.

    harbor_plane.png (all trajectories found), time_histories_case<N>.png (the first trajectory of each
    case), learning_curves.png (runs with metrics.csv, grouped by algo and case across seeds). Every
    input is checked and every figure drawn before ``out_dir`` is created; the figures are written
    as a group (``visualization.output.write_files``), so a refusal or a failure leaves it as it was.
    """
    inputs = list(inputs)
    figures, notes = render_figures(inputs, hull_every)
    given = [p for item in inputs  # a run directory's files are never PNGs ("." has no sidecar's name)
             for p in ((Path(item),) if Path(item).is_dir() else (Path(item), sidecar_path(item)))]
    written = write_files(out_dir, figures, "figure", field="out", inputs=given)
    for text in notes:
        note(f"berth plot: {text}")
    return written
