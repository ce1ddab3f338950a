"""FMI fuzzing of both C FMUs, through the FMI 2.0 and the FMI 3.0 face of the wrapper, under
AddressSanitizer + UndefinedBehaviorSanitizer: the short form of
``scripts/fuzz_fmi.py`` (a few thousand seeded random call sequences per FMU, the regression case of
every bug the fuzzer found, a check that an injected out-of-bounds write is caught) and 10,000
instantiate/free cycles of the normal FMU binaries without growing RSS.

Skipped only if the C compiler cannot build and run a program with the sanitizers.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SEED = 20240611
SEQUENCES = 5000  # per FMU: about a second each under the sanitizers (longer on a loaded machine)


def _load_script():
    spec = importlib.util.spec_from_file_location("fuzz_fmi", ROOT / "scripts" / "fuzz_fmi.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("fuzz_fmi", module)  # dataclasses look the module up
    spec.loader.exec_module(module)
    return module


fuzz = _load_script()


@pytest.fixture(scope="module")
def sanitizers() -> None:
    reason = fuzz.sanitizer_support()
    if reason:
        pytest.skip(f"the C compiler lacks sanitizer support: {reason}")


@pytest.fixture(scope="module")
def fmus(vessel_fmu_path: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The normal FMUs from the current sources: the vessel, and the controller of a tiny random actor."""
    controller = fuzz.build_fmu("controller", tmp_path_factory.mktemp("controller_fmu"), "random")
    environment = fuzz.build_fmu("environment", tmp_path_factory.mktemp("environment_fmu"))
    return {"vessel": vessel_fmu_path, "controller": controller, "environment": environment}


