"""The ``berth`` command: one entry point, one module per subcommand in ``rlfd.commands``.

Each command module (``export-system``: ``export_system_cmd``) defines ``register(subparsers)``, which adds its parser and sets
``handler=func(args) -> int``; handlers import heavy packages (torch, meshcat) only when run.
A :class:`fmu.errors.UserError` becomes one line on stderr and exit status 2 (README, Usage).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from fmu.errors import UserError
from rlfd.config import ConfigError

COMMANDS = ("fmu", "simulate", "train", "eval", "export", "export-system", "view", "plot", "sweep", "robustness", "nmpc")


class OneLineParser(argparse.ArgumentParser):
    """argparse whose usage errors are one line naming the flag, exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="berth",
        description="usv-berthing: build the vessel FMU, simulate, train RLfD berthing controllers "
        "(SGAC, MP-DDPG, TD3), export them as FMUs, and watch them berth.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"rlfd.commands.{name.replace('-', '_')}_cmd").register(sub)
    return parser


def flag(field: str) -> str:
    """The command-line flag of a setting or argument: ``batch_size`` -> ``--batch-size``."""
    return "--" + field.replace("_", "-")


def message(exc: UserError) -> str:
    """The one line of a user error, with the flag of its field where it has one."""
    if isinstance(exc, ConfigError):
        return f"{flag(exc.field)}: {exc.reason}"
    return f"{flag(exc.field)}: {exc}" if exc.field else str(exc)


def _interrupt_on_sigterm() -> None:
    """SIGTERM (``kill``, a batch system's stop) ends a command like Ctrl-C does: through
    KeyboardInterrupt, so a sweep stops its workers and a training run keeps its last checkpoint."""
    import signal
    import threading

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, interrupt)


def _actions(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[argparse.Action]:
    """The actions of the (sub)command ``args`` ran, nested subcommands (``fmu build``) included."""
    found = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            chosen = getattr(args, action.dest, None)
            if chosen in action.choices:
                found += _actions(action.choices[chosen], args)
        else:
            found.append(action)
    return found


def empty_argument(parser: argparse.ArgumentParser, args: argparse.Namespace) -> str | None:
    """The flag (or positional argument) given as an empty string: never a path or a value of ours, and
    ``Path("")`` is the current folder (``--out "$RUN"`` with RUN unset trained into it)."""
    for action in _actions(parser, args):
        value = getattr(args, action.dest, None)
        if value == "" or (isinstance(value, list) and "" in value):
            return max(action.option_strings, key=len) if action.option_strings else str(action.metavar or action.dest)
    return None


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    empty = empty_argument(parser, args)
    if empty is not None:
        print(f"berth {args.command}: error: {empty}: is empty (give a path or a value)", file=sys.stderr)
        return 2
    _interrupt_on_sigterm()
    try:
        return int(args.handler(args) or 0)
    except UserError as exc:
        print(f"berth {args.command}: error: {message(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"berth {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader left (``berth sweep ... --status DIR | head``): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # so that the exit's flush stays quiet
        return 141  # 128 + SIGPIPE, what a shell reports for a command whose reader left


if __name__ == "__main__":
    sys.exit(main())
