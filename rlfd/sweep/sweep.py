"""Sweeps: a TOML file that names a grid of ``berth train`` runs, expanded, validated and inspected.

A sweep file (``examples/sweeps/results.toml``; format in docs/scaling.md) holds the grid every
variant starts from (``algos``, ``cases``, ``harbors``, ``seeds``, ``episodes``, ``backend``,
``preset``, ``[settings]``), optional ``[variants.NAME]`` tables that override any of those keys, and the
run-directory template ``run_dir``. Every cell of the grid is one :class:`Run`, trained into a normal
run directory (``rlfd.training.train.train``), so ``berth eval/export/view/plot`` read it unchanged.

This module imports neither torch nor Ray: loading and checking a sweep, and ``--status``, are cheap.
Running one is :mod:`rlfd.sweep.sweep_run`; the results page is :mod:`rlfd.sweep.sweep_report`.

Every mistake in the file is one :class:`fmu.errors.UserError` naming the file and the key
(``results.toml: variants.long.settings.horizon: is a setting of sgac, mpddpg, mpddpg-smbc, not of td3``).
"""

from __future__ import annotations

import os
import re
import string
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path, PurePosixPath
from typing import Any

from fmu.errors import UserError
from fmu.files import read_text
from fmu.names import name_problem

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the backport (pyproject: tomli>=2; python_version < "3.11")
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["DEFAULT_RUN_DIR", "NAMES", "Run", "Sweep", "load_sweep", "parse_override", "parse_sweep", "STATE_DIR"]

NAMES = {"td3": "TD3", "mpddpg": "MP-DDPG (plain)", "mpddpg-smbc": "MP-DDPG (SM & BC)", "sgac": "SGAC"}
DEFAULT_RUN_DIR = "{variant}/{algo}-case{case}-seed{seed}"
DEFAULT_RUN_DIR_HARBORS = "{variant}/{harbor}/{algo}-case{case}-seed{seed}"  # when the sweep names several harbours
PLACEHOLDERS = ("variant", "algo", "case", "seed", "episodes", "harbor", "backend")
LABEL_PLACEHOLDERS = ("learner", "algo", "variant")
GRID_KEYS = ("algos", "cases", "harbors", "seeds", "episodes", "backend", "preset", "settings")
TOP_KEYS = ("title", "run_dir") + GRID_KEYS + ("variants",)
VARIANT_KEYS = ("label",) + GRID_KEYS
RUN_FIELDS = ("algo", "case", "harbor", "episodes", "seed", "backend")  # config fields the grid sets itself
STATE_DIR = ".sweep"  # inside the sweep's output folder: the sweep lock, failure records, run logs
MAX_RUNS = 100_000
MAX_RUN_DIR_BYTES = 1000  # a run directory below --out; each of its names at most fmu.names.MAX_NAME_BYTES
MAX_SWEEP_BYTES = 1024 * 1024  # a sweep file (a big grid is a few kB)
MAX_KEY_PARTS = 32  # of a dotted key (the deepest a sweep has is variants.NAME.settings.FIELD): tomllib's time
# and memory grow with the square of a key's parts, and 100,000 of them in one key exhaust the memory
_STRING_OR_COMMENT = re.compile(r'''"""(?:[^"\\]|\\[\s\S]|"{1,2}(?!"))*(?:"{3,5})?|\'\'\'(?:[^']|'{1,2}(?!'))*(?:'{3,5})?'''
                                r'''|"(?:[^"\\\n]|\\.)*"?|'[^'\n]*'?|#[^\n]*''')  # TOML's, each to its end (or the line's)
_DOTTED_KEY = re.compile(r"[A-Za-z0-9_-]+(?:[ \t]*\.[ \t]*[A-Za-z0-9_-]+)*")  # bare parts, a string already one part


