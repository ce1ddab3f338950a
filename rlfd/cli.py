"""The ``berth`` command: one entry point, one module per subcommand in ``rlfd.commands``.

Each command module (``export-system``: ``export_system_cmd``) defines ``register(subparsers)``, which adds its parser and sets
``handler=func(args) -> int``; handlers import heavy packages (torch, meshcat) only when run.
A :class:`fmu.errors.UserError` becomes one line on stderr and exit status 2 (README, Usage).
"""

from __future__ import annotations

from rlfd import interrupts_held, started_in_one_line

with started_in_one_line("berth"):  # Ctrl-C while berth starts: held, then one line
    import argparse
    import contextlib
    import errno
    import importlib
    import importlib.abc
    import importlib.machinery
    import os
    import re
    import sys
    from collections.abc import Iterator
    from typing import Any

    from fmu.errors import UserError, note, one_line
    from rlfd.config import ConfigError
    from rlfd.stdio import StdoutError, interrupt_on_signals, standard_streams

# OSErrors that are the user's system, not a bug of ours, wherever they come from (a scratch folder in $TMPDIR
# too): one line (docs/reliability.md). Only a name the user gave can be too long for the system.
DISK_ERRORS = {errno.ENAMETOOLONG: f"{os.strerror(errno.ENAMETOOLONG)} (a name is at most 255 bytes)",
               errno.ENOSPC: f"{os.strerror(errno.ENOSPC)} (free some space and run again)",
               errno.EDQUOT: f"{os.strerror(errno.EDQUOT)} (free some space and run again)",
               errno.ELOOP: f"{os.strerror(errno.ELOOP)} (a loop of symbolic links)"}
SYMLINK_LOOP = "Symlink loop from "  # how Path.resolve() (Python 3.11, 3.12) reports ELOOP: a RuntimeError


def symlink_loop(exc: RuntimeError) -> str | None:
    """The path of Path.resolve()'s symbolic-link loop error, else None (another RuntimeError: a bug)."""
    text = str(exc)
    return text[len(SYMLINK_LOOP):].strip("'\"") if text.startswith(SYMLINK_LOOP) else None


NEGATIVE_VALUE = re.compile(r"-\.?[0-9][0-9.eE+-]*(,[0-9.eE+-]*)*")  # -5, -1e3, -5,3,0, -5,-3.5,-1e2: values

COMMANDS = ("fmu", "simulate", "train", "eval", "export", "export-system", "view", "plot", "sweep", "robustness", "nmpc")


class OneLineParser(argparse.ArgumentParser):
    """argparse whose usage errors are one line naming the flag, exit status 2, prefixed with the
    command's own name (``berth simulate: error: ...``)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {one_line(message)}\n")

    def _is_command(self) -> bool:
        """A parser of its own flags only (``berth simulate``, ``berth fmu build``), no subcommands."""
        return not any(isinstance(a, argparse._SubParsersAction) for a in self._actions)

    def _parse_optional(self, arg_string: str) -> Any:
        """A negative number or a comma list of numbers that starts with one is a value, never a flag: argparse
        reads ``-5`` and ``-.5`` as numbers, but ``--start -5,3,0``'s pose as an unknown option."""
        if NEGATIVE_VALUE.fullmatch(arg_string):
            return None
        return super()._parse_optional(arg_string)

    def unknown_options(self, args: list[str]) -> list[str]:
        """The option strings of ``args`` (up to ``--``) that are none of this parser's flags nor an
        abbreviation of one, as argparse itself reads them."""
        unknown = []
        for arg in args:
            if arg == "--":
                break
            parsed = self._parse_optional(arg)  # None, (action, ...) or, from Python 3.12.7, [(action, ...), ...]
            entries = parsed if isinstance(parsed, list) else [parsed] if parsed is not None else []
            if entries and all(entry[0] is None for entry in entries):
                unknown.append(arg.split("=", 1)[0])
        return unknown

    def parse_known_args(self, args=None, namespace=None):  # type: ignore[override]
        # argparse checks the required flags before it reports unknown ones, and a subcommand leaves
        # those to the top parser ("berth: error: ..."): a mistyped --outt would read "required: --out"
        if args is not None and self._is_command():
            unknown = self.unknown_options(list(args))
            if unknown:
                import difflib

                known = [o for a in self._actions for o in a.option_strings]
                close = difflib.get_close_matches(unknown[0], known, n=1)
                self.error(f"unrecognized arguments: {' '.join(unknown)}" + (f" (did you mean {close[0]}?)" if close else ""))
        return super().parse_known_args(args, namespace)


