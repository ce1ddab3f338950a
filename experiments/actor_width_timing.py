"""What a wider actor costs SGAC (docs/training.md, "The actor's width"): the time of one update (critics, actor,
dual variable and targets, eq. 34-40, at the default batch of 256) and of one MPBE label (the default learned
f_hat, M = 10, H = 10, the C rollout), at the paper's actor (30,) and at a wider one, on one torch thread as
training runs. Each width is measured ``--repeats`` times, interleaved; prints the median and every repeat.

    .venv/bin/python experiments/actor_width_timing.py [--wide 256,256] [--updates 500] [--labels 300] [--repeats 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fmu.parsing import int_list_flag  # noqa: E402
from fmu.task import BerthTask, observation  # noqa: E402
from rlfd.algos import make_learner  # noqa: E402
from rlfd.config import ACTOR_HIDDEN, make_config  # noqa: E402
from rlfd.mpbe.dynamics import KnownModel  # noqa: E402

TASK = BerthTask()
START = np.array([0.0, 0.0, 0.0, 9.0, 5.0, 1.5 * np.pi])  # case 1's pose


def learner(hidden: tuple[int, ...], transitions: int = 2000):
    """SGAC at ``hidden`` with ``transitions`` random transitions near case 1 in its buffer."""
    lrn = make_learner(make_config("sgac", backend="twin", actor_hidden=hidden), TASK, None, KnownModel())
    rng = np.random.default_rng(0)
    for _ in range(transitions):
        s, s2 = START + rng.normal(0, 0.1, 6), START + rng.normal(0, 0.1, 6)
        prev, a = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        lrn.buffers["main"].add(observation(s, prev, TASK), a, -1.0, observation(s2, a, TASK), False, s, prev, s2,
                                rng.uniform(-1, 1, 2))
    return lrn


def per_call_ms(call, n: int) -> float:
    for _ in range(n // 10):  # warm up
        call()
    start = time.perf_counter()
    for _ in range(n):
        call()
    return (time.perf_counter() - start) / n * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--wide", type=int_list_flag, default=(256, 256))
    parser.add_argument("--updates", type=int, default=500)
    parser.add_argument("--labels", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)  # as rlfd.training.trainer
    times: dict[tuple, dict[str, list[float]]] = {}
    for _ in range(args.repeats):
        for hidden in (ACTOR_HIDDEN, args.wide):
            lrn = learner(hidden)
            prev = np.zeros(2)
            row = times.setdefault(hidden, {"update": [], "label": []})
            row["update"].append(per_call_ms(lrn.update, args.updates))
            row["label"].append(per_call_ms(lambda: lrn.expert(START, prev), args.labels))
    for hidden, row in times.items():
        for what, values in row.items():
            print(f"actor {','.join(map(str, hidden)):>9}: {what:6} median {np.median(values):6.2f} ms "
                  f"({', '.join(f'{v:.2f}' for v in values)})")


if __name__ == "__main__":
    main()
