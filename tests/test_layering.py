"""The package layering (docs/architecture.md): import-linter's contracts in pyproject.toml, and the
imports the packages really make at run time.

- fmu (simulation) imports neither torch nor rlfd nor visualization;
- visualization imports neither torch nor rlfd;
- rlfd imports visualization only from its CLI commands (rlfd.commands), inside their handlers;
- the task core fmu.task imports only numpy, the standard library and other fmu modules;
- each package's subpackages, and each subpackage's modules, import only downwards along the data
  flow (the ``layers`` contracts; docs/architecture.md, "The layout");
- no module imports itself through others (no import circle).

import-linter reads the source (every import statement, those inside functions and under
``if TYPE_CHECKING:`` too); it does not see imports made by a string (importlib, gymnasium entry
points), and it cannot tell a lazy import from a top-level one. The subprocess tests below cover both:
they import the packages and look at sys.modules.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10 (pyproject: tomli>=2; python_version < "3.11")
    import tomli as tomllib

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).parent / "lint-imports"
PACKAGES = ("fmu", "rlfd", "visualization")
CONTRACTS = {
    "fmu": "fmu (simulation) imports neither torch nor rlfd nor visualization",
    "visualization": "visualization imports neither torch nor rlfd",
    "rlfd": "rlfd imports visualization only from its CLI commands",
    "task": "the task core fmu.task imports only numpy, the standard library and fmu",
}
# the layers contracts of pyproject.toml: (name, container, layers from the top, each "a | b" split)
LAYERS = [(c["name"], c["containers"][0], [[m.strip() for m in layer.split("|")] for layer in c["layers"]])
          for c in tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
          if c["type"] == "layers"]


def lint_imports(cwd: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` on the packages under ``cwd`` with the contracts of ``cwd``/pyproject.toml."""
    if not LINT_IMPORTS.is_file():
        pytest.fail(f"{LINT_IMPORTS} is missing: install the test extra (pip install -e '.[test]')")
    # lint-imports puts its working directory first on sys.path, so a scratch copy shadows the install
    return subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=cwd, capture_output=True, text=True, timeout=300)


def outcome(output: str, contract: str) -> str:
    """KEPT or BROKEN, as lint-imports' summary reports ``contract`` (it wraps long names)."""
    found = re.search(re.escape(contract) + r".*? (KEPT|BROKEN)\b", " ".join(output.split()))
    assert found, f"no contract {contract!r} in:\n{output}"
    return found.group(1)


def test_the_layering_contracts_are_kept() -> None:
    result = lint_imports(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    for contract in [*CONTRACTS.values(), *(name for name, _, _ in LAYERS)]:
        assert outcome(result.stdout, contract) == "KEPT", result.stdout
    assert f"Contracts: {len(CONTRACTS) + len(LAYERS)} kept, 0 broken." in result.stdout


def scratch_copy(folder: Path) -> Path:
    """The three packages' Python sources and pyproject.toml, to break on purpose."""
    for package in PACKAGES:
        shutil.copytree(ROOT / package, folder / package, ignore=lambda d, names: [n for n in names if n.endswith((".c", ".h", ".so", ".pyc"))])
    shutil.copy(ROOT / "pyproject.toml", folder / "pyproject.toml")
    return folder


def append(path: Path, code: str) -> None:
    path.write_text(path.read_text() + "\n\n" + code + "\n")


def test_a_stray_import_breaks_each_contract(tmp_path: Path) -> None:
    """The contracts are not vacuous: one stray import per rule, lazy (inside a function) where the
    rule allows nothing lazily either, and each contract reports it with the importing line."""
    src = scratch_copy(tmp_path)
    append(src / "fmu" / "task.py", "def _stray():\n    import torch  # lazy, still forbidden\n    return torch")
    append(src / "visualization" / "plots.py", "def _stray():\n    from rlfd import config\n    return config")
    append(src / "rlfd" / "training" / "trainer.py", "import visualization.plots")
    append(src / "fmu" / "vessel.py", "import pymunk")  # fmu may, fmu.task may not directly ...
    append(src / "fmu" / "task.py", "import pymunk")   # ... so only this one breaks the task contract
    result = lint_imports(src)
    out = result.stdout
    assert result.returncode == 1, out + result.stderr
    assert f"Contracts: {len(LAYERS)} kept, 4 broken." in out, out
    assert "fmu.task -> torch (l." in out, out
    assert "visualization.plots -> rlfd" in out, out
    assert "rlfd.training.trainer -> visualization.plots" in out, out
    assert "fmu.task -> pymunk" in out and "fmu.vessel -> pymunk" not in out, out


def module_file(src: Path, module: str) -> Path:
    path = src.joinpath(*module.split("."))
    return path / "__init__.py" if path.is_dir() else path.with_suffix(".py")


def test_an_upward_import_breaks_each_layers_contract(tmp_path: Path) -> None:
    """The layers contracts are not vacuous: in a scratch copy, the first module of each contract's
    bottom layer imports (lazily, inside a function) the first of its top layer, and each contract
    reports that import."""
    assert len(LAYERS) >= 2 + 10, "the fmu and rlfd layers, and the subpackages' own"
    src = scratch_copy(tmp_path)
    strays = {}
    for name, container, layers in LAYERS:
        low, high = f"{container}.{layers[-1][0]}", f"{container}.{layers[0][0]}"
        append(module_file(src, low), f"def _stray_{len(strays)}():\n    import {high}  # upwards\n    return {high}")
        strays[name] = f"{low} -> {high}"
    out = lint_imports(src).stdout
    for name, stray in strays.items():
        assert outcome(out, name) == "BROKEN", out
        assert stray in " ".join(out.split()), (stray, out)


def cycles(graph) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, over direct imports)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        for imported in sorted(graph.find_modules_directly_imported_by(module)):
            if imported not in index:
                visit(imported)
                low[module] = min(low[module], low[imported])
            elif imported in stack:
                low[module] = min(low[module], index[imported])
        if low[module] == index[module]:
            component = []
            while True:
                top = stack.pop()
                component.append(top)
                if top == module:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return found