def package_version() -> str:
    """The installed package's version (importlib.metadata), ``unknown`` when it is not installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("usv-berthing")
    except PackageNotFoundError:
        return "unknown"


def _name_commands(parser: argparse.ArgumentParser) -> None:
    """Each command's parser leaves its own name (``berth fmu build``) in the namespace for main's error lines."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                sub.set_defaults(command_name=sub.prog)
                _name_commands(sub)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="berth",
        description="usv-berthing: build the vessel FMU, simulate, train RLfD berthing controllers "
        "(SGAC, MP-DDPG, TD3), export them as FMUs, and watch them berth.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"rlfd.commands.{name.replace('-', '_')}_cmd").register(sub)
    _name_commands(parser)
    return parser


def flag(field: str) -> str:
    """The command-line flag of a setting or argument: ``batch_size`` -> ``--batch-size``."""
    return "--" + field.replace("_", "-")


def message(exc: UserError) -> str:
    """The one line of a user error, with the flag of its field where it has one."""
    if isinstance(exc, ConfigError):
        return f"{flag(exc.field)}: {exc.reason}"
    return f"{flag(exc.field)}: {exc}" if exc.field else str(exc)


# imports that Ctrl-C must not stop half way: torch's aborts the process (a KeyboardInterrupt inside pybind11,
# 'terminate called after throwing ... error_already_set'), goes on as if nothing happened, or fails later
# ('cannot load module more than once per process'); torch._dynamo's ends in torch's TorchExportError
HELD_IMPORTS = ("torch", "torch._dynamo")


class _HeldLoader(importlib.abc.Loader):
    """A module's own loader, its code run with :func:`interrupts_held`; the module keeps its own loader."""

    def __init__(self, loader: Any) -> None:
        self.loader = loader

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> Any:
        return self.loader.create_module(spec)

    def exec_module(self, module: Any) -> None:
        module.__loader__ = module.__spec__.loader = self.loader
        with interrupts_held():
            self.loader.exec_module(module)


class HeldImports(importlib.abc.MetaPathFinder):
    """Finds the modules of :data:`HELD_IMPORTS` as the other finders do and loads them with Ctrl-C held
    (:class:`_HeldLoader`): ``berth`` installs it (docs/reliability.md)."""

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> importlib.machinery.ModuleSpec | None:
        if name not in HELD_IMPORTS:
            return None
        for finder in sys.meta_path:
            spec = None if finder is self or not hasattr(finder, "find_spec") else finder.find_spec(name, path, target)
            if spec is not None and spec.loader is not None:
                spec.loader = _HeldLoader(spec.loader)
                return spec
        return None


INTERRUPT_AGAIN_AFTER = 0.01  # s: Ctrl-C that came in a finalizer is raised again this long after it


@contextlib.contextmanager
def _command_interrupts() -> Iterator[None]:
    """Ctrl-C while a command runs: the imports of :data:`HELD_IMPORTS` hold it (:class:`HeldImports`), and one
    that comes in a ``__del__`` or a finalizer the garbage collector runs (Python prints it, 'Exception ignored
    in ...' with a traceback, and the command went on as if nothing happened) is raised again in the main
    thread just after, from a timer thread (raised at once, it would land in the finalizer again)."""
    import _thread
    import threading

    previous = sys.unraisablehook

    def again(unraisable: Any) -> None:
        if unraisable.exc_type is None or not issubclass(unraisable.exc_type, KeyboardInterrupt):
            previous(unraisable)
            return
        timer = threading.Timer(INTERRUPT_AGAIN_AFTER, _thread.interrupt_main)
        timer.daemon = True
        timer.start()

    held = HeldImports()
    sys.meta_path.insert(0, held)
    sys.unraisablehook = again
    try:
        yield
    finally:
        sys.unraisablehook = previous
        with contextlib.suppress(ValueError):  # the command has replaced sys.meta_path
            sys.meta_path.remove(held)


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


