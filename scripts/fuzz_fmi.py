"""Fuzz the C FMUs of usv-berthing (the vessel, the exported policy controller and the harbor environment)
under sanitizers, through both faces of the wrapper: FMI 2.0 (fuzz_driver.c) and FMI 3.0 (fuzz3_driver.c).

The FMI promise under test: whatever a caller does that an FMU can detect, every fmi2 function
returns a status code and never crashes. ``fmu/c/fuzz/fuzz_driver.c`` is compiled together with the
FMU's own C sources (the ``sources/`` folder of the built ``.fmu``: fmi2_wrapper.c, cosim_core.c, model.c
and the generated variables.c) into one executable with AddressSanitizer and UndefinedBehaviorSanitizer
(``-fsanitize=address,undefined -fno-sanitize-recover=undefined -g -O1``, plus float-cast-overflow), so
no sanitizer runtime is preloaded into Python. The driver runs seeded random call sequences (see its
header for what is in scope); any sanitizer report (AddressSanitizer, UndefinedBehaviorSanitizer, LeakSanitizer), crash,
hang or failed FMI contract check is counted, its sequence printed with a replay command, and the
run goes on with the next sequence. The driver's regression cases (one per bug the fuzzer found)
run first.

The FMI 3.0 face (``--fmi-version 3``, or ``all``, the default) is fuzzed the same way: the FMU is
built with ``fmi_version=3``, its sources (fmi3_wrapper.c, the same cosim_core.c and model.c, variables.c)
compiled with ``-DFMI_VERSION=3`` and ``fmu/c/fuzz/fuzz3_driver.c``; its reports are named ``vessel-fmi3`` and
``controller-fmi3``. The two drivers share one body, ``fmu/c/fuzz/fuzz_core.h``, and hold only the calls
of their own face. With ``USV_BERTHING_WERROR=1`` (as in the tests) a compiler warning fails the build.

A second mode checks the normal (unsanitized) FMU binary through ctypes: N instantiate/free cycles
(initialize, step, FMU states, serialization, an error, reset) and the growth of this process's RSS
(``scripts/fmi_cycles.py``).

    # the long form: 100,000 sequences per FMU and face, then 10,000 instantiate/free cycles per FMU
    python scripts/fuzz_fmi.py --sequences 100000 --fmu all --fmi-version all --seed 1
    # one FMU, two processes, the controller exported from a tiny random actor (no torch needed)
    python scripts/fuzz_fmi.py --fmu controller --controller-run random --jobs 2
    # replay one sequence with every call and message (the command is printed with each report)
    BUILD/fuzz_vessel --seed 1 --first 1234 --count 1 --trace

Exit status 0 only if there were no reports, no crashes, all regression cases passed and the RSS
growth stayed under the limit. ``tests/test_fuzz_fmi.py`` runs a short form of the same.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from fmu.files import scratch_folder  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # its second check, beside it
from fmi_cycles import RSS_LIMIT_KIB, instantiate_free_cycles, instantiate_free_cycles3  # noqa: E402

DRIVER = ROOT / "fmu" / "c" / "fuzz" / "fuzz_driver.c"
DRIVER3 = ROOT / "fmu" / "c" / "fuzz" / "fuzz3_driver.c"
# FMI version -> (driver, preprocessor definitions of the sources, suffix of the report names)
FACES = {2: (DRIVER, (), ""), 3: (DRIVER3, ("-DFMI_VERSION=3",), "-fmi3")}
PRETRAINED_RUN = ROOT / "examples" / "pretrained" / "sgac-case1"
FMUS = ("vessel", "controller", "environment")
SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=undefined", "-g", "-O1",
            # also out-of-range double -> integer conversions (undefined in C, not in gcc's "undefined" group)
            "-fsanitize=float-cast-overflow", "-fno-sanitize-recover=float-cast-overflow")
CFLAGS = ("-std=c99", "-ffp-contract=off", "-Wall", "-Wextra")
ASAN_OPTIONS = ":".join((
    "detect_leaks=1", "halt_on_error=1", "abort_on_error=0", "allocator_may_return_null=1",
    "detect_stack_use_after_return=1", "strict_string_checks=1", "check_initialization_order=1",
    "malloc_fill_byte=190", "handle_abort=0",
))
UBSAN_OPTIONS = "print_stacktrace=1:halt_on_error=1"
SANITIZER_BANNERS = ("ERROR: AddressSanitizer", "ERROR: LeakSanitizer", "runtime error:", "UndefinedBehaviorSanitizer")
CRASH_BANNER = re.compile(r"AddressSanitizer: (SEGV|BUS|FPE|ILL|ABRT|stack-overflow)")
CHUNK = 10_000  # sequences per driver process (a process that dies is restarted after its sequence)


# ---------------------------------------------------------------- building


def compiler() -> str:
    from fmu.fmi.compiler import find_compiler

    return find_compiler()


def sanitizer_support(cc: str | None = None) -> str | None:
    """None if ``cc`` builds and runs a program with the sanitizers, else the reason it does not."""
    try:
        cc = cc or compiler()
    except Exception as exc:  # UserError: no compiler
        return str(exc)
    with scratch_folder(prefix="fuzz-probe-") as scratch:
        source, program = Path(scratch) / "probe.c", Path(scratch) / "probe"
        source.write_text("#include <stdlib.h>\nint main(void) { char *p = malloc(4); p[0] = 0; free(p); return 0; }\n")
        built = subprocess.run([cc, *SANITIZE, str(source), "-o", str(program)], capture_output=True, text=True)
        if built.returncode != 0:
            return f"{cc} cannot build with {' '.join(SANITIZE)}: {built.stderr.strip()[:300]}"
        ran = subprocess.run([str(program)], capture_output=True, text=True, env=sanitizer_env())
        if ran.returncode != 0:
            return f"a program built with {' '.join(SANITIZE)} does not run here: {ran.stderr.strip()[:300]}"
    return None


def sanitizer_env() -> dict[str, str]:
    return {**os.environ, "ASAN_OPTIONS": ASAN_OPTIONS, "UBSAN_OPTIONS": UBSAN_OPTIONS, "LSAN_OPTIONS": "exitcode=23"}


def random_policy(seed: int = 0, hidden: tuple[int, ...] = (16,), inputs: int | None = None):
    """A tiny randomly initialised actor (9 or ``inputs`` -> hidden -> 2, ReLU then tanh) as rlfd.export.export.PolicyWeights."""
    import numpy as np

    from rlfd.export.policy import PolicyWeights
    from rlfd.task import ACT_DIM, OBS_DIM

    rng = np.random.default_rng(seed)
    sizes = (OBS_DIM if inputs is None else inputs, *hidden, ACT_DIM)
    weights = tuple(rng.normal(0.0, 0.5, (o, i)).astype(np.float32) for i, o in zip(sizes[:-1], sizes[1:]))
    biases = tuple(rng.normal(0.0, 0.1, (o,)).astype(np.float32) for o in sizes[1:])
    return PolicyWeights(weights, biases, ("relu",) * len(hidden) + ("tanh",))


def build_fmu(kind: str, work: Path, controller_run: str | Path = PRETRAINED_RUN, fmi_version: int = 2) -> Path:
    """The normal ``.fmu`` of ``kind`` built from the current sources (no cache) into ``work``, with the
    FMI 2.0 or 3.0 face (``fmi_version``).

    The controller is exported from ``controller_run`` (a run directory, as ``berth export`` does) or,
    for ``"random"``, from a tiny random actor."""
    work.mkdir(parents=True, exist_ok=True)
    if kind == "vessel":
        from fmu.fmi.models import build_vessel_fmu

        return build_vessel_fmu(work, use_cache=False, fmi_version=fmi_version)
    if kind == "environment":  # with a small current field: its code is the uniform one's plus the field's
        from fmu.environment.environment import CurrentField
        from fmu.environment.model import build_environment_fmu

        field = CurrentField(0.0, 0.0, 5.0, 3.0, ((0.0, 0.01, 0.02), (0.01, 0.0, -0.01)), ((0.0, 0.0, 0.0), (0.02, 0.01, 0.0)))
        return build_environment_fmu(work, use_cache=False, fmi_version=fmi_version, current_field=field)
    if kind != "controller":
        raise ValueError(kind)
    from rlfd.export.export import actor_to_fmu, export_fmu
    from rlfd.task import BerthTask

    out = work / "controller.fmu"
    if str(controller_run) == "random":  # the plain controller's code plus governor.h, estimate.h and the drift entries
        from fmu.limits import GOVERNOR_MARGIN, OperatingLimits

        task = BerthTask(observe_drift=True)
        return actor_to_fmu(random_policy(inputs=task.obs_dim), task, out, {"algorithm": "random"}, fmi_version=fmi_version,
                            governor=GOVERNOR_MARGIN * OperatingLimits().yaw_rate, governor_estimate=True)
    return export_fmu(controller_run, out, fmi_version=fmi_version)


def extract_sources(fmu_path: Path, target: Path) -> Path:
    """The ``sources/`` folder of the FMU (every C file and header it was compiled from)."""
    target.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu_path) as archive:
        for name in archive.namelist():
            if name.startswith("sources/") and not name.endswith("/"):
                (target / Path(name).name).write_bytes(archive.read(name))
    return target


def build_fuzzer(sources: Path, out: Path, cc: str | None = None, driver: Path = DRIVER, fmi_version: int | None = None) -> Path:
    """Compile the fuzz driver with the FMU's C sources and the sanitizers into the executable ``out``;
    ``fmi_version`` 3 takes the FMI 3.0 driver and definitions (None: from the sources' wrapper)."""
    from fmu.fmi.build import _fmi_header_dir
    from fmu.fmi.compiler import werror_flags

    cc = cc or compiler()
    if fmi_version is None:
        fmi_version = 3 if (sources / "fmi3_wrapper.c").exists() else 2
    defines: tuple[str, ...] = ()
    if fmi_version == 3:
        driver, defines = (DRIVER3 if driver == DRIVER else driver), FACES[3][1]
    c_files = sorted(str(p) for p in sources.glob("*.c"))
    command = [cc, *SANITIZE, *CFLAGS, *werror_flags(), *defines, "-I", str(sources), "-I", str(_fmi_header_dir()), "-o", str(out),
               *c_files, str(driver), "-lm"]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"building the fuzzer failed: {shlex.join(command)}\n{result.stderr[-3000:]}")
    return out