@dataclass(frozen=True)
class Run:
    """One cell of the grid: one ``berth train`` run into ``OUT/run_dir``."""

    variant: str
    label: str  # the row of the results page
    algo: str
    case: int
    harbor: str | None  # absolute harbour file; None: the paper harbour
    harbor_name: str
    seed: int
    episodes: int
    backend: str
    settings: dict[str, Any] = field(default_factory=dict)  # this learner's settings (others' dropped)
    run_dir: str = ""  # relative POSIX path below the sweep's output folder

    def config(self):
        from rlfd.config import make_config

        return make_config(self.algo, case=self.case, harbor=self.harbor, episodes=self.episodes, seed=self.seed,
                           backend=self.backend, **self.settings)

    def command(self, out: str | os.PathLike | None = None) -> list[str]:
        """The equivalent ``berth train`` command line (documentation and provenance)."""
        target = str(Path(out) / self.run_dir) if out is not None else self.run_dir
        cmd = ["berth", "train", "--algo", self.algo, "--case", str(self.case), "--episodes", str(self.episodes),
               "--seed", str(self.seed), "--out", target, "--backend", self.backend]
        if self.harbor is not None:
            cmd += ["--harbor", self.harbor]
        for name, value in self.settings.items():
            flag = "--" + name.replace("_", "-")
            if isinstance(value, bool):
                cmd.append(flag if value else "--no-" + name.replace("_", "-"))
            elif isinstance(value, (list, tuple)):  # actor_hidden [256, 256]: --actor-hidden 256,256
                cmd += [flag, ",".join(map(str, value))]
            else:
                cmd += [flag, str(value)]
        return cmd

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Run:
        return cls(**{f.name: data[f.name] for f in fields(cls)})


@dataclass(frozen=True)
class Sweep:
    source: str  # the file's name, for messages
    title: str
    runs: tuple[Run, ...]
    text: str = ""  # the file as read (kept beside the results)

    @property
    def cases(self) -> list[int]:
        return sorted({r.case for r in self.runs})

    def only(self, variants: list[str]) -> Sweep:
        """The sweep with the runs of ``variants`` alone (``berth sweep --variant``); an unknown name is one line."""
        if not variants:
            return self
        names = list(dict.fromkeys(r.variant for r in self.runs))
        unknown = [v for v in variants if v not in names]
        if unknown:
            raise UserError(f"{unknown[0]}: not a variant of {self.source} (it has {', '.join(names)})", field="variant")
        return replace(self, runs=tuple(r for r in self.runs if r.variant in variants))


# ---- reading and checking a sweep file -----------------------------------------------------------

