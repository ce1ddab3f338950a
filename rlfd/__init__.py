"""usv-berthing learning: the gymnasium berthing environment, MPBE and the RLfD learners.

``import rlfd`` registers ``USVBerthing-v0`` with gymnasium and imports no torch; the learning
modules (``rlfd.networks.nets``, ``rlfd.algos`` ...) import it when used.
"""

import contextlib
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def interrupt_in_one_line(name: str) -> Iterator[None]:
    """Ctrl-C that ends the block (imports, before any handler of ``berth`` runs: the half second it takes to
    start) is reported by the interpreter as the one line ``NAME: interrupted``, not a traceback
    (docs/reliability.md); nothing changes unless that happens."""
    try:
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


with interrupt_in_one_line("import rlfd"):
    import gymnasium

    from fmu.task import MAX_STEPS

    # gymnasium's TimeLimit at the paper's T = 150, where the env truncates on its own (docs/training.md)
    gymnasium.register(id="USVBerthing-v0", entry_point="rlfd.envs.berthing:BerthingEnv", max_episode_steps=MAX_STEPS)

__version__ = "0.1.0"
