"""The statistics the reports rest on (docs/results.md): a success rate with its Wilson interval,
mean and standard deviation, and the learning-curve rules of the claims (moving mean, convergence,
drawdown, flips after convergence). Plain Python; :mod:`rlfd.sweep.sweep_report` and
:mod:`rlfd.evaluation.pose_test` read them."""

from __future__ import annotations

import statistics


WINDOW = 50  # the moving mean of the claims' rules (episodes)


TOLERANCE = 0.1  # the claims' rules: a fraction of the curve's range


def wilson(k: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson's 95 % score interval of a proportion k / n."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * (p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5
    return max(0.0, centre - half), min(1.0, centre + half)


def runs_bootstrap(wins, sizes, level: float = 0.95, draws: int = 10_000, seed: int = 0) -> tuple[float, float, float]:
    """(rate, low, high): the pooled success rate of runs that won ``wins[i]`` of ``sizes[i]`` tests each, and its
    percentile bootstrap interval with whole runs resampled (one run's tests share an actor: they are not
    independent draws, so the seeds' spread belongs in the interval)."""
    import numpy as np

    wins, sizes = np.asarray(wins, dtype=float), np.asarray(sizes, dtype=float)
    picks = np.random.default_rng(seed).integers(0, len(wins), size=(draws, len(wins)))
    rates = wins[picks].sum(axis=1) / sizes[picks].sum(axis=1)
    low, high = np.quantile(rates, [(1 - level) / 2, (1 + level) / 2])
    return float(wins.sum() / sizes.sum()), float(low), float(high)


def proportion(k: float, n: int) -> str:
    low, high = wilson(k, n)
    return f"{k:.0f}/{n} [{low:.2f}, {high:.2f}]"


def mean_sd(values: list[float], digits: int = 2) -> str:
    if not values:
        return "-"
    if len(values) == 1:
        return f"{values[0]:.{digits}f}"
    return f"{statistics.fmean(values):.{digits}f} ± {statistics.stdev(values):.{digits}f}"


def moving_mean(values: list[float], window: int = WINDOW) -> list[float]:
    """The trailing ``window``-episode mean, from the ``window``-th value on."""
    import numpy as np

    if len(values) < window:
        return []
    return list(np.convolve(values, np.ones(window) / window, mode="valid"))


def convergence_episode(curve: list[float], window: int = WINDOW, tolerance: float = TOLERANCE) -> int | None:
    """The first episode after which the ``window``-episode moving mean stays within ``tolerance``
    of the curve's range of its final value (None without enough episodes)."""
    smooth = moving_mean(curve, window)
    if not smooth:
        return None
    span = max(smooth) - min(smooth) or 1.0
    final = smooth[-1]
    last_outside = max((i for i, v in enumerate(smooth) if abs(v - final) > tolerance * span), default=-1)
    return last_outside + 1 + window  # smooth[i] ends at episode i + window


def worst_drawdown(curve: list[float], window: int = WINDOW) -> float:
    """The largest fall of the moving mean below its running maximum, as a fraction of its range."""
    smooth = moving_mean(curve, window)
    if not smooth:
        return float("nan")
    span = max(smooth) - min(smooth) or 1.0
    peak, worst = smooth[0], 0.0
    for v in smooth:
        peak = max(peak, v)
        worst = max(worst, peak - v)
    return worst / span


def flips_after(tests: list[tuple[float, float]], episode: float) -> int:
    """How often the final-test success changes between evaluations after ``episode``."""
    late = [s for e, s in tests if e > episode]
    return sum(a != b for a, b in zip(late, late[1:]))