# ---------------------------------------------------------------- running


@dataclass
class Report:
    kind: str  # "sanitizer" | "crash" | "contract" | "driver"
    sequence: int | None
    summary: str
    excerpt: str
    replay: str


@dataclass
class FuzzResult:
    name: str
    seed: int
    sequences: int = 0
    calls: int = 0
    reports: list[Report] = field(default_factory=list)
    seconds: float = 0.0

    def count(self, kind: str) -> int:
        return sum(r.kind == kind for r in self.reports)

    def line(self) -> str:
        return (f"{self.name}: {self.sequences} sequences, {self.calls} calls, {self.count('sanitizer')} sanitizer reports, "
                f"{self.count('crash')} crashes, {self.count('contract')} contract violations"
                + (f", {self.count('driver')} driver failures" if self.count("driver") else "")
                + f" (seed {self.seed}, {self.seconds:.1f} s)")


def classify(returncode: int, stderr: str) -> tuple[str, str]:
    """(kind, one-line summary) of a driver process that did not finish."""
    if "FUZZ-CHECK-FAILED" in stderr:
        line = next(l for l in stderr.splitlines() if "FUZZ-CHECK-FAILED" in l)
        return "contract", line.split(": ", 1)[-1]
    crash = CRASH_BANNER.search(stderr)
    if crash:
        return "crash", next((l for l in stderr.splitlines() if "SUMMARY:" in l), crash.group(0))
    if any(b in stderr for b in SANITIZER_BANNERS):
        summary = next((l for l in stderr.splitlines() if "SUMMARY:" in l or "runtime error:" in l), "sanitizer report")
        return "sanitizer", summary.strip()
    if "signal=" in stderr or returncode < 0:
        line = next((l for l in stderr.splitlines() if "FUZZ-DIED" in l), f"killed by signal {-returncode}")
        return "crash", line
    return "driver", f"exit status {returncode}: {stderr.strip().splitlines()[-1] if stderr.strip() else 'no output'}"


