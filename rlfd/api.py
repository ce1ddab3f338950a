"""The learners from Python, in the manner of stable-baselines3 (docs/training.md, "The Python API").

    from rlfd.api import SGAC
    model = SGAC(env, seed=0, learning_rate=1e-3).learn(700, callback=my_callback)  # 700 episodes
    model.learn(total_timesteps=10_000)        # or steps: to the end of the episode that reaches them
    action, _ = model.predict(obs)             # float32, the action space's dtype
    model.save("runs/mine")                    # a run directory: berth eval / export / view read it
    model.save("runs/mine.zip")                # or one file (the run directory's config + checkpoint)
    model = SGAC.load("runs/mine", env=env)    # continues bit for bit with .learn(...)
    model = SGAC.load("examples/pretrained/sgac-governor-case1")  # a slim run: predicts and evaluates

``env`` is any environment that follows the learner's protocol (:mod:`rlfd.protocol`; checked
when the model is built). Settings are the fields of the learner's config (:mod:`rlfd.config`);
of a :class:`~rlfd.envs.BerthingEnv` (also wrapped) the env fixes those that describe it
(``ENV_FIELDS``: its case, harbour file, backend, disturbance, limit handling, task), so the saved
``config.json`` is the env the model trained on, and what the config cannot record (a constant
disturbance, a custom hull, another T ...) makes :meth:`Model.save` refuse. ``learn`` runs
:class:`rlfd.training.trainer.Trainer` with the given callbacks and nothing else: no files are written
unless a callback writes them (``rlfd.training.callbacks``) or you call :meth:`Model.save`.
"""

from __future__ import annotations

import json
import os
import re
import sys
import zipfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import fields, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from fmu.arrays import real_array
from fmu.errors import UserError
from fmu.archives import write_zip
from fmu.files import TEMP_SUFFIX, atomic_output, new_folder, scratch_folder, temporary_prefix
from fmu.harbor.harbor import paper_harbor
from fmu.vessel import PAPER_HULL, PAPER_VESSEL
from rlfd.algos import make_learner
from rlfd.training.callbacks import BaseCallback, ProgressBar
from rlfd.runs.checkpoint import (LAST, check_actor_widths, check_not_inside_a_run, check_trained_config,
                                  final_actor_state, fit_actor, load_checkpoint, save_actor, save_checkpoint)
from rlfd.config import TrainConfig, check_type, load_run_config, make_config
from rlfd.mpbe.dynamics import KnownModel
from rlfd.protocol import check_env, needs_mpbe
from rlfd.training.trainer import EpisodeResult, Trainer, seeded


# the run config's fields that a BerthingEnv fixes (the env it was built as: make_env rebuilds it)
ENV_FIELDS = ("case", "harbor", "backend", "disturbance", "limit_handling", "governor_margin", "governor_estimate",
              "termination_penalty", "moor_at_berth", "observe_drift")
TASK_SETTINGS = ("termination_penalty", "moor_at_berth", "observe_drift")  # env fields kept by the env's BerthTask
ANY_ENV_FIELDS = ("case", "backend")  # load(env=...) may put a run on another start case or backend
ZIP_MEMBERS = re.compile(r"config\.json|checkpoints/(last\.pt|actor_ep\d+\.pt)")  # what a saved model's .zip holds
MAX_ZIP_BYTES = 4 << 30  # unpacked: a replay buffer at its cap is about 2 GB (rlfd.config.MAX_BUFFER)


