"""Running a sweep (:mod:`rlfd.sweep.sweep`): every unfinished run trained, on local processes or on Ray.

- **Local** (default): ``workers`` slots (``os.cpu_count()``); each run is one fresh process of the
  ``spawn`` context with one torch thread, so a crash (a segfault, the OOM killer, ``kill -9``)
  ends that run only: it is recorded as failed and the others go on. Its stderr goes to
  ``OUT/.sweep/logs/RUN.log``.
- **Ray** (``ray_address``): each run is one Ray task (``num_cpus=1``). Without ``storage`` the
  cluster shares the disk: the task trains straight into ``OUT/RUN`` (the same absolute path on
  every node). With ``storage`` (a folder every node mounts, e.g. NFS): the task trains into a
  temporary folder on its node and copies the run directory to ``STORAGE/RUN`` after every
  checkpoint and at the end; the driver copies ``STORAGE/RUN`` into ``OUT/RUN`` when the task ends,
  and holds ``OUT/RUN``'s lock meanwhile (``--status`` shows it running).

Both are idempotent: a finished run is skipped, an interrupted one resumed from its last
checkpoint (``rlfd.training.train.train(..., resume=True)``: the episodes after it are run again and give
the same numbers), one that died before its first checkpoint starts again. A failing run is
recorded (``OUT/.sweep/failures/RUN.txt``, first line the reason) and does not stop the others.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from fmu.errors import UserError, note
from fmu.files import (TEMP_SUFFIX, DirectoryLock, atomic_write, check_no_link_inside, new_folder, open_in_place, scratch_folder)
from rlfd.sweep.sweep import STATE_DIR, Run, Sweep
from rlfd.sweep.sweep_state import (clear_failure, config_conflict, episodes_done, failure_reason, finished, log_path,
                              record_failure)

__all__ = ["Outcome", "run_sweep", "train_one"]


@dataclass
class Outcome:
    run: Run
    status: str  # "skipped" (already finished), "done" or "failed"
    reason: str = ""
    seconds: float = 0.0


# ---- one run, in whatever process trains it ------------------------------------------------------

def one_thread() -> None:
    """One torch (and BLAS/OpenMP) thread in this process: the pool gives each run one core."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    import torch

    torch.set_num_threads(1)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # already set in this process (a reused Ray worker)
        pass


def _tidy_fresh(run_dir: Path) -> None:
    """A run killed after creating its folder but before writing ``config.json`` may leave an empty
    ``checkpoints/`` and temporaries: remove those (nothing else) so it can start afresh."""
    if not run_dir.is_dir() or (run_dir / "config.json").exists():
        return
    for folder in (run_dir, run_dir / "checkpoints"):
        for stale in folder.glob(f".*{TEMP_SUFFIX}"):
            stale.unlink(missing_ok=True)
    checkpoints = run_dir / "checkpoints"
    if checkpoints.is_dir() and not any(checkpoints.iterdir()):
        checkpoints.rmdir()


def train_one(run: Run, out: Path, callbacks: tuple[Any, ...] = ()) -> tuple[bool, str, str]:
    """Train (resume, or leave alone when finished) ``run`` into ``out/run.run_dir``.

    Returns (ok, reason, details); never raises for a failing run."""
    from rlfd.training.train import train

    run_dir = out / run.run_dir
    try:
        if finished(run_dir, run.episodes):
            conflict = config_conflict(run_dir, run)
            return (False, conflict, "") if conflict else (True, "", "")
        check_no_link_inside(run_dir / "checkpoints", [out])  # OUT/RUN or RUN/checkpoints: a link out of the sweep folder
        _tidy_fresh(run_dir)
        train(run.config(), run_dir, resume=(run_dir / "config.json").is_file(), progress=False,
              callbacks=list(callbacks))
        if not finished(run_dir, run.episodes):
            return False, f"{run_dir}: training ended before episode {run.episodes}", ""
        return True, "", ""
    except UserError as exc:
        return False, str(exc), ""
    except Exception as exc:  # a crash inside training: the reason, and the traceback for the record
        return False, f"{type(exc).__name__}: {exc}", traceback.format_exc()


