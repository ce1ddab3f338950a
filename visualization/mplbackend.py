"""``$MPLBACKEND`` checked before matplotlib reads it (docs/reliability.md): matplotlib refuses a backend it
does not know with a ValueError when it is first imported, a traceback out of ``berth plot``; here it is one
UserError naming the variable. ``visualization/__init__.py`` runs the check when the package is imported.
"""

from __future__ import annotations

import os
import reprlib
import sys

from fmu.errors import UserError

LEGACY_BACKENDS = ("inline", "ipympl", "widget")  # matplotlib's own names for old matplotlib-inline and ipympl


def check_matplotlib_backend() -> None:
    """A UserError naming ``$MPLBACKEND`` when it is set to a backend matplotlib does not know (nothing when
    matplotlib is imported already: it took the value). A name its registry lists is taken without importing it."""
    value = os.environ.get("MPLBACKEND")
    if not value or "matplotlib" in sys.modules:
        return
    known = _known_backend(value)
    if known is None:  # matplotlib decides, by being imported
        try:
            import matplotlib  # noqa: F401
        except ValueError as exc:
            if "backend" not in str(exc):
                raise
            known = False
    if known is False:
        raise UserError(f"MPLBACKEND={reprlib.repr(value)}: not a matplotlib backend (unset it, or give one such as "
                        "Agg)")


def _known_backend(value: str) -> bool | None:
    """Whether matplotlib knows backend ``value``, as its registry tells (built in, ``module://...``, an entry
    point), read without importing matplotlib, which makes its config folder before it reads $MPLBACKEND (a
    refused command leaves nothing); None when only an import can tell."""
    import importlib.metadata
    import importlib.util
    from pathlib import Path

    if value.startswith("module://"):
        return True
    try:  # matplotlib.backends.registry imports nothing of matplotlib
        spec = importlib.util.find_spec("matplotlib")
        registry_spec = importlib.util.spec_from_file_location("_matplotlib_registry",
                                                               Path(spec.origin).parent / "backends" / "registry.py")
        registry = importlib.util.module_from_spec(registry_spec)
        registry_spec.loader.exec_module(registry)
        names = {*registry.BackendRegistry().list_builtin(),
                 *(entry.name.lower() for entry in importlib.metadata.entry_points(group="matplotlib.backend"))}
    except Exception:  # another matplotlib than the one this reads
        return None
    if value.lower() in names:
        return True
    return None if value.lower() in LEGACY_BACKENDS else False