class Model:
    """A learner on an env: ``learn``, ``predict``, ``evaluate``, ``save``, ``load``."""

    algo: ClassVar[str] = ""

    def __init__(self, env: Any, seed: int = 0, learning_rate: float | None = None, verbose: int = 0,
                 **settings: Any) -> None:
        """``learning_rate`` is the config's ``lr`` (stable-baselines3's name); ``verbose`` 1 prints one
        line per episode on stdout, 0 nothing."""
        from rlfd.mpbe.mpbe import harbor_rule
        from rlfd.task import task_from_harbor

        if type(self) is Model:
            raise TypeError("build a learner's model: SGAC, MPDDPG, MPDDPGSMBC or TD3")
        if verbose not in (0, 1):
            raise UserError(f"must be 0 (silent) or 1 (one line per episode), got {verbose!r}", field="verbose")
        settings = _with_learning_rate(settings, learning_rate)
        unwrapped = getattr(env, "unwrapped", env)
        fixed, self._unrecorded = env_fields(env)
        if fixed is not None:  # a BerthingEnv: it says what it is
            _check_agrees(fixed, settings, "the settings")
            values = {**settings, **fixed}
        else:  # another env of the protocol: the settings describe it
            values = {**_protocol_defaults(unwrapped), **settings}
        self.config: TrainConfig = make_config(self.algo, seed=seed, **values)
        check_env(env, self.algo)
        if self.config.governor_estimate and not hasattr(unwrapped, "yaw_disturbance"):
            raise UserError("the settings ask for the governor's estimate, and the env gives none (no yaw_disturbance): "
                            "build it as USVBerthing-v0 with governor_estimate=True", field="governor_estimate")
        self.env, self.verbose = env, verbose
        self.slim: str | None = None  # the actor snapshot a slim run was loaded from: no training state
        self.edited: str | None = None  # why config.json is not the loaded checkpoint's settings: no more training
        task = getattr(unwrapped, "task", None) or task_from_harbor(paper_harbor())
        rule = harbor_rule(unwrapped.harbor) if needs_mpbe(self.algo) else None
        known = KnownModel(unwrapped.vessel) if needs_mpbe(self.algo) else None
        rng = seeded(seed)  # before the learner: its initial weights come from torch's generator
        self.learner = make_learner(self.config, task, rule, known, getattr(unwrapped, "harbor", None))
        self.trainer = Trainer(self.learner, env, 0, seed, self.config.warmup_steps, rng,
                               curriculum=self.config.curriculum)

    @property
    def episodes_done(self) -> int:
        return self.trainer.episode

    @property
    def num_timesteps(self) -> int:
        """Environment steps trained (stable-baselines3's name)."""
        return self.trainer.total_steps

    def learn(self, episodes: int | None = None, callback: Any = None, progress: bool = False, *,
              total_timesteps: int | None = None, progress_bar: bool = False) -> Model:
        """Train ``episodes`` more episodes (the positional argument counts episodes, not steps), or
        ``total_timesteps`` more environment steps, to the end of the episode that reaches them.
        ``callback`` is one callback or a list (``rlfd.training.callbacks``); ``progress``/``progress_bar``
        shows a tqdm bar on stderr."""
        if self.slim is not None:
            raise UserError(f"{self.slim}: a slim run (its actor only, no checkpoints/last.pt): it predicts and "
                            "evaluates, it cannot continue training")
        if self.edited is not None:  # as berth train --resume refuses it
            raise UserError(self.edited)
        if (episodes is None) == (total_timesteps is None):
            raise UserError("give episodes or total_timesteps (one of them)", field="episodes")
        name, count = ("episodes", episodes) if total_timesteps is None else ("total_timesteps", total_timesteps)
        if not isinstance(count, int) or isinstance(count, bool) or count < 0:
            raise UserError(f"must be a whole number >= 0, got {count!r}", field=name)
        check_type(name, count, "int")  # within config.json's integers, as berth train --episodes (2**64 ran for ever)
        callbacks = [] if callback is None else list(callback) if isinstance(callback, (list, tuple)) else [callback]
        if self.verbose:
            callbacks.append(_EpisodeLine())
        if total_timesteps is None:
            self.trainer.episodes = self.trainer.episode + episodes
            if progress or progress_bar:
                callbacks.append(ProgressBar(self.algo))
        else:  # every episode has a step: the step limit stops the run before this many episodes
            limit = _StepLimit(self.trainer.total_steps + total_timesteps, self.algo, progress or progress_bar)
            self.trainer.episodes = self.trainer.episode + total_timesteps
            callbacks.append(limit)
        self.trainer.callbacks = callbacks
        self.trainer.run()
        return self

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """The action for one observation (9,) or a batch (N, 9), as stable-baselines3 returns it:
        ``(action, None)``, in the action space's dtype (float32 for the berthing env); ``state`` and
        ``episode_start`` are stable-baselines3's (no recurrent policy: ignored). ``deterministic=False``
        adds the exploration noise N(0, sigma^2 I), clipped."""
        obs = real_array(observation, "observation", np.float32)
        size = self.learner.task.obs_dim
        if obs.ndim == 0 or obs.shape[-1] != size:
            raise UserError(f"observation must be {size} numbers (one observation) or of shape (N, {size}) (a batch), "
                            f"got shape {obs.shape}")
        with torch.no_grad():
            action = self.learner.actor(torch.from_numpy(obs)).numpy().astype(np.float64)
        if not deterministic:
            action = np.clip(action + self.trainer.rng.normal(0.0, self.config.sigma, action.shape), -1.0, 1.0)
        return action.astype(_action_dtype(self.env)), None

    def evaluate(self, episodes: int = 1, env: Any = None) -> dict[str, Any]:
        """``berth eval``'s JSON for ``episodes`` deterministic test episodes on ``env`` (default the
        model's), seeded as ``berth eval`` seeds them."""
        from rlfd.evaluation.evaluate import check_episodes, summarise
        from rlfd.envs.episode import run_episode

        check_episodes(episodes)
        env = self.env if env is None else env
        with torch.no_grad():
            return summarise([run_episode(env, self.learner.actor, seed=self.config.seed + 1000 + i)
                              for i in range(episodes)])

    def save(self, path: str | os.PathLike) -> Path:
        """Write a run directory (``config.json`` and ``checkpoints/last.pt``, everything to continue;
        a slim model its actor snapshot), or, for a path ending in ``.zip``, one zip file of it."""
        if os.fspath(path) == "":  # Path("") is the current folder (docs/reliability.md, empty arguments)
            raise UserError("the path to save the model to is empty (give a run directory or a .zip)")
        path = Path(path)
        if self._unrecorded is not None:
            raise UserError(f"{path}: cannot save: the env's {self._unrecorded} is not in a run's config.json, "
                            "so berth eval would test another env; build the env without it")
        if self.edited is not None:  # saved, its checkpoint would carry the edited settings and train on
            raise UserError(f"{path}: cannot save: {self.edited}")
        _check_save_target(path)
        try:
            with new_folder(path if path.suffix != ".zip" else path.parent), \
                    scratch_folder(temporary_prefix(path), dir=path.parent, suffix=TEMP_SUFFIX) as scratch:
                run = self._write_run(Path(scratch))  # whole, beside its target, before anything is renamed
                members = sorted(p for p in run.rglob("*") if p.is_file())
                if path.suffix != ".zip":
                    for member in members:  # config.json and the checkpoint renamed over their files together
                        target = path / member.relative_to(run)
                        target.parent.mkdir(exist_ok=True)
                        os.replace(member, target)
                    return path
                with atomic_output(path) as tmp:
                    write_zip(tmp, [(member.relative_to(run).as_posix(), member) for member in members])
        except OSError as exc:
            raise UserError(f"{path}: cannot write the model ({exc.strerror})") from None
        return path

    def _write_run(self, folder: Path) -> Path:
        (folder / "checkpoints").mkdir(parents=True, exist_ok=True)
        self.config.episodes = max(1, self.trainer.episode)
        self.config.save(folder / "config.json")
        if self.slim is not None:
            save_actor(folder / "checkpoints" / f"actor_ep{self.trainer.episode:05d}.pt", self.learner.actor)
        else:
            save_checkpoint(folder / LAST, {"config": self.config.to_dict(), **self.trainer.state()})
        return folder

    @classmethod
    def load(cls, path: str | os.PathLike, env: Any = None) -> Model:
        """The model saved in ``path`` (a run directory of :meth:`save` or ``berth train``, or a ``.zip``
        of :meth:`save`) on ``env``; without ``env``, the env the run's config describes (its case,
        harbor, backend ...). A run with ``checkpoints/last.pt`` continues bit for bit; a slim run
        (its newest actor snapshot only, as the shipped ``examples/pretrained``) predicts and evaluates."""
        from rlfd.envs.factory import make_env

        path = Path(path)
        with _run_folder(path) as run:
            config = load_run_config(run)
            model_class = MODELS[config.algo]
            if cls is not Model and model_class is not cls:
                raise UserError(f"{path}: holds a {config.algo} run, not {cls.algo}; load it with {model_class.__name__}.load")
            settings = {k: v for k, v in config.to_dict().items() if k not in ("algo", "seed")}
            if env is None:
                env = make_env(config, training=True)
            fixed, _ = env_fields(env)
            if fixed is not None:  # the run's description of its env must fit this one (case and backend may differ)
                _check_agrees({k: v for k, v in fixed.items() if k not in ANY_ENV_FIELDS}, settings, f"{path / 'config.json'}")
                settings = {k: v for k, v in settings.items() if k not in ENV_FIELDS}
            model = model_class(env, seed=config.seed, **settings)
            if (run / LAST).is_file():
                from rlfd.training.train import load_trainer_state
                ckpt = load_checkpoint(run / LAST)
                try:  # it predicts and evaluates with config.json's env; to train on it must be the checkpoint's
                    check_trained_config(ckpt, config, path / LAST, path / "config.json")
                except UserError as exc:
                    model.edited = str(exc)
                load_trainer_state(model.trainer, ckpt, path / LAST)
            else:
                snapshot, state, episode = final_actor_state(run)
                check_actor_widths(state, config, path / snapshot.relative_to(run), path / "config.json")
                fit_actor(model.learner.actor, state, path / snapshot.relative_to(run))
                model.trainer.episode, model.slim = episode, str(path)
        return model