def _die_with_parent() -> None:
    """Linux: this worker gets SIGKILL when the sweep's driver dies (``kill -9`` included), so no run
    goes on training unwatched and holding its run directory's lock; it resumes on the next sweep."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    PR_SET_PDEATHSIG = 1
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the driver died before the call
        os._exit(1)


def _child_main(run_data: dict[str, Any], out: str, log: str) -> None:
    """Entry point of a local worker process (spawn context)."""
    _die_with_parent()
    Path(log).parent.mkdir(parents=True, exist_ok=True)
    run = Run.from_dict(run_data)
    try:
        fd = open_in_place(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)  # never through a link out of OUT
    except UserError as exc:
        record_failure(out, run, str(exc))
        os._exit(1)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    one_thread()
    ok, reason, details = train_one(run, Path(out))
    if not ok:
        record_failure(out, run, reason, details)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0 if ok else 1)


# ---- the local pool ------------------------------------------------------------------------------

class _LocalPool:
    def __init__(self, out: Path, workers: int) -> None:
        import multiprocessing

        self.out, self.workers = out, workers
        self.ctx = multiprocessing.get_context("spawn")  # never fork a driver that may hold torch threads
        self.live: set[Any] = set()
        self.guard = threading.Lock()
        self.stopping = False

    def run_one(self, run: Run) -> Outcome:
        start = time.time()
        if self.stopping:
            return Outcome(run, "failed", "the sweep was interrupted")
        clear_failure(self.out, run)
        proc = self.ctx.Process(target=_child_main, args=(run.to_dict(), str(self.out), str(log_path(self.out, run))),
                                name=f"berth-sweep {run.run_dir}", daemon=False)
        with self.guard:
            proc.start()
            self.live.add(proc)
        proc.join()
        with self.guard:
            self.live.discard(proc)
        seconds = time.time() - start
        if proc.exitcode == 0 and finished(self.out / run.run_dir, run.episodes):
            return Outcome(run, "done", "", seconds)
        if self.stopping and proc.exitcode == -9:  # killed by stop(): the user stopped the sweep, the run is
            return Outcome(run, "failed", "the sweep was interrupted", seconds)  # interrupted, not failed (--status)
        reason = failure_reason(self.out, run)
        if reason is None:  # the process died without a word: a signal, the OOM killer, a segfault
            code = proc.exitcode
            how = f"killed by signal {-code} ({_signal_name(-code)})" if code is not None and code < 0 else f"exit status {code}"
            reason = f"the training process died ({how}); see {log_path(self.out, run)}"
            record_failure(self.out, run, reason)
        return Outcome(run, "failed", reason, seconds)

    def stop(self) -> None:
        self.stopping = True
        with self.guard:
            for proc in list(self.live):
                proc.kill()

    def map(self, runs: list[Run], done: Callable[[Outcome], None]) -> None:
        with ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="sweep") as pool:
            futures = [pool.submit(self.run_one, run) for run in runs]
            try:
                for future in _as_completed(futures):
                    done(future.result())
            except BaseException:
                self.stop()
                for future in futures:
                    future.cancel()
                raise


def _as_completed(futures):
    from concurrent.futures import as_completed

    return as_completed(futures)


def _signal_name(number: int) -> str:
    import signal

    try:
        return signal.Signals(number).name
    except ValueError:
        return "unknown signal"


# ---- Ray -----------------------------------------------------------------------------------------

SYNC_LAST = ("checkpoints/last.pt",)  # copied last: a copy cut short leaves rows after the checkpoint, never before


def mirror(src: Path, dst: Path) -> None:
    """Make ``dst`` hold exactly ``src``'s run files (not its lock, not temporaries), each file
    replaced atomically, the checkpoint last (``keep_rows`` trims rows written after it on resume)."""
    files = sorted(p.relative_to(src).as_posix() for p in src.rglob("*")
                   if p.is_file() and p.name != DirectoryLock.NAME and not p.name.endswith(TEMP_SUFFIX))
    files = [f for f in files if f not in SYNC_LAST] + [f for f in files if f in SYNC_LAST]
    dst.mkdir(parents=True, exist_ok=True)
    for name in files:
        target = dst / name
        target.parent.mkdir(parents=True, exist_ok=True)
        source = src / name
        try:
            if target.is_file() and target.stat().st_size == source.stat().st_size and \
                    target.read_bytes() == source.read_bytes():
                continue
            atomic_write(target, source.read_bytes(), fsync=False)
        except FileNotFoundError:  # gone meanwhile (a snapshot replaced)
            continue
    keep = set(files)
    for path in sorted(dst.rglob("*"), reverse=True):
        rel = path.relative_to(dst).as_posix()
        if path.is_file() and rel not in keep and path.name != DirectoryLock.NAME:
            path.unlink()


def _ray_sync_callback(local: Path, remote: Path, every: int, episodes: int):
    from rlfd.training.callbacks import BaseCallback

    class SyncToStorage(BaseCallback):
        def on_episode_end(self, trainer, result) -> None:
            if result.episode % every == 0 or result.episode == episodes:
                mirror(local, remote)

        def on_train_end(self, trainer) -> None:
            mirror(local, remote)

    return SyncToStorage()


def _ray_task(run_data: dict[str, Any], out: str, storage: str | None) -> tuple[bool, str, str]:
    """One training run inside a Ray worker."""
    one_thread()
    run = Run.from_dict(run_data)
    if storage is None:
        return train_one(run, Path(out))
    remote = Path(storage) / run.run_dir
    with scratch_folder("berth-sweep-") as tmp:
        local = Path(tmp) / run.run_dir
        if remote.is_dir():
            mirror(remote, local)
        every = run.config().checkpoint_every
        ok, reason, details = train_one(run, Path(tmp), callbacks=(_ray_sync_callback(local, remote, every, run.episodes),))
        if local.is_dir():
            mirror(local, remote)
        return ok, reason, details


RAY_CONNECT_TIMEOUT = 20.0  # seconds: a cluster address that does not answer within it is refused


def _host_port(address: str) -> tuple[str, int] | None:
    """(host, port) of ``HOST:PORT`` or ``ray://HOST:PORT`` (``[::1]:6379`` too); None for ``auto`` and the like."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def probe_ray_address(address: str, timeout: float | None = None) -> None:
    """Refuse, within ``timeout`` (default :data:`RAY_CONNECT_TIMEOUT`), a cluster address whose port does
    not answer: ``ray.init`` would wait for it for minutes (docs/scaling.md)."""
    target = _host_port(address)
    if target is None:
        return
    import socket

    seconds = RAY_CONNECT_TIMEOUT if timeout is None else timeout
    try:
        socket.create_connection(target, timeout=seconds).close()
    except socket.timeout:
        raise UserError(f"{address}: no Ray cluster answers there (no answer in {seconds:g} s)", field="ray") from None
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise UserError(f"{address}: no Ray cluster answers there ({reason})", field="ray") from None