def _run_range(exe: Path, seed: int, first: int, count: int, max_calls: int, leak_every: int,
               timeout: float, max_reports: int | None = None) -> tuple[int, int, list[Report]]:
    """Sequences first .. first+count-1, restarting after any that dies (until ``max_reports``):
    (sequences run, calls, reports)."""
    done_sequences = calls = 0
    reports: list[Report] = []
    start, end = first, first + count
    while start < end and (max_reports is None or len(reports) < max_reports):
        command = [str(exe), "--seed", str(seed), "--first", str(start), "--count", str(end - start),
                   "--max-calls", str(max_calls), "--leak-every", str(leak_every)]
        try:
            result = subprocess.run(command, capture_output=True, text=True, errors="replace", env=sanitizer_env(), timeout=timeout)
        except subprocess.TimeoutExpired as exc:
            stderr = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else (exc.stderr or "")
            reports.append(Report("crash", None, f"driver timed out after {timeout:.0f} s", stderr[-2000:], shlex.join(command)))
            break
        summary = re.search(r"FUZZ-SUMMARY sequences=(\d+) calls=(\d+)", result.stdout)
        if result.returncode == 0 and summary:
            done_sequences += int(summary.group(1))
            calls += int(summary.group(2))
            break
        died = re.search(r"FUZZ-(?:DIED|CHECK-FAILED) sequence=(\d+) calls=(\d+)", result.stderr)
        kind, text = classify(result.returncode, result.stderr)
        if not died:
            reports.append(Report(kind if kind != "driver" else "driver", None, text, result.stderr[-3000:], shlex.join(command)))
            break
        k, calls_then = int(died.group(1)), int(died.group(2))
        leak = re.search(r"leak in sequences (\d+)\.\.(\d+)", result.stderr)
        if leak:  # find the sequence: the same range with a leak check after every one
            k = _first_leaking(exe, seed, int(leak.group(1)), int(leak.group(2)), max_calls, timeout) or k
        replay = shlex.join([str(exe), "--seed", str(seed), "--first", str(k), "--count", "1", "--max-calls", str(max_calls), "--trace"])
        reports.append(Report(kind, k, text, result.stderr[-6000:], replay))
        done_sequences += int(died.group(1)) - start + 1
        calls += calls_then
        start = int(died.group(1)) + 1
    return done_sequences, calls, reports


