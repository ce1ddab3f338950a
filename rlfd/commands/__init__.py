"""One module per ``berth`` subcommand: each has ``register(subparsers)`` and keeps heavy imports inside its handler;
here the types of their numeric flags."""

from __future__ import annotations

import re

_INTEGER = re.compile(r"[+-]?[0-9]+")


def integer(text: str) -> int:
    """The ``type`` of an integer flag: ASCII digits with an optional sign. ``int`` alone also reads
    ``1_0`` as 10 and Arabic-Indic or full-width digits (``١``, ``３``), which no user means as a count
    (docs/reliability.md, "A user mistake is one line"); argparse reports a ValueError in one line."""
    if not _INTEGER.fullmatch(text.strip()):
        raise ValueError(text)
    return int(text)


def number(text: str) -> float:
    """The ``type`` of a number flag: :func:`fmu.files.parse_number` (ASCII; ``inf`` and ``nan`` are left
    to each flag's range check)."""
    from fmu.files import parse_number

    return parse_number(text)


integer.__name__, number.__name__ = "int", "float"  # argparse names the type: "invalid int value: '1_0'"