def _check_save_target(path: Path) -> None:
    """A save neither lands inside a run directory nor mixes into a folder holding anything but an earlier
    save (a berth train run's metrics.csv, evaluations.csv ...): UserError naming the path."""
    check_not_inside_a_run(path, "save the model")
    if path.suffix == ".zip" or not path.is_dir():
        return
    for member in path.rglob("*"):
        name = member.relative_to(path).as_posix()
        if member.is_file() and not ZIP_MEMBERS.fullmatch(name) and not member.name.endswith(TEMP_SUFFIX):
            raise UserError(f"{path}: holds {name}, which a saved model does not: save into a new folder "
                            "(or over an earlier save)")


def env_fields(env: Any) -> tuple[dict[str, Any] | None, str | None]:
    """(the run config's fields a BerthingEnv fixes, the first thing of it that no field records, or
    None); (None, None) for another env of the protocol."""
    from rlfd.envs.berthing import BerthingEnv

    unwrapped = getattr(env, "unwrapped", env)
    if not isinstance(unwrapped, BerthingEnv):
        return None, None
    task = unwrapped.task
    fixed = {"case": unwrapped.case, "harbor": unwrapped.harbor_file, "backend": unwrapped.backend_name,
             "disturbance": _disturbance_text(unwrapped), "limit_handling": unwrapped.limit_handling,
             "governor_margin": unwrapped.governor_margin, "governor_estimate": unwrapped.governor_estimate,
             **{name: getattr(task, name) for name in TASK_SETTINGS}}
    return fixed, _unrecorded(unwrapped)


