"""The learners from Python, in the manner of stable-baselines3 (docs/training.md).

    from rlfd.api import SGAC
    model = SGAC(env, seed=0, sigma=0.3).learn(700, callback=my_callback)
    action, _ = model.predict(obs)
    model.save("runs/mine")                    # a run directory: berth eval / export / view read it
    model = SGAC.load("runs/mine", env=env)    # continues bit for bit with .learn(...)

``env`` is any environment that follows the learner's protocol (:mod:`rlfd.protocol`; checked
when the model is built). Settings are the fields of the learner's config (:mod:`rlfd.config`).
``learn`` runs :class:`rlfd.trainer.Trainer` with the given callbacks and nothing else: no files
are written unless a callback writes them (``rlfd.callbacks``) or you call :meth:`Model.save`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from fmu.errors import UserError
from fmu.task import GOVERNOR_MARGIN
from rlfd.algos import make_learner
from rlfd.callbacks import ProgressBar
from rlfd.checkpoint import LAST, load_checkpoint, save_checkpoint
from rlfd.config import TrainConfig, make_config
from rlfd.dynamics import KnownModel
from rlfd.protocol import check_env, needs_mpbe
from rlfd.trainer import Trainer, seeded


TASK_SETTINGS = ("moor_at_berth", "observe_drift")  # settings that are fields of the env's BerthTask


class Model:
    """A learner on an env: ``learn``, ``predict``, ``save``, ``load``."""

    algo: ClassVar[str] = ""

    def __init__(self, env: Any, seed: int = 0, **settings: Any) -> None:
        from fmu.harbor import paper_harbor
        from rlfd.mpbe import harbor_rule
        from rlfd.task import task_from_harbor

        if type(self) is Model:
            raise TypeError("build a learner's model: SGAC, MPDDPG, MPDDPGSMBC or TD3")
        unwrapped = getattr(env, "unwrapped", env)
        env_task = getattr(unwrapped, "task", None)
        defaults = {"case": getattr(unwrapped, "case", 1), "backend": getattr(unwrapped, "backend_name", "fmu"),
                    "limit_handling": getattr(unwrapped, "limit_handling", "none"),
                    "governor_margin": getattr(unwrapped, "governor_margin", GOVERNOR_MARGIN),
                    "governor_estimate": getattr(unwrapped, "governor_estimate", False),
                    **{name: bool(getattr(env_task, name, False)) for name in TASK_SETTINGS}}
        self.config: TrainConfig = make_config(self.algo, seed=seed, **{**defaults, **settings})
        check_env(env, self.algo)
        if getattr(unwrapped, "limit_handling", self.config.limit_handling) != self.config.limit_handling:
            raise UserError(f"the env keeps the limits by {unwrapped.limit_handling!r}, the settings say "
                            f"{self.config.limit_handling!r}: build the env with the same", field="limit_handling")
        if self.config.governor_estimate and not hasattr(unwrapped, "yaw_disturbance"):
            raise UserError("the settings ask for the governor's estimate, and the env gives none (no yaw_disturbance): "
                            "build it as USVBerthing-v0 with governor_estimate=True", field="governor_estimate")
        if getattr(unwrapped, "governor_estimate", self.config.governor_estimate) != self.config.governor_estimate:
            raise UserError(f"the env's governor_estimate is {unwrapped.governor_estimate}, the settings say "
                            f"{self.config.governor_estimate}: build the env with the same", field="governor_estimate")
        for name in TASK_SETTINGS:
            if getattr(env_task, name, getattr(self.config, name)) != getattr(self.config, name):
                raise UserError(f"the env's task has {name} {getattr(env_task, name)}, the settings say "
                                f"{getattr(self.config, name)}: build the env with the same task", field=name)
        self.env = env
        task = env_task or task_from_harbor(paper_harbor())
        rule = harbor_rule(unwrapped.harbor) if needs_mpbe(self.algo) else None
        known = KnownModel(unwrapped.vessel) if needs_mpbe(self.algo) else None
        rng = seeded(seed)  # before the learner: its initial weights come from torch's generator
        self.learner = make_learner(self.config, task, rule, known)
        self.trainer = Trainer(self.learner, env, 0, seed, self.config.warmup_steps, rng)

    @property
    def episodes_done(self) -> int:
        return self.trainer.episode

    def learn(self, episodes: int, callback: Any = None, progress: bool = False) -> Model:
        """Train ``episodes`` more episodes; ``callback`` is one callback or a list (``rlfd.callbacks``)."""
        if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 0:
            raise UserError(f"must be a whole number >= 0, got {episodes!r}", field="episodes")
        callbacks = [] if callback is None else list(callback) if isinstance(callback, (list, tuple)) else [callback]
        if progress:
            callbacks.append(ProgressBar(self.algo))
        self.trainer.episodes = self.trainer.episode + episodes
        self.trainer.callbacks = callbacks
        self.trainer.run()
        return self

    def predict(self, observation: Any, deterministic: bool = True) -> tuple[np.ndarray, None]:
        """The action for one observation (9,) or a batch (N, 9), as stable-baselines3 returns it:
        ``(action, None)``; ``deterministic=False`` adds the exploration noise N(0, sigma^2 I), clipped."""
        obs = np.asarray(observation, dtype=np.float32)
        with torch.no_grad():
            action = self.learner.actor(torch.from_numpy(obs)).numpy().astype(np.float64)
        if not deterministic:
            action = np.clip(action + self.trainer.rng.normal(0.0, self.config.sigma, action.shape), -1.0, 1.0)
        return action, None

    def save(self, path: str | os.PathLike) -> Path:
        """Write a run directory: ``config.json`` and ``checkpoints/last.pt`` (everything to continue)."""
        path = Path(path)
        try:
            (path / "checkpoints").mkdir(parents=True, exist_ok=True)
            self.config.episodes = max(1, self.trainer.episode)
            self.config.save(path / "config.json")
            save_checkpoint(path / LAST, {"config": self.config.to_dict(), **self.trainer.state()})
        except OSError as exc:
            raise UserError(f"{path}: cannot write the model ({exc.strerror})") from None
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, env: Any = None) -> Model:
        """The model saved in ``path`` (or a ``berth train`` run directory) on ``env``; without ``env``,
        the env the run's config describes (its case, harbor and backend)."""
        from rlfd.evaluate import make_env

        path = Path(path)
        config = TrainConfig.load(path / "config.json")
        model_class = MODELS[config.algo]
        if cls is not Model and model_class is not cls:
            raise UserError(f"{path}: holds a {config.algo} run, not {cls.algo}; load it with {model_class.__name__}.load")
        settings = {k: v for k, v in config.to_dict().items() if k not in ("algo", "seed")}
        model = model_class(env if env is not None else make_env(config, training=True), seed=config.seed, **settings)
        model.trainer.load_state(load_checkpoint(path / LAST))
        return model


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