class _Checker:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, reason: str) -> UserError:
        return UserError(f"{self.source}: {key}: {reason}")

    def table(self, value: Any, key: str, allowed: tuple[str, ...]) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(key, f"must be a table, got {_show(value)}")
        for name in value:
            if name not in allowed:
                where = f"{key}.{name}" if key else name
                raise self.fail(where, f"unknown key (expected one of {', '.join(allowed)})")
        return value

    def int_list(self, value: Any, key: str, what: str, ranged: bool = False) -> list[int]:
        if ranged and isinstance(value, dict):
            spec = self.table(value, key, ("start", "stop", "step"))
            if "stop" not in spec:
                raise self.fail(key, "a range needs stop (and optionally start, step): {start = 0, stop = 10}")
            bounds = {k: spec.get(k, d) for k, d in (("start", 0), ("stop", None), ("step", 1))}
            for k, v in bounds.items():
                if not _is_int(v):
                    raise self.fail(f"{key}.{k}", f"must be an integer, got {_show(v)}")
            if bounds["step"] < 1:
                raise self.fail(f"{key}.step", "must be >= 1")
            if (bounds["stop"] - bounds["start"]) // bounds["step"] > MAX_RUNS:
                raise self.fail(key, f"more than {MAX_RUNS:,} {what}")
            value = list(range(bounds["start"], bounds["stop"], bounds["step"]))
        elif not isinstance(value, list):
            raise self.fail(key, f"must be a list of {what}{' or a range {start = 0, stop = 10}' if ranged else ''}, "
                                 f"got {_show(value)}")
        for i, item in enumerate(value):
            if not _is_int(item):
                raise self.fail(f"{key}[{i}]", f"must be an integer, got {_show(item)}")
        return self.nonempty_unique(value, key, what)

    def str_list(self, value: Any, key: str, what: str) -> list[str]:
        if not isinstance(value, list):
            raise self.fail(key, f"must be a list of {what}, got {_show(value)}")
        for i, item in enumerate(value):
            if not isinstance(item, str) or not item:
                raise self.fail(f"{key}[{i}]", f"must be a non-empty string, got {_show(item)}")
        return self.nonempty_unique(value, key, what)

    def nonempty_unique(self, value: list[Any], key: str, what: str) -> list[Any]:
        if not value:
            raise self.fail(key, f"is empty: the grid needs at least one of the {what}")
        seen = set()
        for item in value:
            if item in seen:
                raise self.fail(key, f"names {_show(item)} twice")
            seen.add(item)
        return value


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _template_fields(template: str, allowed: tuple[str, ...], check: _Checker, key: str) -> None:
    """Every placeholder known, and no format spec that could fill in more than :data:`MAX_RUN_DIR_BYTES`
    (``{seed:01000000000d}`` is a gigabyte) or hold a placeholder of its own."""
    try:
        parsed = list(string.Formatter().parse(template))
    except ValueError as exc:
        raise check.fail(key, f"is not a valid template ({exc})") from None
    for _, name, spec, _ in parsed:
        if name is None:
            continue
        if name not in allowed:
            raise check.fail(key, f"unknown placeholder {{{name}}} (use {', '.join('{' + a + '}' for a in allowed)})")
        if spec and ("{" in spec or any(int(n) > MAX_RUN_DIR_BYTES for n in re.findall(r"\d+", spec))):
            raise check.fail(key, f"the format {{{name}:{spec[:20]}}} is too wide (at most {MAX_RUN_DIR_BYTES} characters, "
                                  "no placeholder inside a format)")


def _relative_run_dir(text: str, check: _Checker) -> str:
    """``text`` if it is a relative run directory: names (fmu.names.name_problem) joined by ``/``, at
    most :data:`MAX_RUN_DIR_BYTES` bytes, not in the sweep's own folder."""
    path = PurePosixPath(text)
    if not text or path.is_absolute() or "\\" in text or any(part in ("", ".", "..") for part in text.split("/")):
        raise check.fail("run_dir", f"gives {text[:60]!r}: a run directory must be a relative path without '.' or '..' parts")
    for part in text.split("/"):
        problem = name_problem(part)
        if problem:
            raise check.fail("run_dir", f"gives {text[:60]!r}: {problem}")
    if len(text.encode("utf-8")) > MAX_RUN_DIR_BYTES:
        raise check.fail("run_dir", f"gives {text[:40]!r}...: more than {MAX_RUN_DIR_BYTES} bytes")
    if path.parts[0] == STATE_DIR:
        raise check.fail("run_dir", f"gives {text!r}: {STATE_DIR}/ is the sweep's own folder")
    return str(path)


def _long_key_line(text: str) -> int | None:
    """The line of the first dotted key of TOML ``text`` with more than :data:`MAX_KEY_PARTS` parts, or
    None; read before tomllib (strings are one part, comments nothing), in time linear in the text."""
    plain = _STRING_OR_COMMENT.sub(lambda m: "" if m.group().startswith("#") else "s" + "\n" * m.group().count("\n"), text)
    for key in _DOTTED_KEY.finditer(plain):
        if key.group().count(".") >= MAX_KEY_PARTS:
            return plain.count("\n", 0, key.start()) + 1
    return None