def _first_leaking(exe: Path, seed: int, first: int, last: int, max_calls: int, timeout: float) -> int | None:
    command = [str(exe), "--seed", str(seed), "--first", str(first), "--count", str(last - first + 1),
               "--max-calls", str(max_calls), "--leak-every", "1"]
    result = subprocess.run(command, capture_output=True, text=True, errors="replace", env=sanitizer_env(), timeout=timeout)
    found = re.search(r"leak in sequences (\d+)\.\.", result.stderr)
    return int(found.group(1)) if found else None


def run_fuzzer(exe: Path, name: str, sequences: int, seed: int, *, first: int = 0, jobs: int = 1, max_calls: int = 60,
               leak_every: int = 1000, chunk: int = CHUNK, timeout: float = 3600.0,
               max_reports: int | None = None) -> FuzzResult:
    """``sequences`` random sequences of ``seed`` in chunks (``jobs`` processes at a time); each chunk
    stops early after ``max_reports`` reports (None: never)."""
    result = FuzzResult(name, seed)
    began = time.perf_counter()
    ranges = [(s, min(chunk, first + sequences - s)) for s in range(first, first + sequences, chunk)]
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        for done, calls, reports in pool.map(lambda r: _run_range(exe, seed, r[0], r[1], max_calls, leak_every, timeout, max_reports), ranges):
            result.sequences += done
            result.calls += calls
            result.reports += reports
    result.seconds = time.perf_counter() - began
    return result


