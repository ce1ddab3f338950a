"""Numbers and JSON as the package reads them: finite decimals only, refused in one line otherwise
(docs/reliability.md). The JSON reader refuses what Python's ``json`` would turn into silent trouble
later: ``NaN`` and ``Infinity``, numbers that overflow a float (``1e400``), integers written out in full
beyond :data:`MAX_JSON_INT_DIGITS` digits, a key given twice, and nesting deeper than the interpreter
can parse."""

from __future__ import annotations

import argparse
import json
import math
import re
from typing import Any

from fmu.errors import UserError
from fmu.names import shown_text

MAX_JSON_INT_DIGITS = 19  # integers beyond 9.2e18 (int64) are refused: no field of ours needs more


def _parse_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_JSON_INT_DIGITS:
        raise ValueError(f"the integer {text[:12]}... has more than {MAX_JSON_INT_DIGITS} digits")
    return int(text)


def _parse_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"the number {text[:24]} overflows a float")
    return value


def _parse_constant(text: str) -> float:
    raise ValueError(f"{text} is not allowed (JSON numbers must be finite)")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object whose keys are all different: a key given twice (which ``json`` reads as the last
    one, silently) is refused."""
    data = dict(pairs)
    if len(data) != len(pairs):
        seen: set[str] = set()
        twice = next(k for k, _ in pairs if k in seen or seen.add(k))
        raise ValueError(f"the key {shown_text(twice)[:60]!r} is given twice in one object")
    return data


def parse_json(text: str, source: str) -> Any:
    """``json.loads`` with the refusals of this module; UserError ``source: reason``."""
    try:
        return json.loads(text, parse_int=_parse_int, parse_float=_parse_float, parse_constant=_parse_constant,
                          object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise UserError(f"{source}: not JSON (line {exc.lineno} column {exc.colno}: {exc.msg})") from None
    except ValueError as exc:  # from the hooks above
        raise UserError(f"{source}: {exc}") from None
    except RecursionError:
        raise UserError(f"{source}: JSON nested too deeply") from None


_DECIMAL = {float: re.compile(r"\s*[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?\s*", re.ASCII),
            int: re.compile(r"\s*[+-]?[0-9]+\s*", re.ASCII)}


def parse_number(text: str, kind: type = float) -> float | int:
    """A finite decimal number as a person writes it (``-1.5``, ``.5``, ``2e3``; for ``kind=int`` digits
    only), blanks around it ignored: a ValueError for what only Python's ``float()``/``int()`` read
    (``1_0`` as 10, ``inf``, ``nan``, ``infinity``, non-ASCII digits) and for a float beyond range
    (``1e400``). The one parser of numbers from command lines and CSV files (docs/reliability.md)."""
    if not _DECIMAL[kind].fullmatch(text):
        raise ValueError(f"{text[:24]!r} is not a decimal number")
    value = kind(text)
    if kind is float and not math.isfinite(value):
        raise ValueError(f"the number {text.strip()[:24]} overflows a float")
    return value


def finite_float(text: str, where: str, shown: int | None = None) -> float:
    """``text`` read by ``float()`` as a finite number, or a UserError ``where: 'text' is not a (finite)
    number`` (the text cut to ``shown`` characters in the message): the reader of numbers in files
    written by programs (.ssd attributes, a run's CSV tables), where ``float()``'s spellings are kept."""
    quoted = repr(text if shown is None else text[:shown])
    try:
        value = float(text)
    except ValueError:
        raise UserError(f"{where}: {quoted} is not a number") from None
    if not math.isfinite(value):
        raise UserError(f"{where}: {quoted} is not a finite number")
    return value


def int_flag(text: str) -> int:
    """The argparse type of an integer flag: :func:`parse_number`'s digits (``--episodes 1_0`` is
    refused, not read as 10); argparse makes the error one line naming the flag."""
    try:
        return int(parse_number(text, int))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"must be an integer, {exc}") from None


def float_flag(text: str) -> float:
    """The argparse type of a real flag: :func:`parse_number`'s finite decimal (``-1.5``, ``.5``, ``2e3``)."""
    try:
        return float(parse_number(text, float))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"must be a number, {exc}") from None


def int_list_flag(text: str) -> tuple[int, ...]:
    """The argparse type of a flag of several integers, comma-separated (``--actor-hidden 256,256``): each
    one :func:`int_flag`'s digits; the setting checks their ranges."""
    try:
        return tuple(int(parse_number(part, int)) for part in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"must be comma-separated integers (256,256), {exc}") from None


FLAG_TYPES = {int: int_flag, float: float_flag, tuple: int_list_flag}  # a setting's default's type -> its flag's type