def parse_sweep(text: str, source: str = "sweep", base: str | os.PathLike = ".",
                overrides: dict[str, Any] | None = None) -> Sweep:
    """Check and expand a sweep from its TOML ``text``; harbour files are relative to ``base``.

    ``overrides`` maps dotted keys of the file to values that replace them before checking
    (``{"episodes": 5, "seeds": [0], "settings.warmup_steps": 50, "variants.long.episodes": 8}``):
    a reduced copy of a sweep without a second file (the CI copy of the results sweep)."""
    from rlfd.config import ALGOS, ALL_FIELDS, BACKENDS, CONFIGS, PRESETS, ConfigError, preset_settings

    check = _Checker(source)
    line = _long_key_line(text)
    if line is not None:
        raise UserError(f"{source}: line {line}: a dotted key of more than {MAX_KEY_PARTS} parts (not a sweep file)")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{source}: not a valid TOML file ({exc})") from None
    except RecursionError:  # tomllib parses arrays and inline tables recursively
        raise UserError(f"{source}: not a valid TOML file (nested too deeply)") from None
    for key, value in (overrides or {}).items():
        _set_dotted(doc, key, value, check)
    check.table(doc, "", TOP_KEYS)
    title = doc.get("title", "Sweep results")
    if not isinstance(title, str):
        raise check.fail("title", f"must be a string, got {_show(title)}")
    variants = doc.get("variants", {"default": {}})
    check.table(variants, "variants", tuple(variants) if isinstance(variants, dict) else ())
    if not variants:
        raise check.fail("variants", "is empty: give at least one [variants.NAME] table, or none at all")
    for name in variants:
        if not name or not all(c.isalnum() or c in "._+-" for c in name) or name[0] in ".-":
            raise check.fail(f"variants.{name}", "a variant's name must be letters, digits and . _ + - "
                                                 "(it becomes part of a path); say more in its label")
    top_settings = check.table(doc.get("settings", {}), "settings", tuple(doc.get("settings", {}))
                               if isinstance(doc.get("settings", {}), dict) else ())
    base = Path(base)
    harbors_cache: dict[str, Any] = {}

    def grid_value(variant: dict[str, Any], vkey: str, key: str, default: Any = None) -> tuple[Any, str]:
        if key in variant:
            return variant[key], f"{vkey}.{key}"
        if key in doc:
            return doc[key], key
        if default is None:
            raise check.fail(f"{vkey}.{key}", f"is missing (give {key} at the top of the file or in the variant)")
        return default, key

    def check_setting(name: str, key: str) -> None:
        if name in RUN_FIELDS:
            grid_key = {"algo": "algos", "case": "cases", "harbor": "harbors", "seed": "seeds"}.get(name, name)
            raise check.fail(key, f"is a key of the grid, not a setting (write {grid_key} = ... beside settings)")
        if name not in ALL_FIELDS:
            raise check.fail(key, f"is not a setting of any learner ({', '.join(ALGOS)})")

    def owners(name: str) -> list[str]:
        return [a for a, c in CONFIGS.items() if name in {f.name for f in fields(c)}]

    for name in top_settings:
        check_setting(name, f"settings.{name}")

    runs: list[Run] = []
    all_algos: set[str] = set()
    harbor_names: set[str] = set()
    for vname, variant in variants.items():
        vkey = f"variants.{vname}"
        check.table(variant, vkey, VARIANT_KEYS)
        algos_v, akey = grid_value(variant, vkey, "algos")
        algos = check.str_list(algos_v, akey, "learners")
        for i, algo in enumerate(algos):
            if algo not in ALGOS:
                raise check.fail(f"{akey}[{i}]", f"must be one of {', '.join(ALGOS)}, got {algo!r}")
        all_algos.update(algos)
        cases_v, ckey = grid_value(variant, vkey, "cases")
        cases = check.int_list(cases_v, ckey, "cases")
        seeds_v, skey = grid_value(variant, vkey, "seeds")
        seeds = check.int_list(seeds_v, skey, "seeds", ranged=True)
        episodes, ekey = grid_value(variant, vkey, "episodes")
        if not _is_int(episodes) or episodes < 1:
            raise check.fail(ekey, f"must be an integer >= 1, got {_show(episodes)}")
        backend, bkey = grid_value(variant, vkey, "backend", "fmu")
        if backend not in BACKENDS:
            raise check.fail(bkey, f"must be one of {', '.join(BACKENDS)}, got {_show(backend)}")
        preset, pkey = grid_value(variant, vkey, "preset", "")
        if not isinstance(preset, str) or (preset and preset not in PRESETS):
            raise check.fail(pkey, f"must be one of {', '.join(PRESETS)} (or \"\", none), got {_show(preset)}")
        harbors_v, hkey = grid_value(variant, vkey, "harbors", ["paper"])
        harbors = check.str_list(harbors_v, hkey, "harbours")
        label, lkey = variant.get("label", None), f"{vkey}.label"
        if label is None:
            label = "{learner}" if len(variants) == 1 else "{learner}, {variant}"
        if not isinstance(label, str) or not label:
            raise check.fail(lkey, f"must be a non-empty string, got {_show(label)}")
        _template_fields(label, LABEL_PLACEHOLDERS, check, lkey)
        own = check.table(variant.get("settings", {}), f"{vkey}.settings",
                          tuple(variant.get("settings", {})) if isinstance(variant.get("settings", {}), dict) else ())
        for name in own:
            check_setting(name, f"{vkey}.settings.{name}")
            if not set(owners(name)) & set(algos):
                raise check.fail(f"{vkey}.settings.{name}", f"is a setting of {', '.join(owners(name))}, "
                                                            f"not of {', '.join(algos)} (the learners of this variant)")
        merged = {**{k: (v, f"settings.{k}") for k, v in top_settings.items()},
                  **{k: (v, f"{vkey}.settings.{k}") for k, v in own.items()}}
        resolved = []
        for i, name in enumerate(harbors):
            if name == "paper":
                resolved.append((None, "paper"))
                continue
            from fmu.harbor.harbor import harbor_path, load_harbor

            try:  # a file relative to the sweep file, else a shipped harbour's name
                path = harbor_path(name, base).resolve()
            except UserError:
                raise check.fail(f"{hkey}[{i}]", f"{name}: no such harbour file (paths are relative to the sweep file), "
                                                 "nor a shipped harbour") from None
            if str(path) not in harbors_cache:
                if not path.is_file():
                    raise check.fail(f"{hkey}[{i}]", f"{name}: no such harbour file (paths are relative to the sweep file)")
                try:
                    harbors_cache[str(path)] = load_harbor(path)
                except UserError as exc:
                    raise check.fail(f"{hkey}[{i}]", str(exc)) from None
            resolved.append((str(path), path.stem))
        for path, hname in resolved:
            harbor_names.add(hname)
            starts = harbors_cache[path].starts if path else None
            for j, case in enumerate(cases):
                if starts is not None and case not in starts:
                    raise check.fail(f"{ckey}[{j}]", f"case {case} is not a start of harbour {hname} "
                                                     f"(it has {', '.join(map(str, sorted(starts)))})")
                if starts is None and case not in (1, 2, 3):
                    raise check.fail(f"{ckey}[{j}]", f"case {case} is not a start of the paper harbour (it has 1, 2, 3)")
        for algo in algos:
            mine = {f.name for f in fields(CONFIGS[algo])}
            named = preset_settings(algo, preset) if preset else {}  # under the file's own settings
            settings = {**named, **{k: v for k, (v, _) in merged.items() if k in mine}}
            for case in cases:
                for path, hname in resolved:
                    for seed in seeds:
                        run = Run(variant=vname, label="", algo=algo, case=case, harbor=path, harbor_name=hname,
                                  seed=seed, episodes=episodes, backend=backend, settings=settings)
                        try:
                            run.config()
                        except ConfigError as exc:
                            where = (merged[exc.field][1] if exc.field in merged else pkey if exc.field in named
                                     else {"seed": skey, "episodes": ekey}.get(exc.field, exc.field))
                            raise check.fail(where, exc.reason) from None
                        runs.append(run)
                        if len(runs) > MAX_RUNS:
                            raise check.fail("variants", f"the grid has more than {MAX_RUNS:,} runs")
        try:
            labels = {a: label.format(learner=NAMES[a], algo=a, variant=vname) for a in algos}
        except (ValueError, TypeError) as exc:  # a conversion or format spec of another type: {learner!x}, {learner:d}
            raise check.fail(lkey, f"cannot be filled in ({exc})") from None
        runs = [r if r.variant != vname else replace(r, label=labels[r.algo]) for r in runs]
    for name in top_settings:
        if not set(owners(name)) & all_algos:
            raise check.fail(f"settings.{name}", f"is a setting of {', '.join(owners(name))}, not of any learner "
                                                 f"of this sweep ({', '.join(sorted(all_algos))})")
    template = doc.get("run_dir", DEFAULT_RUN_DIR_HARBORS if len(harbor_names) > 1 else DEFAULT_RUN_DIR)
    if not isinstance(template, str):
        raise check.fail("run_dir", f"must be a string, got {_show(template)}")
    _template_fields(template, PLACEHOLDERS, check, "run_dir")
    placed: dict[str, Run] = {}
    final = []
    for run in runs:
        try:
            where = template.format(variant=run.variant, algo=run.algo, case=run.case, seed=run.seed,
                                   episodes=run.episodes, harbor=run.harbor_name, backend=run.backend)
        except (ValueError, TypeError) as exc:
            raise check.fail("run_dir", f"cannot be filled in ({exc})") from None
        run = replace(run, run_dir=_relative_run_dir(where, check))
        if run.run_dir in placed:
            other = placed[run.run_dir]
            raise check.fail("run_dir", f"gives {run.run_dir!r} to two runs ({_describe(other)} and {_describe(run)}): "
                                        "add a placeholder that tells them apart")
        placed[run.run_dir] = run
        final.append(run)
    for a in placed:  # one run directory inside another would mix their files
        parent = str(PurePosixPath(a).parent)
        while parent not in (".", ""):
            if parent in placed:
                raise check.fail("run_dir", f"puts run {a!r} inside run {parent!r}")
            parent = str(PurePosixPath(parent).parent)
    return Sweep(source=source, title=title, runs=tuple(final), text=text)