def run_regressions(exe: Path, timeout: float = 120.0) -> tuple[bool, str]:
    """The driver's regression cases under the sanitizers: (all passed, output)."""
    result = subprocess.run([str(exe), "--regression", "all"], capture_output=True, text=True, errors="replace",
                            env=sanitizer_env(), timeout=timeout)
    ok = result.returncode == 0 and "FAILED" not in result.stdout and not any(b in result.stderr for b in SANITIZER_BANNERS)
    return ok, result.stdout + result.stderr


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sequences", type=int, default=100_000, help="random call sequences per FMU (default 100000)")
    parser.add_argument("--fmu", choices=(*FMUS, "all"), default="all")
    parser.add_argument("--fmi-version", choices=("2", "3", "all"), default="all",
                        help="the wrapper face to fuzz: FMI 2.0, FMI 3.0 or both (default)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--max-calls", type=int, default=60, help="longest sequence, in calls (default 60)")
    parser.add_argument("--jobs", type=int, default=1, help="driver processes at a time (default 1)")
    parser.add_argument("--controller-run", default=str(PRETRAINED_RUN),
                        help="run directory the controller is exported from, or 'random' for a tiny random actor "
                             "(default: the shipped examples/pretrained/sgac-case1)")
    parser.add_argument("--rss-cycles", type=int, default=10_000,
                        help="instantiate/free cycles of the normal FMU binary (ctypes) for the RSS check; 0: skip")
    parser.add_argument("--work-dir", type=Path, help="keep the FMUs and fuzzers here (default: a temporary folder, "
                                                      "kept only if something was found)")
    args = parser.parse_args(argv)

    print("command:", shlex.join([Path(sys.executable).name, *(sys.argv if argv is None else ["scripts/fuzz_fmi.py", *argv])]))
    cc = compiler()
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    print(f"compiler: {version}; {' '.join(SANITIZE)}")
    reason = sanitizer_support(cc)
    if reason:
        print(f"error: {reason}", file=sys.stderr)
        return 2
    work = args.work_dir or Path(tempfile.mkdtemp(prefix="fuzz-fmi-"))
    work.mkdir(parents=True, exist_ok=True)
    failed = False
    rss_lines = []
    versions = (2, 3) if args.fmi_version == "all" else (int(args.fmi_version),)
    for version, base in [(v, k) for v in versions for k in (FMUS if args.fmu == "all" else (args.fmu,))]:
        kind = base + FACES[version][2]
        fmu_path = build_fmu(base, work / kind, args.controller_run, version)
        sources = extract_sources(fmu_path, work / kind / "sources")
        exe = build_fuzzer(sources, work / kind / f"fuzz_{kind}", cc, fmi_version=version)
        ok, output = run_regressions(exe)
        cases = re.findall(r"REGRESSION (\S+) (ok|FAILED)", output)
        print(f"{kind}: regression cases {sum(s == 'ok' for _, s in cases)}/{len(cases)} ok" + ("" if ok else ":\n" + output[-4000:]))
        failed |= not ok
        result = run_fuzzer(exe, kind, args.sequences, args.seed, jobs=args.jobs, max_calls=args.max_calls)
        print(result.line())
        for report in result.reports:
            print(f"  [{report.kind}] sequence {report.sequence}: {report.summary}\n    replay: {report.replay}")
            print("    " + "\n    ".join(report.excerpt.splitlines()[-40:]))
        failed |= bool(result.reports)
        if args.rss_cycles > 0 and Path("/proc/self/status").exists():
            cycles = instantiate_free_cycles3 if version == 3 else instantiate_free_cycles
            growth, messages = cycles(fmu_path, args.rss_cycles)
            rss_lines.append(f"{kind}: {args.rss_cycles} instantiate/free cycles (normal build, ctypes): RSS growth "
                             f"{growth} KiB (limit {RSS_LIMIT_KIB} KiB), {messages} error messages logged")
            failed |= growth >= RSS_LIMIT_KIB
    for line in rss_lines:
        print(line)
    if failed or args.work_dir:
        print(f"fuzzers and FMUs kept in {work}")
    else:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
