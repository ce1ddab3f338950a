"""Reading and writing the package's files safely: one place for both (docs/reliability.md).

Writing: :func:`atomic_write` and :func:`atomic_output` write beside the target and rename over it,
so a reader (or a run resumed after ``kill -9``) sees the old file or the new one, never half of
one, and a failed write (disk full, a kill) leaves no temporary file behind except after a kill,
which :func:`remove_stale_temporaries` clears.

Reading: :func:`read_text` and :func:`read_json` enforce a size limit and strict UTF-8, and the
JSON reader refuses what Python's ``json`` would turn into silent trouble later: ``NaN`` and
``Infinity``, numbers that overflow a float (``1e400``), integers written out in full beyond
:data:`MAX_JSON_INT_DIGITS` digits, and nesting deeper than the interpreter can parse. Every
refusal is a one-line :class:`~fmu.errors.UserError` naming the file.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import errno
import hashlib
import io
import json
import math
import os
import re
import shutil
import stat
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO, Any

from fmu.errors import UserError

MAX_TEXT_BYTES = 64 * 1024 * 1024  # 64 MiB: a 100,000-vertex harbour file is about 4 MB
MAX_JSON_INT_DIGITS = 19  # integers beyond 9.2e18 (int64) are refused: no field of ours needs more
TEMP_SUFFIX = ".tmp"  # temporaries are ".NAME.<random>.tmp" beside NAME, NAME cut to TEMP_NAME_CHARS characters
TEMP_NAME_CHARS = 32  # so that a temporary's name stays far below 255 bytes (of UTF-8) whatever its target's


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_SPECIAL = {stat.S_IFCHR: "a character device", stat.S_IFBLK: "a block device", stat.S_IFIFO: "a FIFO",
            stat.S_IFSOCK: "a socket"}


def check_replaceable(path: str | os.PathLike, field: str | None = None) -> None:
    """Refuse an output that is a device, FIFO or socket: a writer renames its file over the target,
    which would put a regular file in place of ``/dev/null`` or of a pipe another program reads
    (a symbolic link is replaced itself, whatever it points to)."""
    try:
        kind = _SPECIAL.get(stat.S_IFMT(os.lstat(path).st_mode))
    except OSError:
        return  # missing (to be made) or unreadable: the writer reports it
    if kind is not None:
        raise UserError(f"{path}: is {kind}, not a regular file: an output is written whole and renamed "
                        "over its target, so it is not replaced", field=field)


def temporary_prefix(path: str | os.PathLike) -> str:
    """The start of the name of a temporary beside ``path`` (for ``tempfile``'s ``prefix``, with
    ``suffix=TEMP_SUFFIX``): hidden, and bounded, so that an output of a name of up to 255 bytes has
    one (the whole name and a suffix would not fit)."""
    return f".{Path(path).name[:TEMP_NAME_CHARS]}."


def _temporary_beside(path: Path) -> tuple[int, Path]:
    check_replaceable(path)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=temporary_prefix(path), suffix=TEMP_SUFFIX)
    return fd, Path(name)


def atomic_write(path: str | os.PathLike, content: str | bytes | Callable[[IO[bytes]], None],
                 fsync: bool = True) -> Path:
    """Write ``content`` (text as UTF-8, bytes, or a function writing to a binary handle) to ``path``
    atomically: into a temporary file beside it, fsync, then rename over it. OSError propagates
    (callers turn it into a UserError naming their file); the temporary is removed first."""
    path = Path(path)
    fd, tmp = _temporary_beside(path)
    try:
        with os.fdopen(fd, "wb") as handle:
            if callable(content):
                content(handle)
            else:
                handle.write(content.encode("utf-8") if isinstance(content, str) else content)
            handle.flush()
            if fsync:
                os.fsync(handle.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; ours are ordinary files
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_csv(path: str | os.PathLike, rows: list[dict[str, Any]], fieldnames: list[str] | None = None) -> Path:
    """``rows`` (dicts) as a CSV with a header (``fieldnames``, default the first row's keys), atomically,
    making the parent folder if it is missing."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=fieldnames if fieldnames is not None else list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    return atomic_write(path, text.getvalue())


@contextlib.contextmanager
def atomic_outputs() -> Iterator[Callable[[str | os.PathLike], Path]]:
    """A group of outputs written all or none: yields ``stage(path)``, which gives a temporary path
    beside ``path`` for a writer to fill. When the block ends without an exception every temporary
    is synced (and made an ordinary file) before the first is renamed over its target, so a full
    disk at any sync leaves every target as it was; on any exception (disk full, Ctrl-C) the
    temporaries are removed and no target is touched (docs/reliability.md, "Files are written whole")."""
    staged: list[tuple[Path, Path]] = []  # (temporary, target)

    def stage(path: str | os.PathLike) -> Path:
        fd, tmp = _temporary_beside(Path(path))
        os.close(fd)
        staged.append((tmp, Path(path)))
        return tmp

    try:
        yield stage
        for tmp, _ in staged:
            with tmp.open("rb") as written:  # the writer has closed it: its bytes reach the disk before any rename
                os.fsync(written.fileno())
            os.chmod(tmp, 0o666 & ~_umask())
        for tmp, path in staged:
            os.replace(tmp, path)
    except BaseException:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise


SOURCE_DATE_ENV = "SOURCE_DATE_EPOCH"  # the reproducible-builds convention's date of a build (docs/export.md)
MAX_SOURCE_DATE = 253_402_300_799  # 9999-12-31T23:59:59Z: the last second xs:dateTime writes with a four-digit year
ZIP_DATES = ((1980, 1, 1, 0, 0, 0), (2107, 12, 31, 23, 59, 58))  # the first and the last date a zip member can carry


def source_date_epoch() -> int | None:
    """``$SOURCE_DATE_EPOCH``: whole seconds since 1970-01-01 UTC as ``date +%s`` prints them, 0 to
    :data:`MAX_SOURCE_DATE` (the reproducible-builds convention, which asks a tool to stop on a malformed
    value: anything else is a UserError naming it); None when unset or empty (docs/export.md, "Provenance")."""
    epoch = os.environ.get(SOURCE_DATE_ENV)
    if not epoch:
        return None
    if not (epoch.isascii() and epoch.isdigit() and len(epoch) <= 12 and int(epoch) <= MAX_SOURCE_DATE):
        raise UserError(f"{SOURCE_DATE_ENV}={epoch[:30]!r}: expected whole seconds since 1970-01-01 UTC, 0 to "
                        f"{MAX_SOURCE_DATE} (as date +%s prints them), or leave it unset")
    return int(epoch)


def zip_date() -> tuple[int, int, int, int, int, int]:
    """The date of every member of an archive the package writes: ``$SOURCE_DATE_EPOCH``'s (UTC, within the
    dates a zip can carry), else the first of them, 1980-01-01 00:00: never the files' own times."""
    epoch = source_date_epoch()
    if epoch is None:
        return ZIP_DATES[0]
    return max(ZIP_DATES[0], min(ZIP_DATES[1], tuple(time.gmtime(epoch)[:6])))  # type: ignore[return-value]


def folder_members(root: str | os.PathLike) -> list[tuple[str, Path]]:
    """Every folder and file below ``root`` as (its name in an archive, its path): ``/``-separated names
    relative to ``root``, a folder's ending in ``/``."""
    root = Path(root)
    return [(p.relative_to(root).as_posix() + ("/" if p.is_dir() else ""), p) for p in root.rglob("*")]


def write_zip(target: str | os.PathLike, members: Iterable[tuple[str, Path]]) -> None:
    """The zip file ``target`` of ``members`` ((name, path): a file, or a folder whose name ends in ``/``), in
    the order of their names, each dated :func:`zip_date`, a file deflated as an ordinary file (rw-r--r--),
    a folder stored (rwxr-xr-x): the same files give the same bytes, wherever and whenever they were made
    (docs/export.md, "Provenance"). The one writer of the package's archives (FMUs, .ssp, saved models)."""
    date = zip_date()
    with zipfile.ZipFile(target, "w") as archive:
        for name, path in sorted(members):
            info = zipfile.ZipInfo(name, date)
            info.create_system = 3  # Unix: the permission bits below are read as such on every system
            if name.endswith("/"):
                info.external_attr = (stat.S_IFDIR | 0o755) << 16 | 0x10  # 0x10: MS-DOS's directory flag
                archive.writestr(info, b"")
                continue
            info.external_attr = (stat.S_IFREG | 0o644) << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            info.file_size = path.stat().st_size  # so that a member beyond 2 GiB gets its ZIP64 header up front
            with path.open("rb") as source, archive.open(info, "w") as entry:
                shutil.copyfileobj(source, entry)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """For writers that take a path (a zip builder, ``onnx.save``): yields a temporary path beside
    ``path`` and renames it over ``path`` when the block ends without an exception; on any
    exception (disk full, Ctrl-C) the temporary is removed and ``path`` is untouched. Several
    outputs that belong together: :func:`atomic_outputs`."""
    with atomic_outputs() as stage:
        yield stage(path)


def check_suffix(path: str | os.PathLike, suffixes: tuple[str, ...], what: str, field: str | None = None) -> Path:
    """Refuse an output file whose name does not end in one of ``suffixes`` (in any case): a flag writes
    one kind of file (``--html README.md`` replaced a README with a page). Returns the path."""
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise UserError(f"{path}: {what}'s name must end in {' or '.join(suffixes)}", field=field)
    return path


def check_output_file(path: str | os.PathLike, field: str = "out") -> Path:
    """Refuse an output file (a command's ``--out FILE``) whose folder does not exist or is not a
    folder, before any work: a mistyped folder is not made silently (fmpy's and stable-baselines3's
    habit; docs/reliability.md). Returns the path."""
    path = Path(path)
    folder = path.parent
    if not folder.exists():
        raise UserError(f"{path}: the folder {folder} does not exist (make it first)", field=field)
    if not folder.is_dir():
        raise UserError(f"{path}: cannot write: {folder} is not a folder", field=field)
    check_replaceable(path, field)
    return path


def _missing_folders(path: Path, field: str | None) -> list[Path]:
    """The folders on the way down to ``path`` that do not exist, outermost first; a ``..`` among them
    (``sub/..`` with no ``sub``) is refused: it would make ``sub`` only to leave it again."""
    missing: list[Path] = []
    probe = path
    while not os.path.lexists(probe) and probe != probe.parent:
        if probe.name == "..":
            raise UserError(f"{path}: goes up ('..') out of {probe.parent}, which does not exist", field=field)
        missing.insert(0, probe)
        probe = probe.parent
    return missing


def make_folder(path: str | os.PathLike, exist_ok: bool = True, field: str | None = None) -> Path | None:
    """Make the folder ``path`` with its missing parents; returns the outermost folder made here (None:
    none was), for the caller to remove on a later failure. When a ``mkdir`` fails the folders made
    here are removed again (only those: one another process made meanwhile is not). FileExistsError
    when ``path`` is a file, or exists at all with ``exist_ok=False``, as ``mkdir`` says; ``field`` names the
    flag of a refusal (``sub/..`` without ``sub``)."""
    path = Path(path)
    missing = _missing_folders(path, field)
    if not missing and not (exist_ok and path.is_dir()):  # as mkdir says
        raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), str(path))
    made: list[Path] = []
    try:
        for folder in missing:
            try:
                os.mkdir(folder)
            except FileExistsError:
                if (folder == path and not exist_ok) or not folder.is_dir():
                    raise
                continue  # another process made it: not ours to remove
            made.append(folder)
    except BaseException:
        if made:
            shutil.rmtree(made[0], ignore_errors=True)
        raise
    return made[0] if made else None


