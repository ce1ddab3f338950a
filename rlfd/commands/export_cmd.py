"""``berth export RUN_DIR --out FILE.fmu [--format fmu|onnx]``: the trained actor as an FMU or ONNX."""

from __future__ import annotations

import argparse

PLATFORMS_HELP = ("binaries the FMU carries, from linux64 (this machine's) and win64 (cross-compiled with MinGW-w64, "
                  "x86_64-w64-mingw32-gcc or $CC_WIN64), e.g. linux64,win64; default: win64 too when MinGW-w64 is installed, "
                  "else a note on stderr (docs/export.md, 'Platforms')")


def register(subparsers: argparse._SubParsersAction) -> None:
    sub = subparsers.add_parser(
        "export",
        help="export a run's trained actor as an FMI 2.0 co-simulation FMU or as ONNX",
        description="Export the run's final actor (checkpoints/last.pt, else its newest actor snapshot) as a standalone FMI 2.0 Co-Simulation FMU "
        "(BerthingController: native C, weights inside) or as an ONNX graph; prints the written path. The FMU has no direct "
        "feedthrough: it predicts the vessel's next state with eq. (5) and outputs the action for it, so the closed loop is "
        "the same in any FMI master (ours, libcosim, fmpy's simulate_ssp; docs/export.md).",
    )
    sub.add_argument("run_dir", metavar="RUN_DIR", help="a training run directory (config.json, checkpoints/last.pt or actor_epNNNNN.pt)")
    sub.add_argument("--out", required=True, metavar="FILE", help="the .fmu or .onnx file to write (its folder must exist)")
    sub.add_argument("--format", choices=("fmu", "onnx"), default=None,
                     help="output format (default: from the extension of --out)")
    sub.add_argument("--feedthrough", action="store_true",
                     help="FMU only: the direct-feedthrough controller (outputs mu(s) of its current inputs), which only a "
                     "Gauss-Seidel master such as berth simulate runs without a one-step delay")
    sub.add_argument("--fmi-version", choices=("2", "3"), default="2",
                     help="FMU only: FMI 2.0 (default) or FMI 3.0 Co-Simulation (docs/export.md)")
    sub.add_argument("--governor-estimate", action=argparse.BooleanOptionalAction, default=None,
                     help="the rate governor adds its one-step estimate of the yaw moment (a current's or wind's tau_d_r; "
                     "for a run trained with the governor without it); default: the run's own setting. Under a disturbance use it with "
                     "--feedthrough: the predictive variant's estimate is a step older (docs/robustness.md)")
    sub.add_argument("--platforms", metavar="LIST", default="auto", help="FMU only: " + PLATFORMS_HELP)
    sub.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from fmu.files import check_output_file
    from rlfd.export.export import export

    check_output_file(args.out)
    print(export(args.run_dir, args.out, args.format, feedthrough=args.feedthrough, fmi_version=int(args.fmi_version),
                 governor_estimate=args.governor_estimate, platforms=args.platforms))
    return 0
