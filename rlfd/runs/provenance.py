"""Where a run was trained: ``provenance.json`` in the run directory, one record per start or resume.

A run is deterministic on one machine but not across machines (docs/training.md, "Reproducing a
run"): the floating point of the numerical libraries depends on the CPU and on their versions. So
every start and every resume of ``berth train`` appends what decides the numbers: the package and
its git commit (when it runs from a checkout), Python, numpy, torch, fmpy and pymunk, the torch
CPU capability in use, the CPU model and its vector extensions. The record is informative: nothing
reads it back to decide anything, and a damaged file is started afresh rather than refused.
"""

from __future__ import annotations

import json
import platform
import subprocess
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

from fmu.files import atomic_write

PROVENANCE = "provenance.json"
PACKAGES = ("usv-berthing", "numpy", "torch", "fmpy", "pymunk")
CPU_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_tile")  # what selects the kernels' code paths


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _git_commit() -> str | None:
    """HEAD of the checkout this package is imported from, with ``+dirty`` for uncommitted changes."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")


def _cpu() -> dict[str, Any]:
    model, flags = platform.processor() or None, set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and model in (None, "", platform.machine()):
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
                break
    except OSError:
        pass
    return {"model": model, "machine": platform.machine(), "flags": [f for f in CPU_FLAGS if f in flags]}


def machine_record(episode: int) -> dict[str, Any]:
    """What decides a run's floating point here, for a start (``episode`` 0) or a resume."""
    import torch

    return {
        "started": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "episode": episode,
        "commit": _git_commit(),
        "python": platform.python_version(),
        "packages": {name: _version(name) for name in PACKAGES},
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cpu": _cpu(),
    }


def record_start(run_dir: Path, episode: int) -> None:
    """Append this process's :func:`machine_record` to ``run_dir/provenance.json`` (a fresh start replaces it)."""
    path = run_dir / PROVENANCE
    records: list[Any] = []
    if episode > 0 and path.is_file():
        try:
            records = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            records = []
        if not isinstance(records, list):
            records = []
    records.append(machine_record(episode))
    atomic_write(path, json.dumps(records, indent=2) + "\n")