@contextlib.contextmanager
def new_folder(path: str | os.PathLike) -> Iterator[Path]:
    """``path``, made with its missing parents (:func:`make_folder`); when the block raises, the folders
    made here are removed again with what the block wrote into them, so a failed command leaves no
    folder it created (docs/reliability.md, "A user mistake is one line": the output folder as it was)."""
    path = Path(path)
    outermost = make_folder(path)
    try:
        yield path
    except BaseException:
        if outermost is not None:
            shutil.rmtree(outermost, ignore_errors=True)
        raise


def check_not_an_input(target: str | os.PathLike, inputs: Iterable[str | os.PathLike], field: str | None = None) -> None:
    """UserError when the output ``target`` is one of the command's own ``inputs`` (the same file,
    under any name): renaming the output over it would destroy what the run read (docs/reliability.md,
    "nothing good destroyed"). A ``target`` that is a symbolic link is not its file: the rename
    replaces the link."""
    try:
        mine = os.lstat(target)
    except OSError:
        return
    for source in inputs:
        try:
            theirs = os.stat(source)
        except OSError:
            continue
        if (mine.st_dev, mine.st_ino) == (theirs.st_dev, theirs.st_ino):
            raise UserError(f"{target}: would replace {source}, an input of this command: write the output elsewhere",
                            field=field)