def test_no_module_imports_itself_through_others() -> None:
    """No import circle in the three packages: grimp's graph has every import statement, at module
    level, inside functions (lazy) and under ``if TYPE_CHECKING:``, so all three count; a package's
    ``__init__`` counts as a module (it imports its children, which must not import it back)."""
    import grimp

    graph = grimp.build_graph(*PACKAGES, cache_dir=None)
    assert cycles(graph) == []


def test_the_cycle_finder_finds_a_circle(tmp_path: Path) -> None:
    """The check above is not vacuous: a lazy import back from the bottom of the task core closes a circle."""
    import grimp

    src = scratch_copy(tmp_path)
    append(src / "fmu" / "vessel.py", "def _stray():\n    import fmu.task\n    return fmu.task")
    code = ("import grimp, sys\n"
            f"sys.path.insert(0, {str(src)!r})\n"
            f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
            "from test_layering import cycles\n"
            "print(cycles(grimp.build_graph('fmu', cache_dir=None)))\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=src)
    assert result.returncode == 0, result.stderr
    assert "'fmu.task'" in result.stdout and "'fmu.vessel'" in result.stdout, result.stdout


def test_the_task_core_imports_only_numpy_the_standard_library_and_fmu() -> None:
    """An allowlist, where the task contract is a list of what is forbidden: grimp (import-linter's
    graph) lists every module fmu.task imports directly, lazily or not."""
    import grimp

    graph = grimp.build_graph("fmu", include_external_packages=True, cache_dir=None)
    imported = graph.find_modules_directly_imported_by("fmu.task")
    allowed = set(sys.stdlib_module_names) | {"numpy", "fmu"}
    assert {m for m in imported if m.split(".")[0] not in allowed} == set()


IMPORTS = {
    # package: (what to import, the third-party top-level modules then loaded that break the rule)
    "fmu": ("import fmu, pkgutil, importlib\n"
            "for m in pkgutil.walk_packages(fmu.__path__, 'fmu.'): importlib.import_module(m.name)",
            "loaded & {'torch', 'rlfd', 'visualization', 'gymnasium', 'meshcat', 'matplotlib'}"),
    "visualization": ("import visualization, pkgutil, importlib\n"
                      "for m in pkgutil.walk_packages(visualization.__path__, 'visualization.'): importlib.import_module(m.name)",
                      "loaded & {'torch', 'rlfd', 'gymnasium'}"),
    # the CLI imports every command module (by name, which import-linter cannot see); the handlers
    # import torch, meshcat and matplotlib only when they run
    "rlfd.cli": ("import rlfd, rlfd.cli\nrlfd.cli.build_parser()",
                 "loaded & {'torch', 'visualization', 'meshcat', 'matplotlib'}"),
    "fmu.task": ("import fmu.task", "loaded - {'numpy', 'fmu'}"),
}


@pytest.mark.parametrize("package", sorted(IMPORTS))
def test_importing_a_package_loads_no_forbidden_module(package: str) -> None:
    code, bad = IMPORTS[package]
    check = (f"{code}\nimport sys\n"
             "loaded = {k.split('.')[0] for k in sys.modules if not k.startswith('_')} - set(sys.stdlib_module_names)\n"
             f"bad = {bad}\nassert not bad, sorted(bad)\n")
    result = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 0, result.stderr