def _unrecorded(env: Any) -> str | None:
    """What of a BerthingEnv a run's config has no field for (make_env would build it without it), or None."""
    from rlfd.task import task_from_harbor

    if env.harbor_file is None and env.harbor.to_dict() != paper_harbor().to_dict():
        return f"harbour {env.harbor.name!r} (built in Python: pass harbor=FILE, its file)"
    expected = replace(task_from_harbor(env.harbor), **{name: getattr(env.task, name) for name in TASK_SETTINGS})
    changed = [f.name for f in fields(expected) if getattr(expected, f.name) != getattr(env.task, f.name)]
    if changed:
        return f"task ({', '.join(changed)} other than its harbour's)"
    if np.any(env.disturbance != 0.0):
        return f"constant disturbance {env.disturbance.tolist()} (use environment=, a current and wind spec)"
    if not np.array_equal(env._start, np.asarray(env.harbor.start_state(env.case), dtype=float)):
        return f"start_state (not its harbour's start case {env.case})"
    if env.vessel != PAPER_VESSEL:
        return "vessel parameters (not the paper's)"
    if env.hull != PAPER_HULL:
        return "hull (not the paper's)"
    return None


def _disturbance_text(env: Any) -> str | None:
    """The env's current and wind (or disturbance FMU, by its absolute path) as a run config's
    ``disturbance``; None when it is its harbour's own (or none)."""
    from fmu.environment.environment_fmu import EnvironmentFMU

    spec = env.environment
    if spec is None or spec is env.harbor.environment:
        return None
    data = spec.to_dict()
    if isinstance(spec, EnvironmentFMU):
        data["fmu"] = str(Path(spec.path).resolve())
    return json.dumps(data, sort_keys=True)


