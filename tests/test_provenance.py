"""provenance.json: every start and resume of a run records the machine and versions that made its numbers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from rlfd.config import make_config
from rlfd.runs.provenance import PROVENANCE
from rlfd.training.train import train

TINY = dict(algo="td3", case=1, seed=0, backend="twin", warmup_steps=50, batch_size=16, checkpoint_every=2)


def test_a_start_and_a_resume_each_append_their_record(tmp_path: Path) -> None:
    run = train(make_config(episodes=2, **TINY), tmp_path / "run", progress=False)
    first = json.loads((run / PROVENANCE).read_text())
    assert len(first) == 1 and first[0]["episode"] == 0
    assert first[0]["packages"]["numpy"] == np.__version__ and first[0]["packages"]["torch"] == torch.__version__
    assert first[0]["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert first[0]["cpu"]["machine"] and isinstance(first[0]["cpu"]["flags"], list)
    train(make_config(episodes=4, **TINY), run, resume=True, progress=False)
    records = json.loads((run / PROVENANCE).read_text())
    assert [r["episode"] for r in records] == [0, 2] and records[0] == first[0]


def test_a_damaged_record_is_started_afresh_not_refused(tmp_path: Path) -> None:
    run = train(make_config(episodes=2, **TINY), tmp_path / "run", progress=False)
    (run / PROVENANCE).write_text("{not json")
    train(make_config(episodes=4, **TINY), run, resume=True, progress=False)
    assert [r["episode"] for r in json.loads((run / PROVENANCE).read_text())] == [2]