class _RayPool:
    def __init__(self, out: Path, address: str, workers: int | None, storage: Path | None) -> None:
        try:
            import ray
        except ImportError:
            raise UserError("Ray is not installed (pip install 'usv-berthing[cluster]')", field="ray") from None
        self.ray, self.out, self.storage = ray, out, storage
        if not ray.is_initialized():
            if address == "local":  # a one-machine cluster on loopback only
                ray.init(num_cpus=workers or os.cpu_count() or 1, _node_ip_address="127.0.0.1",
                         include_dashboard=False, log_to_driver=False)
            else:
                probe_ray_address(address)
                try:
                    ray.init(address=address, log_to_driver=False)
                except (ConnectionError, ValueError, RuntimeError) as exc:
                    raise UserError(f"{address}: cannot connect to the Ray cluster ({exc})", field="ray") from None
            self.owned = True
        else:
            self.owned = False
        self.task = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        self.stopping = False

    def _prepare(self, run: Run) -> DirectoryLock | None:
        clear_failure(self.out, run)
        if self.storage is None:
            return None
        local, remote = self.out / run.run_dir, self.storage / run.run_dir
        local.mkdir(parents=True, exist_ok=True)
        lock = DirectoryLock(local).acquire()
        if remote.is_dir() and episodes_done(remote) > episodes_done(local):
            mirror(remote, local)  # storage is ahead (the driver was stopped while the task ran)
        mirror(local, remote)
        return lock

    def map(self, runs: list[Run], done: Callable[[Outcome], None]) -> None:
        ray = self.ray
        pending: dict[Any, tuple[Run, float, DirectoryLock | None]] = {}
        out = str(self.out.resolve())
        storage = str(self.storage.resolve()) if self.storage is not None else None
        try:
            for run in runs:
                lock = self._prepare(run)
                pending[self.task.remote(run.to_dict(), out, storage)] = (run, time.time(), lock)
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                run, start, lock = pending.pop(ready[0])
                try:
                    ok, reason, details = ray.get(ready[0])
                except Exception as exc:  # the worker died (WorkerCrashedError), or the task could not run
                    ok, reason, details = False, f"the Ray task failed ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})", ""
                if self.storage is not None:
                    remote = self.storage / run.run_dir
                    if remote.is_dir():
                        mirror(remote, self.out / run.run_dir)
                    lock.release()
                ok = ok and finished(self.out / run.run_dir, run.episodes)
                if not ok:
                    record_failure(self.out, run, reason or "training ended early", details)
                done(Outcome(run, "done" if ok else "failed", reason, time.time() - start))
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        finally:
            for _, _, lock in pending.values():
                if lock is not None:
                    lock.release()

    def close(self) -> None:
        if self.owned:
            self.ray.shutdown()


# ---- the sweep -----------------------------------------------------------------------------------

