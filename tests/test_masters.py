"""The exported pretrained controller + the vessel FMU in three FMI masters (docs/export.md, "Any
master"): ours (``berth simulate``, Gauss-Seidel), libcosim fixedStep and fmpy's ``simulate_ssp``
(both Jacobi); the systems other tools load (``berth export-system``, the shipped .ssd files)."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

import cross_master as cm
from fmu.cosim.ssp import NS, load_system
from libcosim_run import LibcosimRun
from rlfd.cli import main

ROOT = Path(__file__).resolve().parent.parent
SYSTEMS = ROOT / "examples" / "systems"
PRETRAINED = ROOT / "examples" / "pretrained" / "sgac-case1"
EXACT = 1e-9


@pytest.fixture(scope="module")
def controller(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped pretrained SGAC controller, exported with the default settings."""
    out = tmp_path_factory.mktemp("masters") / "controller.fmu"
    assert main(["export", str(PRETRAINED), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def closed_loop_dir(controller: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """examples/systems/closed_loop.ssd with the exported controller beside it (as documented)."""
    folder = tmp_path_factory.mktemp("closed_loop")
    shutil.copy(SYSTEMS / "closed_loop.ssd", folder)
    shutil.copy(controller, folder / "controller.fmu")
    return folder


@pytest.fixture(scope="module")
def ssp_archive(closed_loop_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ssp")
    assert main(["export-system", str(closed_loop_dir / "closed_loop.ssd"), "--format", "ssp", "--out", str(out)]) == 0
    return out / "closed_loop.ssp"


@pytest.fixture(scope="module")
def ours_runs(controller: Path) -> dict[int, cm.Loop]:
    return {case: cm.ours(controller, case) for case in (1, 2, 3)}


def assert_same_loop(a: cm.Loop, b: cm.Loop, tol: float = EXACT) -> None:
    assert len(a.states) == len(b.states) == cm.STEPS + 1
    np.testing.assert_allclose(a.states, b.states, rtol=0, atol=tol)
    np.testing.assert_allclose(a.actions, b.actions, rtol=0, atol=tol)


@pytest.mark.parametrize("case", [1, 2, 3])
def test_libcosim_fixed_step_equals_berth_simulate_and_both_berth(vessel_fmu_path: Path, controller: Path,
                                                                  ours_runs: dict[int, cm.Loop], case: int) -> None:
    ours = ours_runs[case]
    theirs = cm.libcosim(vessel_fmu_path, controller, case)
    assert_same_loop(theirs, ours)
    np.testing.assert_array_equal(theirs.time, np.arange(cm.STEPS + 1))
    for loop in (ours, theirs):
        outcome = cm.judge(loop)
        assert outcome.success and not outcome.stop, outcome


@pytest.mark.parametrize("case", [1, 2, 3])
def test_fmpy_simulate_ssp_berths_next_to_ours(ssp_archive: Path, ours_runs: dict[int, cm.Loop], case: int) -> None:
    """fmpy's connections start at zero: the controller outputs zero thrust until it has a state, so
    fmpy's run is ours 2 s later; after 150 s the ship lies within 0.02 m and 1 deg of ours."""
    ours, theirs = ours_runs[case], cm.fmpy_ssp(ssp_archive, case)
    outcome = cm.judge(theirs)
    assert outcome.success and not outcome.stop, outcome
    distance, heading = cm.pose_difference(theirs, ours)
    assert distance < 0.02 and heading < 1.0
    np.testing.assert_allclose(theirs.states[2:], ours.states[:-2], rtol=0, atol=1e-8)  # the documented start-up
    assert not theirs.actions[1].any() and np.array_equal(theirs.actions[2:], ours.actions[:-2])


def test_predictor_hull_off_by_ten_percent_still_berths_in_every_master(vessel_fmu_path: Path, controller: Path,
                                                                      ssp_archive: Path) -> None:
    """The degradation measured in docs/export.md, case 1: the predictor's m11 ... d33 x 1.1."""
    from fmu.vessel import PAPER_VESSEL

    hull = {k: 1.1 * v for k, v in PAPER_VESSEL.as_dict().items()}
    runs = [cm.ours(controller, 1, controller_parameters=hull), cm.libcosim(vessel_fmu_path, controller, 1, controller_parameters=hull),
            cm.fmpy_ssp(ssp_archive, 1, controller_parameters=hull)]
    assert_same_loop(runs[0], runs[1])
    for loop in runs:
        outcome = cm.judge(loop)
        assert outcome.success and outcome.final_distance < 0.2, outcome
    assert abs(cm.judge(runs[0]).final_distance - cm.judge(cm.ours(controller, 1)).final_distance) > 1e-4


def libcosim_columns(run: LibcosimRun) -> cm.Loop:
    return cm.from_columns(run.run(cm.STEPS, {"vessel": cm.STATE_NAMES, "controller": cm.ACTION_NAMES}))


def test_shipped_plain_ssd_runs_in_libcosim_and_in_our_master(vessel_fmu_path: Path, controller: Path,
                                                            ours_runs: dict[int, cm.Loop], tmp_path: Path) -> None:
    shutil.copy(SYSTEMS / "closed_loop_fmus.ssd", tmp_path)
    shutil.copy(vessel_fmu_path, tmp_path / "vessel.fmu")
    shutil.copy(controller, tmp_path / "controller.fmu")
    loop = libcosim_columns(LibcosimRun.from_ssp(tmp_path / "closed_loop_fmus.ssd", 1.0))
    np.testing.assert_array_equal(loop.states[0], [0.0, 0.0, 0.0, 9.0, 5.0, 3 * math.pi / 2])  # the start pose is applied
    assert_same_loop(loop, ours_runs[1])
    master = load_system(tmp_path / "closed_loop_fmus.ssd")
    recording = master.run()
    master.close()
    assert master.step_size == 1.0 and len(recording) == cm.STEPS + 1
    np.testing.assert_array_equal(np.column_stack([recording[f"vessel.{n}"] for n in cm.STATE_NAMES]), ours_runs[1].states)


@pytest.mark.parametrize("case", [1, 3])
def test_exported_osp_and_ssd_run_in_libcosim_with_the_start_pose(closed_loop_dir: Path, ours_runs: dict[int, cm.Loop],
                                                                 tmp_path: Path, capsys: pytest.CaptureFixture, case: int) -> None:
    ssd = tmp_path / "closed_loop.ssd"
    pose = cm.start_pose(case)  # the .ssd starts at case 1; move it: the export must carry the start
    assert pose["X0"] == 9.0
    text = (closed_loop_dir / "closed_loop.ssd").read_text()
    for name, shipped in (("Y0", "5.0"), ("psi0", "4.71238898038469")):
        text = text.replace(f'name="{name}"><ssv:Real value="{shipped}"', f'name="{name}"><ssv:Real value="{pose[name]!r}"')
    ssd.write_text(text)
    shutil.copy(closed_loop_dir / "controller.fmu", tmp_path)
    out = tmp_path / "osp"
    assert main(["export-system", str(ssd), "--out", str(out)]) == 0
    written = capsys.readouterr().out.split()
    assert written == [str(out / n) for n in ("vessel.fmu", "controller.fmu", "SystemStructure.ssd", "OspSystemStructure.xml")]
    for run in (LibcosimRun.from_osp(out / "OspSystemStructure.xml", 1.0), LibcosimRun.from_ssp(out / "SystemStructure.ssd", 1.0)):
        loop = libcosim_columns(run)
        np.testing.assert_array_equal(loop.states[0], list(pose.values()))
        assert_same_loop(loop, ours_runs[case])
    osp = etree.parse(str(out / "OspSystemStructure.xml")).getroot()
    q = "{http://opensimulationplatform.com/MSMI/OSPSystemStructure}"
    assert osp.findtext(f"{q}Algorithm") == "fixedStep" and float(osp.findtext(f"{q}BaseStepSize")) == 1.0
    assert len(osp.findall(f"{q}Connections/{q}VariableConnection")) == 8  # the harbor layer's connections are gone


def test_export_system_maps_output_start_values_to_parameters(closed_loop_dir: Path, tmp_path: Path) -> None:
    """A system that sets the start pose on the outputs (X, as before X0 existed) exports it as X0."""
    ssd = tmp_path / "old.ssd"
    ssd.write_text((closed_loop_dir / "closed_loop.ssd").read_text().replace('name="X0"', 'name="X"'))
    shutil.copy(closed_loop_dir / "controller.fmu", tmp_path)
    assert main(["export-system", str(ssd), "--out", str(tmp_path / "out")]) == 0
    root = etree.parse(str(tmp_path / "out" / "SystemStructure.ssd")).getroot()
    names = [p.get("name") for p in root.iterfind(".//ssd:Component[@name='vessel']//ssv:Parameter", NS)]
    assert "X0" in names and "X" not in names


@pytest.mark.parametrize("args, needle", [
    (("{tmp}/nope.ssd", "--out", "{tmp}/o"), "no such system file"),
    (("{ssd}", "--out", "{tmp}/a_file"), "exists and is not a directory"),
    (("{ssd}", "--out", "{tmp}/o", "--format", "fmi"), "invalid choice"),
])
def test_export_system_user_errors(closed_loop_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture,
                                   args: tuple[str, ...], needle: str) -> None:
    (tmp_path / "a_file").write_text("")
    names = {"tmp": tmp_path, "ssd": closed_loop_dir / "closed_loop.ssd"}
    try:
        status = main(["export-system", *(a.format(**names) for a in args)])
    except SystemExit as exc:  # argparse
        status = exc.code
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1 and needle in err, err


@pytest.mark.parametrize("ssd", sorted(SYSTEMS.glob("*.ssd")), ids=lambda p: p.name)
def test_shipped_systems_declare_connectors_and_the_step_size(ssd: Path) -> None:
    """What libcosim needs: every connection end a declared connector of its component (or of a Python
    component, which the annotation says to remove), and the step size in DefaultExperiment."""
    root = etree.parse(str(ssd)).getroot()
    system = root.find("ssd:System", NS)
    declared = {(c.get("name"), k.get("name")) for c in system.iterfind("ssd:Elements/ssd:Component", NS)
                for k in c.iterfind("ssd:Connectors/ssd:Connector", NS)}
    python = {c.get("name") for c in system.iterfind(".//usv:PythonComponents/usv:Component", NS)}
    for conn in system.iterfind("ssd:Connections/ssd:Connection", NS):
        for element, connector in (("startElement", "startConnector"), ("endElement", "endConnector")):
            name = conn.get(element)
            assert name is None or name in python or (name, conn.get(connector)) in declared, (name, conn.get(connector))
    docs = system.findall(".//usv:PythonComponents/usv:Documentation", NS)
    assert (len(docs) == 1 and "remove them" in docs[0].text) if python else not docs
    exp = root.find("ssd:DefaultExperiment", NS)
    steps = {a.get("type"): a for a in exp.iterfind("ssd:Annotations/ssc:Annotation", NS)}
    osp = steps["com.opensimulationplatform"].find("{http://opensimulationplatform.com/SSP/OSPAnnotations}Algorithm")
    assert float(osp[0].get("baseStepSize")) == float(steps["org.usv-berthing.master"][0].get("stepSize")) == 1.0
