"""Exceptions at the boundary: mistakes a user can fix, and errors an FMU reports."""

from __future__ import annotations

import re
import sys
from collections.abc import Callable

# what would break a message's one line or redraw it: C0 and C1 controls and DEL (newline, carriage
# return, tab, escape), the Unicode line and paragraph separators, and the bidirectional controls
_UNPRINTABLE = re.compile("[\x00-\x1f\x7f-\x9f\u2028\u2029\u061c\u200e\u200f\u202a-\u202e\u2066-\u2069]")


def one_line(text: str) -> str:
    """``text`` with every character that would break its line or redraw it written as Python writes it
    in a string literal (``a\\nb.json``, ``\\x1b[31m``, ``\\u2028``), the rest as it is: a file name
    holding a newline still makes ONE line (docs/reliability.md, "A user mistake is one line")."""
    return _UNPRINTABLE.sub(lambda match: match.group().encode("unicode_escape").decode("ascii"), text)


def counted(count: int, noun: str, plural: str | None = None) -> str:
    """``count`` and ``noun`` in the number it takes: ``1 pose``, ``2 poses``, ``0 poses`` (``plural``
    for a noun that does not take an ``s``)."""
    return f"{count} {noun if count == 1 else plural or noun + 's'}"


def note(text: str, write: Callable[[str], object] | None = None) -> None:
    """Say ``text`` (a note, a warning, an outcome, an error) as ONE line on stderr (:func:`one_line`), or
    hand that line to ``write`` (a progress bar's ``write``, which keeps the bar below it): the one way
    ``berth`` writes a line holding a user's name on stderr, so a file or folder name with a newline, a
    carriage return or an escape never breaks it in two or redraws the terminal (docs/reliability.md)."""
    line = one_line(text)
    if write is not None:
        write(line)
    else:
        print(line, file=sys.stderr, flush=True)


class UserError(Exception):
    """A user's mistake: the CLI prints it as one line on stderr and exits with status 2.

    The message names the file or element at fault, e.g. ``harbor.json: obstacle 'pier': polygon
    intersects itself``. ``field`` names the setting or argument at fault (``episodes``, ``out``); the
    library never speaks of command-line flags, the CLI prefixes the field's flag (``--episodes: ...``).
    The message is kept on one line (:func:`one_line`): names in it come from users and from files.
    """

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(one_line(message))
        self.field = field


class FMUError(UserError):
    """An FMU returned fmi2Error or fmi2Fatal: names the component, the simulation time and the
    message the FMU logged. A UserError, because its cause is the model or its settings (a bad
    parameter, start value or input), so the CLI reports it in one line.
    """

    def __init__(self, component: str, time: float | None, message: str) -> None:
        self.component, self.time, self.message = component, time, message
        where = "" if time is None else f" at t={time:g} s"
        super().__init__(f"{component}{where}: {message}")