def argument_problem(parser: argparse.ArgumentParser, args: argparse.Namespace) -> str | None:
    """``FLAG: why`` for the first flag (or positional argument) that is no path or value of ours: an
    empty string (``Path("")`` is the current folder: ``--out "$RUN"`` with RUN unset trained into it)
    or one holding NUL (no file name can; ``main([...])`` in-process can pass it)."""
    for action in _actions(parser, args):
        value = getattr(args, action.dest, None)
        values = value if isinstance(value, list) else [value]
        name = max(action.option_strings, key=len) if action.option_strings else str(action.metavar or action.dest)
        if "" in values:
            return f"{name}: is empty (give a path or a value)"
        if any(isinstance(v, str) and "\0" in v for v in values):
            return f"{name}: holds a NUL character (no path or value can)"
    return None


def _failed(command: str, text: str, status: int = 2) -> int:
    """Print ``command: error: text`` as one line on stderr (:func:`fmu.errors.note`); returns ``status``."""
    note(f"{command}: error: {text}")
    return status


def main(argv: list[str] | None = None) -> int:
    with standard_streams():  # closed or failing stdin, stdout, stderr; SIGTERM, SIGHUP (rlfd.stdio)
        problem = working_folder_problem()
        if problem is not None:  # before any command's import: torch's MKL aborts, fmpy calls os.getcwd()
            return _failed("berth", problem)
        return _main(argv)


def working_folder_problem() -> str | None:
    """Why ``berth`` cannot run in its working folder (None: it can): removed before it started, every relative
    path and several libraries' own look-ups fail, so one line asks for another (docs/reliability.md)."""
    try:
        os.getcwd()
    except FileNotFoundError:
        return "the current folder no longer exists: cd into one that does"
    return None


def _main(argv: list[str] | None) -> int:
    try:
        with interrupts_held():
            parser = build_parser()  # imports every command's module
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        return _interrupted("berth")
    problem = argument_problem(parser, args)
    if problem is not None:
        return _failed(f"berth {args.command}", problem)
    interrupt_on_signals()
    try:
        with _command_interrupts():
            status = int(args.handler(args) or 0)
            sys.stdout.flush()  # the result reaches stdout here, where its failure is reported, not at the exit
        return status
    except StdoutError as exc:  # the outputs are written; their path or result could not be printed
        return _failed(args.command_name, f"cannot write to stdout: {exc.strerror}", 1)
    except UserError as exc:
        return _failed(args.command_name, message(exc))
    except BrokenPipeError:  # the reader left (``berth sweep ... --status DIR | head``): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # so that the exit's flush stays quiet
        return 141  # 128 + SIGPIPE, what a shell reports for a command whose reader left
    except (KeyboardInterrupt, Exception) as exc:
        if interrupted(exc):
            return _interrupted(args.command_name)
        problem = system_problem(exc)
        if problem is None:
            raise
        return _failed(args.command_name, problem)


def _interrupted(name: str) -> int:
    note(f"{name}: interrupted")
    return 130  # 128 + SIGINT, as a shell reports a command Ctrl-C ended


def interrupted(exc: BaseException) -> bool:
    """Ctrl-C (or SIGTERM) is where ``exc`` comes from: a KeyboardInterrupt among its causes and contexts. A
    library may raise another exception while the interrupt passes through it (torch's ONNX exporter, whose
    ``except torch._dynamo.exc.UserError`` fails on the module whose import the interrupt stopped: an
    AttributeError, wrapped in its TorchExportError)."""
    pending, seen = [exc], set()
    while pending:
        current = pending.pop()
        if isinstance(current, KeyboardInterrupt):
            return True
        if id(current) not in seen:
            seen.add(id(current))
            pending += [e for e in (current.__cause__, current.__context__) if e is not None]
    return False


def system_problem(exc: Exception) -> str | None:
    """``FILE: why`` for an error that is the user's system, not a bug of ours (:data:`DISK_ERRORS`,
    Path.resolve()'s symbolic-link loop); None for any other."""
    if isinstance(exc, OSError) and exc.errno in DISK_ERRORS:
        return f"{exc.filename or 'a scratch file'}: {DISK_ERRORS[exc.errno]}"
    path = symlink_loop(exc) if isinstance(exc, RuntimeError) else None
    return None if path is None else f"{path}: {DISK_ERRORS[errno.ELOOP]}"


if __name__ == "__main__":
    sys.exit(main())
