"""``berth export-system SYSTEM.ssd --out DIR [--format osp|ssp]``: a system other FMI tools load."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    sub = subparsers.add_parser(
        "export-system",
        help="write an .ssd system for other FMI tools (libcosim / OSP, fmpy, OMSimulator)",
        description="Write SYSTEM.ssd's FMU components (their .fmu files, usv-berthing:vessel built), connections, "
        "parameter values and step size into DIR as a plain SystemStructure.ssd without the Python components "
        "(the harbor layer), with the vessel's start pose as its parameters X0 ... psi0. --format osp adds "
        "OspSystemStructure.xml (fixedStep; libcosim's from_osp_config_file, the OSP tools), --format ssp the zipped "
        "NAME.ssp (fmpy's simulate_ssp, OMSimulator), whose vessel FMU starts at the system's start pose by itself (fmpy "
        "applies no parameters of an .ssd). Prints the written files (docs/cosimulation.md).",
    )
    sub.add_argument("system", metavar="SYSTEM.ssd", help="an SSP 1.0 system of berth (see docs/cosimulation.md)")
    sub.add_argument("--out", required=True, metavar="DIR", help="folder for the files (created)")
    sub.add_argument("--format", choices=("osp", "ssp"), default="osp",
                     help="osp: OspSystemStructure.xml too (default); ssp: the zipped .ssp archive too")
    sub.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from fmu.cosim.ssp_export import export_system

    for path in export_system(args.system, args.out, args.format):
        print(path)
    return 0
