"""The standard streams and the stop signals of a ``berth`` process (docs/reliability.md, "The standard
streams and signals").

- A closed stdin, stdout or stderr (``2>&-``) is ``os.devnull`` on its descriptor before anything else is
  opened: no file the command writes can take the number 2 (a compiler's warnings would land in it), and
  ``sys.stderr`` is a stream, so progress bars and ``print(file=sys.stderr)`` write into nothing.
- stderr is diagnostics only: a write that fails (a reader that left, /dev/full) is dropped and the rest goes
  to ``os.devnull``, so it never changes the command's outcome or its exit status.
- stdout holds the command's result: a write that fails is a :class:`StdoutError` for ``rlfd.cli.main`` to
  report (a reader that left stays ``BrokenPipeError``, exit status 141).
- SIGTERM and SIGHUP end a command like Ctrl-C while it runs (:func:`interrupt_on_signals`) and are the
  process's own again once ``main`` returns (:func:`standard_streams`), so the interpreter's shutdown never
  sees a KeyboardInterrupt.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)  # a `kill` or a batch system's stop; a closed terminal
_armed = False  # the stop signals raise KeyboardInterrupt only inside main (docs/reliability.md)


class StdoutError(OSError):
    """stdout could not take the command's result (/dev/full, EIO); the outputs themselves are written."""


def open_closed_fds() -> None:
    """``os.devnull`` onto each of the descriptors 0, 1, 2 that is closed, lowest first, so none of them is
    handed to a file opened later."""
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            devnull = os.open(os.devnull, os.O_RDWR)  # the lowest free number: fd itself
            if devnull != fd:
                os.dup2(devnull, fd)
                os.close(devnull)
            os.set_inheritable(fd, True)  # as a standard stream is: a compiler, a sweep's worker get it too


def _to_devnull(stream: Any) -> None:
    """The descriptor under ``stream`` (if it has one) points to ``os.devnull`` from now on: what is still
    buffered, flushed at the interpreter's exit, goes nowhere instead of failing there (exit status 120)."""
    try:
        fd = stream.fileno()
    except (OSError, ValueError, AttributeError):
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


class _Stream:
    """A text stream's proxy whose failing ``write`` and ``flush`` are handled by :meth:`failed`."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError as exc:
            self.failed(exc)
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError as exc:
            self.failed(exc)

    def failed(self, exc: OSError) -> None:
        raise NotImplementedError

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


class Diagnostics(_Stream):
    """stderr: a failing write is dropped, and so is all that follows (``os.devnull``)."""

    def failed(self, exc: OSError) -> None:
        _to_devnull(self._stream)


class Result(_Stream):
    """stdout: a failing write is a :class:`StdoutError` (a reader that left, ``BrokenPipeError``)."""

    def failed(self, exc: OSError) -> None:
        _to_devnull(self._stream)
        if isinstance(exc, BrokenPipeError):
            raise exc
        raise StdoutError(exc.errno, exc.strerror) from None


def _text(fd: int, mode: str) -> io.TextIOWrapper:
    """A text stream on ``fd`` (one :func:`open_closed_fds` opened), left open when it is dropped."""
    return open(fd, mode, encoding="utf-8", errors="backslashreplace", closefd=False, buffering=1 if fd == 2 else -1)


@contextlib.contextmanager
def standard_streams() -> Iterator[None]:
    """The block runs with valid ``sys.stdin``, ``sys.stdout`` (a :class:`Result`) and ``sys.stderr`` (a
    :class:`Diagnostics`); after it the streams and the stop signals' handlers are those before it."""
    open_closed_fds()
    saved = sys.stdin, sys.stdout, sys.stderr
    handlers = {signum: signal.getsignal(signum) for signum in STOP_SIGNALS}
    sys.stdin = sys.stdin if sys.stdin is not None else _text(0, "r")
    sys.stdout = Result(sys.stdout if sys.stdout is not None else _text(1, "w"))
    sys.stderr = Diagnostics(sys.stderr if sys.stderr is not None else _text(2, "w"))
    try:
        yield
    finally:
        _restore(handlers)
        with contextlib.suppress(OSError):  # argparse's --help, or a traceback: no exit status 120 from the exit's flush
            sys.stdout.flush()
        sys.stdin, sys.stdout, sys.stderr = saved
    _forget_handled_interrupt()


def _forget_handled_interrupt() -> None:
    """CPython (3.10 to 3.13) marks a KeyboardInterrupt as unhandled when it leaves code run from a string
    (``exec``/``eval``: dataclasses and namedtuples being made while a module is imported), even when main
    caught it; ``python -m rlfd.cli`` then ends by SIGINT instead of its exit status (130 after a stop signal).
    Running a string again clears the mark; main returned, so any interrupt was handled."""
    exec("None")  # noqa: S102 (a constant)


def _interrupt(signum: int, frame: object) -> None:
    if _armed:
        raise KeyboardInterrupt


def interrupt_on_signals() -> None:
    """SIGTERM and SIGHUP end the command like Ctrl-C does: through KeyboardInterrupt, so a sweep stops its
    workers, a training run keeps its last checkpoint and scratch folders are removed. A signal ignored when
    ``berth`` started (``nohup``) stays ignored. Only from the main thread (``signal`` allows no other)."""
    global _armed
    if threading.current_thread() is not threading.main_thread():
        return
    _armed = True
    for signum in STOP_SIGNALS:
        if signal.getsignal(signum) is not signal.SIG_IGN:
            signal.signal(signum, _interrupt)


def _restore(handlers: dict[int, Any]) -> None:
    """The stop signals' handlers back as they were (:func:`standard_streams`)."""
    global _armed
    _armed = False  # first: a signal from here on is not raised into the interpreter's shutdown
    if threading.current_thread() is not threading.main_thread():
        return
    for signum, handler in handlers.items():
        signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