def _check_agrees(fixed: dict[str, Any], settings: dict[str, Any], source: str) -> None:
    """UserError naming the first setting of ``settings`` (said by ``source``) that the env contradicts."""
    for name, value in fixed.items():
        if name in settings and not _same(name, value, settings[name]):
            raise UserError(f"the env has {name} {value!r}, not {settings[name]!r} ({source}): build the env "
                            "with the same", field=name)


def _same(name: str, ours: Any, theirs: Any) -> bool:
    """Equal settings; harbours by their content (the paper's file is the paper harbour), disturbances as JSON."""
    from fmu.harbor.harbor import resolve_harbor

    if ours == theirs:
        return True
    if name == "harbor" and isinstance(theirs, (str, type(None))):
        try:
            return resolve_harbor(ours).to_dict() == resolve_harbor(theirs).to_dict()
        except UserError:
            return False
    if name == "disturbance" and isinstance(theirs, str) and ours is not None:
        return json.loads(ours) == json.loads(theirs)
    return False


def _protocol_defaults(unwrapped: Any) -> dict[str, Any]:
    """Config defaults read from an env of the protocol that is not a BerthingEnv (where it has them)."""
    task = getattr(unwrapped, "task", None)
    names = ("case", "limit_handling", "governor_margin", "governor_estimate")
    return {**{n: getattr(unwrapped, n) for n in names if hasattr(unwrapped, n)},
            **({"backend": unwrapped.backend_name} if hasattr(unwrapped, "backend_name") else {}),
            **{n: getattr(task, n) for n in ("moor_at_berth", "observe_drift") if hasattr(task, n)}}


def _with_learning_rate(settings: dict[str, Any], learning_rate: Any) -> dict[str, Any]:
    """``settings`` with stable-baselines3's ``learning_rate`` as the config's ``lr``."""
    if learning_rate is None:
        return settings
    if callable(learning_rate):
        raise UserError("learning_rate: a schedule is not supported, give a number (the config's lr)", field="learning_rate")
    if "lr" in settings and settings["lr"] != learning_rate:
        raise UserError(f"learning_rate and lr name the same setting; got {learning_rate!r} and {settings['lr']!r}",
                        field="learning_rate")
    return {**settings, "lr": learning_rate}


