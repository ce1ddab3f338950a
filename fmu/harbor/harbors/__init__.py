"""The harbours the package ships, by name (``berth simulate --harbor slip``, ``BerthingEnv(harbor="slip")``):
``NAME.json`` in this folder, the same bytes as ``examples/harbors/NAME.json`` (tested). Importing this
module is cheap (no numpy), so a command's help can list the names; :func:`fmu.harbor.harbor.harbor_path` resolves them."""

from __future__ import annotations

from pathlib import Path

FOLDER = Path(__file__).resolve().parent


def shipped_harbors() -> list[str]:
    """The names of the shipped harbours (``paper``, ``quay_moored``, ``slip``)."""
    return sorted(p.stem for p in FOLDER.glob("*.json"))