def _describe(run: Run) -> str:
    harbor = f", harbour {run.harbor_name}" if run.harbor else ""
    return f"variant {run.variant}, {run.algo}, case {run.case}{harbor}, seed {run.seed}"


def _set_dotted(doc: dict[str, Any], key: str, value: Any, check: _Checker) -> None:
    parts = key.split(".")
    if not all(parts):
        raise UserError(f"{key}: not a key of the sweep file (write a.b.c)", field="set")
    node = doc
    for i, part in enumerate(parts[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise UserError(f"{key}: {'.'.join(parts[:i + 1])} is not a table", field="set")
        node = child
    node[parts[-1]] = value


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with a TOML value (``episodes=5``, ``seeds=[0, 1]``, ``settings.model="known"``);
    a bare word that is not TOML is taken as a string."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise UserError(f"{text!r}: expected KEY=VALUE, e.g. episodes=5 or settings.warmup_steps=50", field="set")
    if _long_key_line(value) is not None:
        raise UserError(f"{key}: the value holds a dotted key of more than {MAX_KEY_PARTS} parts", field="set")
    try:
        return key, tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value.strip()
    except RecursionError:
        raise UserError(f"{key}: the value is nested too deeply", field="set") from None


def load_sweep(path: str | os.PathLike, overrides: dict[str, Any] | None = None) -> Sweep:
    """Read, check and expand the sweep file ``path`` (see :func:`parse_sweep`)."""
    path = Path(path)
    text = read_text(path, "sweep file", max_bytes=MAX_SWEEP_BYTES)
    return parse_sweep(text, source=path.name, base=path.resolve().parent, overrides=overrides)


# ---- the state of a sweep's runs -----------------------------------------------------------------