def check_no_link_inside(target: str | os.PathLike, folders: Iterable[str | os.PathLike], field: str | None = None) -> None:
    """UserError naming the first symbolic link on the way to the output folder ``target`` that lies inside
    one of ``folders`` (the run directories a command reads or resumes): ``RUN/checkpoints -> /elsewhere``
    or ``RUN/eval -> /tmp/x`` would carry the writes out of the run, so it is refused as a linked file is
    (:func:`open_in_place`; docs/reliability.md). Links above ``folders`` and outputs outside them pass:
    those are the user's own choice. For an output file, ``target`` is its folder (a rename replaces a link)."""
    roots = {}
    for folder in folders:
        with contextlib.suppress(OSError):
            roots[Path(folder).resolve(strict=True)] = folder
    given = Path(target)
    shown, real = (Path(given.anchor), Path(given.anchor)) if given.is_absolute() else (Path(), Path.cwd().resolve())
    for part in given.parts[1 if given.is_absolute() else 0:]:
        shown, step = shown / part, real / part
        inside = next((roots[root] for root in roots if real == root or root in real.parents), None)
        if inside is not None and step.is_symlink():
            raise UserError(f"{shown}: is a symbolic link inside {inside}, and what is written there would leave it "
                            "(replace the link by a folder)", field=field)
        try:
            real = step.resolve()
        except (OSError, RuntimeError):  # a link loop (RuntimeError before Python 3.13): the writer reports it
            return


