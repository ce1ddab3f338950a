"""Reading and writing the package's files safely: one place for both (docs/reliability.md).

Writing: :func:`atomic_write` and :func:`atomic_output` write beside the target and rename over it,
so a reader (or a run resumed after ``kill -9``) sees the old file or the new one, never half of
one, and a failed write (disk full, a kill) leaves no temporary file behind except after a kill,
which :func:`remove_stale_temporaries` clears.

Reading: :func:`read_text` and :func:`read_json` enforce a size limit and strict UTF-8, and the
JSON reader has :func:`fmu.parsing.parse_json`'s refusals. Every refusal is a one-line
:class:`~fmu.errors.UserError` naming the file.

Beside it: names that become path components (:mod:`fmu.names`), numbers and JSON (:mod:`fmu.parsing`)
and the package's archives (:mod:`fmu.archives`).
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO, Any

from fmu.errors import UserError
from fmu.parsing import parse_json

MAX_TEXT_BYTES = 64 * 1024 * 1024  # 64 MiB: a 100,000-vertex harbour file is about 4 MB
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


def check_writable_beside(path: str | os.PathLike, what: str, field: str | None = None) -> None:
    """Refuse an output whose folder takes no new file (read-only, no permission), before the work that
    makes it: a temporary is made beside ``path`` (as the writers make theirs) and removed again."""
    path = Path(path)
    try:
        fd, tmp = _temporary_beside(path)
    except OSError as exc:
        raise UserError(f"{path}: cannot write the {what} in {path.parent} ({exc.strerror or exc})", field=field) from None
    os.close(fd)
    tmp.unlink(missing_ok=True)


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
                fcntl.flock(handle.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)  # shared: two askers never see each other as the holder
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


def read_json(path: str | os.PathLike, what: str, max_bytes: int = MAX_TEXT_BYTES) -> Any:
    """Read, decode and parse a JSON file with every limit of this module."""
    return parse_json(read_text(path, what, max_bytes), str(path))