def run_sweep(sweep: Sweep, out: str | os.PathLike, workers: int | None = None, ray_address: str | None = None,
              storage: str | os.PathLike | None = None, progress: bool = True,
              on_outcome: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """Train every unfinished run of ``sweep`` into ``out``; returns one Outcome per run, in grid order.

    ``workers``: local processes (default ``os.cpu_count()``), or the CPUs of a local Ray
    instance (``ray_address="local"``). ``ray_address``: ``"auto"``, ``"local"`` or a cluster's
    address; with Ray already initialised in this process, that instance. ``storage``: see the module."""
    out = Path(out)
    if workers is not None and workers < 1:
        raise UserError("must be >= 1", field="workers")
    if storage is not None and ray_address is None:
        raise UserError("is for Ray runs (local runs write into the output folder itself)", field="storage")
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a folder", field="out")
    ray_pool = _RayPool(out, ray_address, workers, Path(storage) if storage is not None else None) \
        if ray_address is not None else None  # connect first: a cluster that is not there writes nothing
    try:
        return _run(sweep, out, workers, ray_pool, storage, progress, on_outcome)
    except OSError as exc:  # the driver's own writes (failure records, logs) on a full disk: one line
        raise UserError(f"{out}: the sweep stopped: {exc.strerror or exc} (the runs keep their last checkpoints; "
                        "start the sweep again to go on)", field="out") from None
    finally:
        if ray_pool is not None:
            ray_pool.close()


def _start(sweep: Sweep, out: Path, storage: str | os.PathLike | None) -> DirectoryLock:
    """``OUT/.sweep`` (and ``storage``) made, the sweep lock taken (one sweep per folder at a time) and the
    sweep file kept there. A start that fails (a full disk, another sweep) removes the folders it made
    and holds no lock (docs/reliability.md)."""
    lock = None
    try:
        with new_folder(out / STATE_DIR), new_folder(storage) if storage is not None else contextlib.nullcontext():
            lock = DirectoryLock(out / STATE_DIR, what="sweep folder").acquire()
            if sweep.text:
                atomic_write(out / STATE_DIR / "sweep.toml", sweep.text, fsync=False)
    except BaseException as exc:
        if lock is not None:
            lock.release()
        if isinstance(exc, OSError):
            raise UserError(f"{out}: cannot create the sweep folder ({exc.strerror or exc})", field="out") from None
        raise
    return lock


def _run(sweep: Sweep, out: Path, workers: int | None, ray_pool: _RayPool | None, storage: Any, progress: bool,
         on_outcome: Callable[[Outcome], None] | None) -> list[Outcome]:
    from tqdm import tqdm

    sweep_lock = _start(sweep, out, storage)
    try:
        outcomes: dict[str, Outcome] = {}
        todo = []
        for run in sweep.runs:
            if finished(out / run.run_dir, run.episodes) and config_conflict(out / run.run_dir, run) is None:
                clear_failure(out, run)
                outcomes[run.run_dir] = Outcome(run, "skipped")
            else:
                todo.append(run)
        bar = tqdm(total=len(sweep.runs), initial=len(outcomes), unit="run", desc="sweep", file=sys.stderr,
                   disable=not progress, dynamic_ncols=True)
        counts = {"done": len(outcomes), "failed": 0, "ended": 0}

        def done(outcome: Outcome) -> None:
            outcomes[outcome.run.run_dir] = outcome
            counts["done" if outcome.status == "done" else "failed"] += 1
            counts["ended"] += 1
            left = len(todo) - counts["ended"]
            line = f"{outcome.status:6} {outcome.run.run_dir} ({outcome.seconds:.0f} s)"
            if outcome.status == "failed":
                line += f": {outcome.reason}"
            if progress:
                note(line, lambda text: bar.write(text, file=sys.stderr))
            bar.update(1)
            bar.set_postfix_str(f"done {counts['done']}, failed {counts['failed']}, "
                                f"running {min(left, workers_used)}, waiting {max(0, left - workers_used)}")
            if on_outcome is not None:
                on_outcome(outcome)

        if ray_pool is None:
            workers_used = workers or os.cpu_count() or 1
            pool: Any = _LocalPool(out.resolve(), workers_used)
        else:
            pool = ray_pool
            workers_used = int(pool.ray.cluster_resources().get("CPU", 1))
        bar.set_postfix_str(f"{len(todo)} to train, {len(outcomes)} already done")
        try:
            if todo:
                pool.map(todo, done)
        finally:
            bar.close()
        return [outcomes[r.run_dir] for r in sweep.runs if r.run_dir in outcomes]
    finally:
        sweep_lock.release()