def remove_stale_temporaries(folder: str | os.PathLike) -> int:
    """Remove the temporaries (``.NAME.*.tmp``, :func:`temporary_prefix`) left in ``folder`` by a process
    killed mid-write; returns how many. Call it only while holding the folder's lock (:class:`DirectoryLock`)."""
    removed = 0
    for stale in Path(folder).glob(f".*.*{TEMP_SUFFIX}"):
        stale.unlink(missing_ok=True)
        removed += 1
    return removed


def open_in_place(path: str | os.PathLike, flags: int, mode: int = 0o666) -> int:
    """A descriptor of ``path`` opened with ``flags`` (``O_CREAT`` makes it) for a write in place: a lock,
    an appended table or log. Never through a link: a symbolic link (``O_NOFOLLOW``), a FIFO or a device,
    or a file with another hard link would carry the write to a file outside the folder, so each is a
    UserError naming ``path`` (docs/reliability.md); other OSErrors pass."""
    path = Path(path)
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | os.O_NONBLOCK, mode)  # NONBLOCK: a FIFO must not hang the open
    except OSError as exc:
        if exc.errno not in (errno.ELOOP, errno.ENXIO):
            raise
        fd = None
    info = os.fstat(fd) if fd is not None else None
    if info is not None and stat.S_ISREG(info.st_mode) and info.st_nlink == 1:
        os.set_blocking(fd, True)
        return fd
    if fd is not None:
        os.close(fd)
    what = ("a symbolic link" if fd is None and path.is_symlink() else "not a regular file" if info is None
            or not stat.S_ISREG(info.st_mode) else f"a file with {info.st_nlink} hard links")
    raise UserError(f"{path}: is {what}, and a file written in place must be one of its own (remove it)")


def remove_folder(path: str | os.PathLike) -> None:
    """Remove the folder ``path`` and what it holds (what cannot be removed stays), also when Ctrl-C comes
    during it: the removal is finished first, then the KeyboardInterrupt goes on (an interrupted
    ``shutil.rmtree`` left a temporary folder half removed in $TMPDIR; docs/reliability.md)."""
    try:
        shutil.rmtree(path, ignore_errors=True)
    except KeyboardInterrupt:
        shutil.rmtree(path, ignore_errors=True)
        raise


def remove_own_folder(path: str | os.PathLike, owner: int) -> None:
    """:func:`remove_folder` in the process ``owner`` (the pid of the one that made ``path``) only: a child of
    ``os.fork`` that ends normally runs the finalizers and ``finally`` blocks it inherited, and would remove
    its parent's folder from under it (docs/reliability.md)."""
    if os.getpid() == owner:
        remove_folder(path)


