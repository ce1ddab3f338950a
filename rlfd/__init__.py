"""usv-berthing learning: the gymnasium berthing environment, MPBE and the RLfD learners.

``import rlfd`` registers ``USVBerthing-v0`` with gymnasium and imports no torch; the learning
modules (``rlfd.networks.nets``, ``rlfd.algos`` ...) import it when used.
"""

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator


@contextlib.contextmanager
def interrupts_held() -> Iterator[None]:
    """SIGINT and SIGTERM that come during the block are held and delivered to their own handlers (Ctrl-C's
    raises KeyboardInterrupt) when it ends; a signal Python does not handle (ignored, default) is left alone,
    and so is every signal in a thread but the main one."""
    handled = [s for s in (signal.SIGINT, signal.SIGTERM) if callable(signal.getsignal(s))]
    if threading.current_thread() is not threading.main_thread() or not handled:
        yield
        return
    came: list[int] = []
    previous = {signum: signal.signal(signum, lambda number, frame: came.append(number)) for signum in handled}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in dict.fromkeys(came):  # each once
            signal.raise_signal(signum)


@contextlib.contextmanager
def started_in_one_line(name: str) -> Iterator[None]:
    """Imports while ``berth`` starts (the half second before any handler of it runs): Ctrl-C is held until they
    are done (:func:`interrupts_held`: numpy or torch stopped half way swallow it, turn it into an ImportError or
    abort), then raised and reported by the interpreter as the one line ``NAME: interrupted``, not a traceback
    (docs/reliability.md); nothing changes unless that happens."""
    try:
        with interrupts_held():
            yield
    except KeyboardInterrupt:
        previous = sys.excepthook

        def one_line(kind: type[BaseException], value: BaseException, traceback: object) -> None:
            if issubclass(kind, KeyboardInterrupt):
                print(f"{name}: interrupted", file=sys.stderr)
            else:
                previous(kind, value, traceback)  # type: ignore[arg-type]

        sys.excepthook = one_line
        raise


with started_in_one_line("import rlfd"):
    import gymnasium

    from fmu.task import MAX_STEPS

    # gymnasium's TimeLimit at the paper's T = 150, where the env truncates on its own (docs/training.md)
    gymnasium.register(id="USVBerthing-v0", entry_point="rlfd.envs.berthing:BerthingEnv", max_episode_steps=MAX_STEPS)

__version__ = "0.1.0"
