"""``berth train``: train one learner on one start case into a run directory (docs/conventions.md §6)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fmu.parsing import FLAG_TYPES, int_flag

if TYPE_CHECKING:
    from rlfd.config import TrainConfig


def register(subparsers) -> None:
    from fmu.harbor.harbors import shipped_harbors
    from rlfd.config import ALGOS, BACKENDS, PRESETS, override_fields

    p = subparsers.add_parser("train", help="train a berthing controller (sgac, mpddpg, mpddpg-smbc, td3)",
                              description="Train a learner into RUN_DIR; prints RUN_DIR alone on stdout (RUN=$(berth train ...)), the progress "
                              "and the final test's one-line result on stderr.")
    p.add_argument("--algo", required=True, choices=ALGOS)
    p.add_argument("--case", type=int_flag, default=None,
                   help="start case of the harbor (paper: 1, 2, 3); not needed with --starts approach (its tests then "
                   "start from poses of the region too), nor for --resume or --fork-from (the run's own)")
    p.add_argument("--harbor", default=None, metavar="FILE|NAME",
                   help=f"harbor file, or the name of a shipped one ({', '.join(shipped_harbors())}; default: paper)")
    p.add_argument("--episodes", type=int_flag, required=True)
    p.add_argument("--seed", type=int_flag, required=True)
    p.add_argument("--out", required=True, metavar="RUN_DIR")
    p.add_argument("--resume", action="store_true", help="continue RUN_DIR from checkpoints/last.pt")
    p.add_argument("--fork-from", metavar="SOURCE_RUN", default=None,
                   help="start RUN_DIR (new) from SOURCE_RUN's last checkpoint, with more --episodes and a DAgger phase "
                   "not begun by then; every other setting is the source's, so the fork is the run those settings "
                   "train from episode 0 (docs/training.md, \"Forking a run\")")
    p.add_argument("--backend", default=None, choices=BACKENDS, help="fmu (default) or twin; --resume keeps the run's, --fork-from the source's")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--disturbance", metavar="SPEC", default=None,
                   help="train under a current and wind, fixed or drawn per episode from ranges: JSON text or a "
                   ".json file (docs/cosimulation.md, the disturbance spec); default: the harbor's, else still water")
    p.add_argument("--tensorboard", metavar="DIR", default=None,
                   help="also log episodes and evaluations for TensorBoard into DIR/RUNNAME_N, one subfolder per run as "
                   "stable-baselines3 makes them (N one more than the highest there; --resume continues the latest), "
                   "so runs sharing DIR stay apart (needs the tensorboard package)")
    group = p.add_argument_group("hyper-parameters (defaults: docs/hyperparameters.md; each learner takes its own)")
    group.add_argument("--preset", choices=PRESETS, default=None,
                       help="a named set of settings, under any flag given beside it: paper (MPBE as the paper's "
                       "Algorithm 1: random shooting, M = 10, the learned f_hat; docs/hyperparameters.md, \"Presets\")")
    for f in override_fields():
        flag = "--" + f.name.replace("_", "-")
        default = f.default
        if isinstance(default, bool):
            group.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction, default=None,
                               help=f"{f.metadata['help']} (default {default})")
        else:
            shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
            group.add_argument(flag, dest=f.name, type=FLAG_TYPES.get(type(default), type(default)), default=None,
                               choices=f.metadata.get("choices"), metavar=f.metadata.get("metavar"),
                               help=f"{f.metadata['help']} (default {shown})")
    p.set_defaults(handler=run)


def config_from_args(args: argparse.Namespace, unset: dict[str, Any] | None = None, whose: str = "the run's") -> TrainConfig:
    """The command line's config; ``unset`` (a resume's or a fork's run settings, ``whose``) gives the settings the
    command line leaves out, so that a setting is checked beside the run's own, not beside a default the run never
    had (a fault of one of those is named as ``whose``, not as a flag the command line did not give)."""
    from pathlib import Path

    from rlfd.config import ConfigError, make_config, override_fields

    harbor = None
    if args.harbor:  # a file by its absolute path, so that runs stay evaluable from anywhere; a shipped harbour by name
        from fmu.harbor.harbor import harbor_path

        found = harbor_path(args.harbor)
        harbor = str(found.resolve()) if Path(args.harbor).exists() else args.harbor
    case = args.case
    if case is None:  # a resume's or fork's own; a run from the approach region records the first case
        if unset is None and not args.resume and (args.starts or _preset_values(args).get("starts")) != "approach":
            from fmu.errors import UserError

            raise UserError("give the start case, --case N (paper: 1, 2, 3), or train from the approach region "
                            "(--starts approach)", field="case")
        case = (unset or {}).get("case", 1)
    values = {"case": case, "harbor": harbor, "episodes": args.episodes, "seed": args.seed,
              "backend": args.backend or "fmu"}
    if args.disturbance is not None:
        from rlfd.config import disturbance_text

        values["disturbance"] = disturbance_text(args.disturbance)
    values.update({f.name: getattr(args, f.name) for f in override_fields() if getattr(args, f.name) is not None})
    kept = {k: v for k, v in (unset or {}).items() if k != "case"}
    try:
        return make_config(args.algo, preset=args.preset, **{**kept, **values})
    except ConfigError as exc:
        if exc.field in kept:
            from fmu.errors import UserError

            raise UserError(f"{whose} {exc.field} ({kept[exc.field]}): {exc.reason}") from None
        raise


def _preset_values(args: argparse.Namespace) -> dict[str, Any]:
    """The settings ``args.preset`` names, none without a preset."""
    from rlfd.config import preset_settings

    return preset_settings(args.algo, args.preset) if args.preset else {}


def run_config(args):
    """The config ``berth train`` runs: the command line's, or, for a resume or a fork, the run's (the source's)
    with the settings the command line gives. For a fork, a DAgger phase its source's checkpoint rules out is
    refused before the faults of the settings' own values (rlfd.training.fork.check_phase_first)."""
    from pathlib import Path

    from fmu.errors import UserError
    from rlfd.training.train import resume_config

    run_dir, source = Path(args.out), Path(args.fork_from) if args.fork_from else None
    try:
        if source is None and not (args.resume and (run_dir / "config.json").is_file()):
            return config_from_args(args)
        named = _preset_values(args)  # a preset must agree too
        cfg = config_from_args(args, _run_settings(source or run_dir, args, named),
                               "the source's" if source is not None else "the run's")
        # unspecified overrides keep the run's own values (the source's for a fork)
        given = {k: v for k, v in cfg.to_dict().items() if getattr(args, k, None) is not None or k in named}
        return resume_config(source or run_dir, args.episodes, given)
    except UserError:
        if source is not None and args.dagger_after is not None:
            from rlfd.training.fork import check_phase_first

            check_phase_first(source, args.algo, args.dagger_after)
        raise


def _run_settings(run_dir: Path, args: argparse.Namespace, named: dict[str, Any]) -> dict[str, Any]:
    """The flag settings of ``run_dir``'s config.json that neither the command line nor its preset gives, for
    learner ``args.algo``; none when the file cannot be read or is another learner's (resume_config and the
    run's checks then say why)."""
    from dataclasses import fields

    from fmu.errors import UserError
    from rlfd.config import CONFIGS, TrainConfig, override_fields

    try:
        saved = TrainConfig.load(run_dir / "config.json")
    except (UserError, OSError):
        return {}
    if saved.algo != args.algo:
        return {}
    own = {f.name for f in fields(CONFIGS[args.algo])}
    return {"case": saved.case, **{f.name: getattr(saved, f.name) for f in override_fields()
                                   if f.name in own and getattr(args, f.name) is None and f.name not in named}}


def run(args) -> int:
    from pathlib import Path

    from fmu.errors import note
    from fmu.files import read_json
    from rlfd.training.callbacks import FINAL_TEST
    from rlfd.evaluation.evaluate import result_line
    from rlfd.training.train import train

    run_dir = Path(args.out)
    source = Path(args.fork_from) if args.fork_from else None
    cfg = run_config(args)
    train(cfg, run_dir, resume=args.resume, fork_from=source, progress=not args.quiet,
          tensorboard=Path(args.tensorboard) if args.tensorboard else None)
    final = run_dir / FINAL_TEST
    if final.is_file():  # written when the last episode ends (rlfd.training.callbacks.FinalTest)
        note(f"berth train: final test: {result_line(read_json(final, 'final test')['actor'])}")
    print(run_dir)  # alone on stdout: RUN=$(berth train ...)
    return 0
