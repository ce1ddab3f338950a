"""The C compiler of the package's builds (the FMUs, their cross compiles, the C kernels): which compiler,
the flags of every build, and a compile run in a process group and a temporary folder of its own, under a
time limit, whose failure is one line (docs/reliability.md)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from fmu.errors import UserError
from fmu.files import remove_folder
from fmu.parsing import parse_number

CFLAGS = ("-O2", "-shared", "-fPIC", "-std=c99", "-ffp-contract=off", "-Wall", "-Wextra")
WERROR_ENV = "USV_BERTHING_WERROR"  # "1": C warnings are errors (tests/conftest.py sets it; docs/architecture.md)
LIBS = ("-lm",)
COMPILE_TIMEOUT = 300.0  # s: one compile (an FMU, MPBE's rollout) takes about a second; a hung compiler ends here
COMPILE_TIMEOUT_ENV = "USV_BERTHING_CC_TIMEOUT"  # seconds, instead of COMPILE_TIMEOUT
CLEAN_ATTEMPTS = 20  # tries (50 ms apart) to remove a stopped compiler's temporary folder


def find_compiler() -> str:
    """The C compiler: ``$CC`` if set, else cc, gcc or clang on PATH; a UserError if there is none."""
    requested = os.environ.get("CC")
    if requested:
        found = shutil.which(requested)
        if not found:
            raise UserError(f"C compiler {requested!r} (from $CC) not found: install it or unset CC")
        return found
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return found
    raise UserError("no C compiler found (cc, gcc or clang): install one (e.g. apt-get install gcc) or set CC")


def werror_flags() -> tuple[str, ...]:
    """``("-Werror",)`` when ``$USV_BERTHING_WERROR`` is 1 (every build of the tests and CI), else ``()``:
    a user's build keeps warnings as warnings, the package's own C must build without any."""
    return ("-Werror",) if os.environ.get(WERROR_ENV) == "1" else ()


def c_flags() -> tuple[str, ...]:
    """The flags of every C build of the package: ``CFLAGS`` and :func:`werror_flags`."""
    return (*CFLAGS, *werror_flags())


def compile_command(compiler: str, source_dir: Path, c_files: Sequence[str], library: Path,
                     defines: Sequence[str] = (), flags: Sequence[str] | None = None) -> list[str]:
    flags = c_flags() if flags is None else flags
    return [compiler, *flags, *defines, "-I", str(source_dir), "-o", str(library), *(str(source_dir / f) for f in c_files), *LIBS]


def _check_compiled(returncode: int, stderr: str, compiler: str, identifier: str) -> None:
    """A failed compile is one UserError line naming ``identifier`` and the compiler's first error."""
    if returncode != 0:
        lines = stderr.splitlines()
        first = next((line for line in lines if "error:" in line), None)  # a -Werror warning is "error: ..." too
        first = first or next((line for line in lines if "error" in line), stderr.strip()[:300])
        first = " ".join(first.split()) or f"exit status {returncode}, no message"
        raise UserError(f"C compiler {compiler} failed on {identifier}: {first}")


def compile_timeout() -> float:
    """Seconds a compile may take: ``$USV_BERTHING_CC_TIMEOUT``, else :data:`COMPILE_TIMEOUT`."""
    text = os.environ.get(COMPILE_TIMEOUT_ENV)
    if not text:
        return COMPILE_TIMEOUT
    try:
        seconds = float(parse_number(text))
    except ValueError:
        seconds = 0.0
    if seconds <= 0:
        raise UserError(f"${COMPILE_TIMEOUT_ENV}: must be a number of seconds > 0, got {text!r}")
    return seconds


class Compile:
    """One compiler run in a process group of its own (its cc1 and as stop with it) and with a temporary
    folder of its own as its ``$TMPDIR``, removed when the run ends however it ends: a compiler stopped
    by a timeout or Ctrl-C (SIGKILL, it cannot clean up) leaves none of its temporaries behind."""

    def __init__(self, command: Sequence[str]) -> None:
        self.scratch = Path(tempfile.mkdtemp(prefix="usv-berthing-cc-"))
        try:
            self.process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                            errors="replace",  # any bytes a compiler says
                                            start_new_session=True, env={**os.environ, "TMPDIR": str(self.scratch)})
        except BaseException:
            remove_folder(self.scratch)
            raise

    def stop(self) -> None:
        """Kill the compile's whole process group, reap it and remove its temporaries."""
        try:
            os.killpg(self.process.pid, signal.SIGKILL)
        except (AttributeError, OSError):  # no process groups (Windows), or it has just ended
            self.process.kill()
        self.process.wait()
        if self.process.stderr is not None:
            self.process.stderr.close()
        self._clean()

    def finish(self, compiler: str, identifier: str, deadline: float) -> None:
        """Wait for the compile until ``deadline`` (time.monotonic()) and check it (:func:`_check_compiled`); a
        compiler still running then is stopped and one UserError line naming it; Ctrl-C stops it too."""
        try:
            stderr = self.process.communicate(timeout=max(0.0, deadline - time.monotonic()))[1]
        except subprocess.TimeoutExpired:
            self.stop()
            raise UserError(f"C compiler {compiler} did not finish {identifier} within {compile_timeout():g} s "
                            f"(stopped; ${COMPILE_TIMEOUT_ENV} sets the limit)") from None
        except BaseException:
            self.stop()
            raise
        self._clean()
        _check_compiled(self.process.returncode, stderr, compiler, identifier)

    def _clean(self) -> None:
        """Remove the temporary folder; again while a killed child of the group still ends (and writes)."""
        for _ in range(CLEAN_ATTEMPTS):
            remove_folder(self.scratch)
            if not self.scratch.exists():
                return
            time.sleep(0.05)  # a file made while the folder was emptied


def compile_library(compiler: str, source_dir: Path, c_files: Sequence[str], library: Path, identifier: str,
                    defines: Sequence[str] = ()) -> None:
    """Compile ``c_files`` of ``source_dir`` into the shared library ``library`` with the package's C flags
    (:func:`c_flags`, ``LIBS``) and ``defines`` (any extra flags); a failure, or a compile beyond
    :func:`compile_timeout`, is one UserError line naming ``identifier`` and the compiler's first error
    (or the compiler). Used for the FMUs and for MPBE's C rollout."""
    deadline = time.monotonic() + compile_timeout()
    Compile(compile_command(compiler, source_dir, c_files, library, defines)).finish(compiler, identifier, deadline)