def _action_dtype(env: Any) -> np.dtype:
    """The dtype of the env's action space when it is a floating one, else float32 (the actor's)."""
    dtype = np.dtype(getattr(getattr(env, "action_space", None), "dtype", None) or np.float32)
    return dtype if np.issubdtype(dtype, np.floating) else np.dtype(np.float32)


@contextmanager
def _run_folder(path: Path) -> Iterator[Path]:
    """``path`` itself, or a ``.zip`` of :meth:`Model.save` unpacked into a temporary folder (only the
    files a saved model holds; anything else is a one-line UserError naming it)."""
    if path.suffix != ".zip":
        yield path
        return
    if not path.is_file():
        raise UserError(f"{path}: no such file")
    with scratch_folder("berth-model-") as scratch:
        try:
            with zipfile.ZipFile(path) as archive:
                members = archive.infolist()
                if "config.json" not in {info.filename for info in members}:
                    raise UserError(f"{path}: no config.json inside: not a zip file of a saved model")
                for info in members:
                    if not ZIP_MEMBERS.fullmatch(info.filename):
                        raise UserError(f"{path}: {info.filename!r}: not a file of a saved model "
                                        "(config.json, checkpoints/last.pt, checkpoints/actor_epNNNNN.pt)")
                if sum(info.file_size for info in members) > MAX_ZIP_BYTES:
                    raise UserError(f"{path}: unpacks to more than {MAX_ZIP_BYTES >> 30} GiB: not a saved model")
                archive.extractall(scratch)
        except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, zlib.error) as exc:  # zlib: a damaged deflate stream
            raise UserError(f"{path}: not a zip file of a saved model ({exc})") from None
        except OSError as exc:
            raise UserError(f"{path}: cannot read the model ({exc.strerror})") from None
        yield Path(scratch)


class _EpisodeLine(BaseCallback):
    """``verbose=1``: one line per episode on stdout."""

    def on_episode_end(self, trainer: Trainer, result: EpisodeResult) -> None:
        print(f"episode {result.episode}: return {result.ret:.1f}, {result.steps} steps "
              f"({result.total_steps} in all), success {result.success}, final distance {result.final_distance:.2f} m",
              flush=True)


class _StepLimit(ProgressBar):
    """``learn(total_timesteps=...)``: stops after the episode that reaches ``target`` steps; a bar over steps."""

    def __init__(self, target: int, desc: str, bar: bool) -> None:
        super().__init__(desc)
        self.target, self.show = target, bar

    def on_train_start(self, trainer: Trainer) -> None:
        if self.show:
            from tqdm import tqdm

            self.bar = tqdm(total=self.target, initial=trainer.total_steps, desc=self.desc, unit="step",
                            file=sys.stderr, dynamic_ncols=True)

    def on_episode_end(self, trainer: Trainer, result: EpisodeResult) -> bool:
        if self.bar is not None:
            self.bar.update(result.steps)
            self.bar.set_postfix(ret=f"{result.ret:.1f}", succ=f"{np.mean(trainer.recent):.2f}")
        return trainer.total_steps < self.target


class SGAC(Model):
    """SGAC (Algorithm 3): the agent acts, MPBE labels every visited state, a dual variable enforces imitation."""

    algo = "sgac"


class MPDDPG(Model):
    """Plain MP-DDPG: MPBE acts, DDPG learns from its transitions."""

    algo = "mpddpg"


class MPDDPGSMBC(Model):
    """MP-DDPG with stochastic mixing and behaviour cloning (Algorithm 2)."""

    algo = "mpddpg-smbc"


class TD3(Model):
    """TD3 (Fujimoto et al.), the baseline; needs only the gymnasium API."""

    algo = "td3"


MODELS: dict[str, type[Model]] = {m.algo: m for m in (SGAC, MPDDPG, MPDDPGSMBC, TD3)}