@contextlib.contextmanager
def scratch_folder(prefix: str = "berth-", dir: str | os.PathLike | None = None, suffix: str = "") -> Iterator[Path]:
    """A new temporary folder (``tempfile.mkdtemp``: in ``dir``, default $TMPDIR) for the block, removed when
    it ends however it ends (:func:`remove_folder`; ``tempfile.TemporaryDirectory`` stops removing it at Ctrl-C),
    by the process that made it (:func:`remove_own_folder`: not by a forked child leaving the block)."""
    owner = os.getpid()
    folder = Path(tempfile.mkdtemp(prefix=prefix, dir=dir, suffix=suffix))
    try:
        yield folder
    finally:
        remove_own_folder(folder, owner)


class DirectoryLock:
    """An exclusive ``flock`` on ``FOLDER/.lock`` for as long as the lock is held.

    The operating system releases it when the process exits in any way (``kill -9`` included), so
    a lock is never stale. A second holder gets a one-line UserError at once (no waiting).
    """

    NAME = ".lock"

    def __init__(self, folder: str | os.PathLike, what: str = "run directory") -> None:
        self.folder, self.what = Path(folder), what
        self._handle: IO[bytes] | None = None

    def acquire(self) -> DirectoryLock:
        import fcntl

        path = self.folder / self.NAME
        try:
            handle = os.fdopen(open_in_place(path, os.O_RDWR | os.O_CREAT), "r+b")
        except OSError as exc:
            raise UserError(f"{self.folder}: cannot lock the {self.what} ({exc.strerror})") from None
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            raise UserError(f"{self.folder}: another process is using this {self.what} (it holds {path}); "
                            f"wait for it to finish or use another folder") from None
        handle.truncate(0)
        handle.write(f"{os.getpid()}\n".encode())
        handle.flush()
        self._handle = handle
        return self

    def held(self) -> bool:
        """Whether a live process holds the lock, asked without writing anything (the lock file is
        opened read-only: a folder on read-only media, or one a reader may not write, can be asked)."""
        import fcntl

        try:
            handle = os.fdopen(os.open(self.folder / self.NAME, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK), "rb")
        except OSError:
            return False  # no lock file (or a link, which acquire refuses): nobody holds it
        with handle:
            try:
                fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                return True
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
        return False

    def release(self) -> None:
        if self._handle is not None:
            self._handle.close()  # closing the descriptor drops the flock
            self._handle = None

    def __enter__(self) -> DirectoryLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def _open_for_reading(path: Path) -> IO[bytes]:
    """``path`` opened for reading without waiting for a writer: a FIFO nobody writes to reads as
    empty at once (a blocking open waited for ever), a pipe with a writer (``<(...)``) as its data."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bytes(path: str | os.PathLike, what: str, max_bytes: int = MAX_TEXT_BYTES) -> bytes:
    """The file's bytes, refusing a missing or unreadable file and one over ``max_bytes``."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise UserError(f"{path}: {what} is {size:,} bytes, more than the limit of {max_bytes:,}")
        with _open_for_reading(path) as handle:
            data = handle.read(max_bytes + 1)
    except FileNotFoundError:
        raise UserError(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise UserError(f"{path}: is a directory, expected a {what}") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read the {what} ({exc.strerror})") from None
    if len(data) > max_bytes:  # grew while we read it
        raise UserError(f"{path}: {what} is more than the limit of {max_bytes:,} bytes")
    return data


def decode_utf8(data: bytes, path: str | os.PathLike, what: str) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: {what} is not UTF-8 text (byte {exc.start}: {data[exc.start:exc.start + 1]!r})") from None


def read_text(path: str | os.PathLike, what: str, max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The file as strict UTF-8 text (a leading BOM is dropped)."""
    text = decode_utf8(read_bytes(path, what, max_bytes), path, what)
    return text[1:] if text.startswith("\ufeff") else text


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


def read_json(path: str | os.PathLike, what: str, max_bytes: int = MAX_TEXT_BYTES) -> Any:
    """Read, decode and parse a JSON file with every limit of this module."""
    return parse_json(read_text(path, what, max_bytes), str(path))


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
