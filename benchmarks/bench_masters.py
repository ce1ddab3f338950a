"""The exported controller in three FMI masters: final distance to the berth and outcome, cases 1-3.

Masters: ours (``berth simulate --controller``, Gauss-Seidel), libcosim fixedStep (Jacobi) and fmpy's
``simulate_ssp`` (Jacobi, connections start at zero). Controllers: the run exported by default
(predictive, no feedthrough), with ``--feedthrough``, and optionally an FMU given by ``--before``
(e.g. one exported before issue 16). Then the predictive controller with its predictor's hull
parameters m11 ... d33 off by +-10 % (the vessel keeps the paper's hull), and both variants under a
constant disturbance the predictor does not know. One run prints a markdown
table (docs/export.md, "Any master"). Needs libcosimpy (the ``test`` extra). Run:
    python benchmarks/bench_masters.py [--run examples/pretrained/sgac-case1] [--before OLD.fmu]
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))  # the masters' wrappers live with the tests

import cross_master as cm  # noqa: E402

from fmu.files import scratch_folder  # noqa: E402
from fmu.fmi.models import build_vessel_fmu  # noqa: E402
from fmu.cosim.ssp_export import export_system  # noqa: E402
from fmu.vessel import PAPER_VESSEL  # noqa: E402
from rlfd.export.export import export_fmu  # noqa: E402


DISTURBANCE = (0.02, 0.02, 0.005)  # tau_d_u N, tau_d_v N, tau_d_r N m: 2 % of full thrust, 0.5 % of full moment


def ssp_archive(controller: Path, folder: Path) -> Path:
    """examples/systems/closed_loop.ssd with ``controller`` beside it, exported for other tools (.ssp)."""
    source = folder / "source"
    source.mkdir(parents=True)
    shutil.copy(ROOT / "examples" / "systems" / "closed_loop.ssd", source)
    shutil.copy(controller, source / "controller.fmu")
    return next(p for p in export_system(source / "closed_loop.ssd", folder / "ssp", "ssp") if p.suffix == ".ssp")


def rows(label: str, controller: Path, vessel: Path, folder: Path, parameters: dict[str, float] | None = None,
         disturbance: tuple[float, float, float] | None = None) -> list[str]:
    archive = ssp_archive(controller, folder)
    out = []
    for case in (1, 2, 3):
        runs = {
            "ours (`berth simulate`)": cm.ours(controller, case, controller_parameters=parameters, disturbance=disturbance),
            "libcosim fixedStep": cm.libcosim(vessel, controller, case, controller_parameters=parameters, disturbance=disturbance),
            "fmpy `simulate_ssp`": cm.fmpy_ssp(archive, case, controller_parameters=parameters, disturbance=disturbance),
        }
        for master, loop in runs.items():
            outcome = cm.judge(loop)
            out.append(f"| {label} | {case} | {master} | {outcome.final_distance:.3f} m | {outcome.text} |")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", default=str(ROOT / "examples" / "pretrained" / "sgac-case1"), help="training run to export")
    parser.add_argument("--before", metavar="FILE.fmu", help="another controller FMU to measure (e.g. an old export)")
    args = parser.parse_args()
    with scratch_folder(prefix="bench-masters-") as scratch:
        folder = Path(scratch)
        vessel = build_vessel_fmu(folder / "vessel")
        controllers = {"predictive (default)": export_fmu(args.run, folder / "predictive.fmu"),
                       "`--feedthrough`": export_fmu(args.run, folder / "feedthrough.fmu", feedthrough=True)}
        if args.before:
            controllers = {"before (given FMU)": Path(args.before), **controllers}
        print("| controller | case | master | final distance | outcome |")
        print("|---|---|---|---|---|")
        for i, (label, path) in enumerate(controllers.items()):
            for line in rows(label, path, vessel, folder / f"c{i}"):
                print(line)
        for factor in (1.1, 0.9):
            hull = {k: factor * v for k, v in PAPER_VESSEL.as_dict().items()}
            label = f"predictive, predictor hull x{factor:g}"
            for line in rows(label, controllers["predictive (default)"], vessel, folder / f"hull{factor}", hull):
                print(line)
        for label, path in list(controllers.items())[-2:]:  # a constant disturbance the predictor does not know
            for line in rows(f"{label}, disturbance {DISTURBANCE}", path, vessel, folder / f"d{label[:4]}", disturbance=DISTURBANCE):
                print(line)


if __name__ == "__main__":
    main()
