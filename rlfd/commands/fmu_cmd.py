"""``berth fmu build --out DIR [--fmi-version 2|3]``: compile the vessel FMU with the system C compiler (cached)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from rlfd.commands.export_cmd import PLATFORMS_HELP


def register(subparsers: argparse._SubParsersAction) -> None:
    sub = subparsers.add_parser(
        "fmu",
        help="build FMUs",
        description="FMI 2.0 or 3.0 Co-Simulation FMUs built from the C sources in fmu/c with the system C compiler.",
    )
    actions = sub.add_subparsers(dest="fmu_command", required=True, metavar="ACTION")
    build = actions.add_parser(
        "build",
        help="write DIR/vessel.fmu and print its path",
        description="Compile the vessel FMU (model identifier Vessel) and write DIR/vessel.fmu; prints its path. "
        "A build is cached (in $USV_BERTHING_CACHE, else $XDG_CACHE_HOME/usv-berthing or ~/.cache/usv-berthing) "
        "and reused while sources and flags are unchanged. The compiler is $CC, else cc, gcc or clang.",
    )
    build.add_argument("--out", required=True, metavar="DIR", help="folder for vessel.fmu (created once the FMU is built)")
    build.add_argument("--no-cache", action="store_true", help="compile even when a cached build exists")
    build.add_argument("--model", choices=("vessel", "environment"), default="vessel",
                       help="vessel (DIR/vessel.fmu, default) or environment (DIR/environment.fmu: current and wind "
                       "as the vessel's tau_d, docs/cosimulation.md)")
    build.add_argument("--fmi-version", choices=("2", "3"), default="2",
                       help="FMI 2.0 (default) or FMI 3.0 Co-Simulation; the file name is vessel.fmu either way (docs/export.md)")
    build.add_argument("--current-field", metavar="FILE.json", default=None,
                       help="with --model environment: compile this spatial current field into DIR/environment-field.fmu "
                       "(format: docs/cosimulation.md, 'A current field')")
    build.add_argument("--platforms", metavar="LIST", default="auto", help=PLATFORMS_HELP)
    build.set_defaults(handler=run_build)


def run_build(args: argparse.Namespace) -> int:
    from fmu.environment.environment import read_current_field
    from fmu.errors import UserError
    from fmu.fmi.models import build_vessel_fmu
    from fmu.environment.model import build_environment_fmu, environment_fmu_name
    from fmu.files import check_not_an_input
    from fmu.fmi.platforms import resolve_platforms

    resolve_platforms(args.platforms)  # a bad --platforms is refused before anything is read or written
    field = None
    if args.current_field is not None:
        if args.model != "environment":
            raise UserError("goes with --model environment (the current acts through the environment FMU)", field="current_field")
        field = read_current_field(args.current_field)  # before anything is written
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a directory")
    # DIR is made only once the FMU exists, and removed again if writing into it fails (fmu.files.new_folder);
    # what can be seen now is refused now, before compiling
    existing = next(p for p in (out.absolute(), *out.absolute().parents) if p.exists())
    if not existing.is_dir():
        raise UserError(f"--out {out}: cannot create the directory: {existing} is not a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UserError(f"--out {out}: directory {existing} is not writable")
    if args.model == "environment":
        check_not_an_input(out / environment_fmu_name(field), [args.current_field] if field else [], field="out")
        print(build_environment_fmu(out, use_cache=not args.no_cache, fmi_version=int(args.fmi_version), current_field=field,
                                    platforms=args.platforms))
    else:
        print(build_vessel_fmu(out, use_cache=not args.no_cache, fmi_version=int(args.fmi_version), platforms=args.platforms))
    return 0
