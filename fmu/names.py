"""Names that become path components: one rule for every name that comes from inside a file or a
template (docs/reliability.md, "Names are never paths"), and names kept within the file systems' 255 bytes."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from fmu.errors import UserError

MAX_NAME_BYTES = 200  # a file name's part that comes from a name; file systems allow 255 bytes in all
MAX_FILE_NAME_BYTES = 255  # one path component, on the file systems of Linux, macOS and Windows
_NAME_FORBIDDEN = ("/", "\\", "\x00")


def name_problem(name: object) -> str | None:
    """Why ``name`` cannot become one path component, or None. A name that comes from inside a file
    or a template (a component, a system, a case, a run) is a name, never a path: no separator, no
    ``.`` or ``..``, no NUL or other control character, no lone surrogate, at most
    :data:`MAX_NAME_BYTES` bytes of UTF-8 (docs/reliability.md, "Names are never paths")."""
    if not isinstance(name, str):
        return f"must be a string, got {type(name).__name__}"
    if name in ("", ".", ".."):
        return f"{name!r} is not a name"
    if any(c in name for c in _NAME_FORBIDDEN):
        return f"{name[:40]!r} holds a path separator or NUL: a name, not a path"
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        return f"{name[:40]!r} holds a control character"
    try:
        size = len(name.encode("utf-8"))
    except UnicodeEncodeError:
        return f"{name[:40]!r} is not valid Unicode (a lone surrogate)"
    if size > MAX_NAME_BYTES:
        return f"{name[:40]!r}... is {size} bytes, more than {MAX_NAME_BYTES}"
    return None


def bounded_name(stem: str, tail: str) -> str:
    """``stem + tail``, the name of a file named after another (a page's figure ``PAGE_curves.png``); where
    that is longer than :data:`MAX_FILE_NAME_BYTES`, ``stem`` cut and told apart from others cut alike by
    a hash of it (``STEM-1a2b3c4d_curves.png``), so that a name the system takes gives one it takes too."""
    name = stem + tail
    if len(os.fsencode(name)) <= MAX_FILE_NAME_BYTES:
        return name
    tag = "-" + hashlib.sha256(os.fsencode(stem)).hexdigest()[:8]
    room = MAX_FILE_NAME_BYTES - len(os.fsencode(tag + tail))
    while len(os.fsencode(stem)) > room:
        stem = stem[:-1]
    return stem + tag + tail


def shown_text(text: str) -> str:
    """``text`` as it can be drawn and written as UTF-8: a byte of a file name that is not UTF-8 (which
    Python holds as a lone surrogate) shows as U+FFFD."""
    return "".join("\ufffd" if 0xD800 <= ord(c) <= 0xDFFF else c for c in text)


def safe_name(name: object, what: str) -> str:
    """``name`` if it can be one path component, else UserError ``what: reason`` (:func:`name_problem`)."""
    problem = name_problem(name)
    if problem:
        raise UserError(f"{what}: {problem}")
    return name  # type: ignore[return-value]


def child_path(folder: str | os.PathLike, name: object, what: str, suffix: str = "") -> Path:
    """``folder / (name + suffix)`` for a ``name`` that passes :func:`safe_name`: the one way a
    writer turns a name from inside a file into a path under its output folder."""
    return Path(folder) / (safe_name(name, what) + suffix)