@pytest.fixture(scope="module")
def fmus3(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The same FMUs with the FMI 3.0 face (fmi_version=3)."""
    work = tmp_path_factory.mktemp("fmus3")
    return {kind: fuzz.build_fmu(kind, work / kind, "random", fmi_version=3) for kind in fuzz.FMUS}


@pytest.fixture(scope="module")
def fuzzers3(sanitizers: None, fmus3: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The FMI 3.0 face: each FMU's sources (fmi3_wrapper.c, cosim_core.c, model.c, variables.c) compiled with fuzz3_driver.c."""
    work = tmp_path_factory.mktemp("fuzzers3")
    return {kind: fuzz.build_fuzzer(fuzz.extract_sources(path, work / kind), work / f"fuzz3_{kind}", fmi_version=3)
            for kind, path in fmus3.items()}


@pytest.fixture(scope="module")
def fuzzers(sanitizers: None, fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Each FMU's sources/ compiled with the fuzz driver and the sanitizers."""
    work = tmp_path_factory.mktemp("fuzzers")
    return {kind: fuzz.build_fuzzer(fuzz.extract_sources(path, work / kind), work / f"fuzz_{kind}") for kind, path in fmus.items()}


def describe(result) -> str:
    return "\n".join(f"[{r.kind}] sequence {r.sequence}: {r.summary}\nreplay: {r.replay}\n{r.excerpt[-3000:]}" for r in result.reports)


@pytest.mark.parametrize("kind", fuzz.FMUS)
def test_regression_cases_pass_under_sanitizers(fuzzers: dict[str, Path], kind: str) -> None:
    ok, output = fuzz.run_regressions(fuzzers[kind])
    assert ok, output[-4000:]
    for case in ("foreign_state_pointer", "stale_state_pointer", "other_instance_state", "states_left_to_free_instance",
                 "deserialize_invalid_bool", "step_to_infinite_time"):
        assert f"REGRESSION {case} ok" in output


@pytest.mark.parametrize("kind", fuzz.FMUS)
def test_random_call_sequences_find_nothing(fuzzers: dict[str, Path], kind: str) -> None:
    result = fuzz.run_fuzzer(fuzzers[kind], kind, SEQUENCES, SEED)
    assert result.reports == [], describe(result)
    assert result.sequences == SEQUENCES and result.calls > 20 * SEQUENCES


@pytest.mark.parametrize("kind", fuzz.FMUS)
def test_fmi3_face_regression_cases_and_random_sequences_find_nothing(fuzzers3: dict[str, Path], kind: str) -> None:
    ok, output = fuzz.run_regressions(fuzzers3[kind])
    assert ok, output[-4000:]
    assert output.count(" ok") >= 7
    result = fuzz.run_fuzzer(fuzzers3[kind], f"{kind}-fmi3", SEQUENCES, SEED)
    assert result.reports == [], describe(result)
    assert result.sequences == SEQUENCES and result.calls > 20 * SEQUENCES


def test_an_injected_out_of_bounds_write_in_the_fmi3_face_is_reported(sanitizers: None, tmp_path: Path) -> None:
    """As below, for fmi3GetFloat64: the FMI 3.0 fuzzer must catch a write past the caller's buffer."""
    path = fuzz.build_fmu("vessel", tmp_path / "fmu", fmi_version=3)
    sources = fuzz.extract_sources(path, tmp_path / "sources")
    core = sources / "cosim_core.c"
    original = "((double *)values)[i] = *(const double *)field"
    assert original in core.read_text()
    core.write_text(core.read_text().replace(original, "((double *)values)[i + (i + 1 == nValues)] = *(const double *)field"))
    result = fuzz.run_fuzzer(fuzz.build_fuzzer(sources, tmp_path / "fuzz3_injected"), "injected", 400, SEED, max_reports=1)
    assert result.count("sanitizer") == 1, describe(result) or "nothing reported"
    assert "heap-buffer-overflow" in result.reports[0].summary and "fmi3GetFloat64" in result.reports[0].excerpt


def test_an_injected_out_of_bounds_write_is_reported(sanitizers: None, fmus: dict[str, Path], tmp_path: Path) -> None:
    """A scratch copy of the vessel's sources whose fmi2GetReal writes one value past the caller's
    buffer: the fuzzer must report it (so the test above would fail), naming the sequence."""
    sources = fuzz.extract_sources(fmus["vessel"], tmp_path / "sources")
    core = sources / "cosim_core.c"  # the core that fmi2GetReal translates onto
    original = "((double *)values)[i] = *(const double *)field"
    assert original in core.read_text()
    core.write_text(core.read_text().replace(original, "((double *)values)[i + (i + 1 == nvr)] = *(const double *)field"))
    exe = fuzz.build_fuzzer(sources, tmp_path / "fuzz_injected")
    result = fuzz.run_fuzzer(exe, "injected", 400, SEED, max_reports=1)
    assert result.count("sanitizer") == 1, describe(result) or "nothing reported"
    report = result.reports[0]
    assert "heap-buffer-overflow" in report.summary and "fmi2GetReal" in report.excerpt
    assert report.sequence is not None and f"--first {report.sequence} " in report.replay
    assert "FUZZ-CALLS" in report.excerpt and "fmi2GetReal" in report.excerpt  # the sequence's calls


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc")
@pytest.mark.parametrize("kind", fuzz.FMUS)
def test_instantiate_free_cycles_keep_rss(fmus: dict[str, Path], kind: str) -> None:
    """10,000 cycles of the normal binary, three FMU states each left to fmi2FreeInstance (before the fix
    that was a leak of ~6 MiB): RSS grows less than 5 MB."""
    growth, messages = fuzz.instantiate_free_cycles(fmus[kind], 10_000)
    assert growth < fuzz.RSS_LIMIT_KIB, f"RSS grew by {growth} KiB"
    assert messages == 2 * (10_000 + 500)  # exactly the two deliberate errors of each cycle


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc")
@pytest.mark.parametrize("kind", fuzz.FMUS)
def test_fmi3_instantiate_free_cycles_keep_rss(fmus3: dict[str, Path], kind: str) -> None:
    growth, messages = fuzz.instantiate_free_cycles3(fmus3[kind], 10_000)
    assert growth < fuzz.RSS_LIMIT_KIB, f"RSS grew by {growth} KiB"
    assert messages == 2 * (10_000 + 500)
