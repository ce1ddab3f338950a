"""One typed configuration per learner, sharing a common base, saved beside a run as ``config.json``.

``TrainConfig`` holds what every learner shares; ``TD3Config``, ``SGACConfig``, ``MPDDPGConfig`` and
``MPDDPGSMBCConfig`` add their own settings (``CONFIGS`` maps ``algo`` to them). Paper values (section 5) are marked *paper*; the values the paper leaves open are *open* and
their evidence is in ``docs/hyperparameters.md``. Every field whose metadata carries ``flag``
becomes a ``berth train`` override (``--batch-size 128`` ...), so the CLI and this file never drift.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

from fmu.errors import UserError
from fmu.files import atomic_write, read_json
from fmu.task import MAX_SEED, TERMINATION_PENALTY
from fmu.limits import GOVERNOR_MARGIN, LIMIT_HANDLING

_ABSENT = object()  # a setting another learner's config does not have (TrainConfig.differing)

ALGOS = ("sgac", "mpddpg", "mpddpg-smbc", "td3")
BACKENDS = ("fmu", "twin")
MODELS = ("learned", "known", "greybox", "ensemble")
MPBE_OPTIMIZERS = ("shooting", "cem", "mppi", "nmpc")  # MPBE's optimisers (rlfd.mpbe.mpbe; here because this module imports no torch)
# config.json of a run made before a field existed: the value it ran with (not today's default)
LEGACY_DEFAULTS: dict[str, Any] = {"limit_handling": "none",  # (no run trained with cem before mpbe_warm_start)
                                  "mpbe_optimizer": "shooting"}  # the paper's random shooting, the default until 2026-12-25
# config.json beside the settings: the SHA-256 of the harbour's content when the run started (docs/training.md,
# "Resuming"); a run written before it has none, and nothing is checked
HARBOR_DIGEST = "harbor_sha256"
LAMBDA_MODES = ("dual", "fixed")
STARTS = ("case", "approach")  # rlfd.envs.berthing.STARTS (here because this module imports no torch)
MAX_BUFFER = 20_000_000  # transitions: about 2 GB with the expert labels
MAX_ROLLOUT = 1_000_000  # MPBE's M x H predicted states per environment step
MAX_TEST_EPISODES = 100_000  # of one call (berth eval --episodes, --starts N, robustness cells): about 3 h on one core
MAX_INT = 2**63 - 1  # an integer setting: what config.json's reader takes back (fmu.parsing.MAX_JSON_INT_DIGITS)
MAX_FLOAT = 3.4028234663852886e38  # a number setting: np.finfo(np.float32).max, the buffers and networks hold float32
ACTOR_HIDDEN = (30,)  # the actor's hidden widths, the paper's 1 x 30 (section 5; rlfd.networks.nets.make_actor)
MAX_ACTOR_WIDTH = 4096  # units of one hidden layer of the actor
MAX_ACTOR_LAYERS = 4  # hidden layers of the actor


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


class ConfigError(UserError):
    """A bad setting: ``field`` and ``reason``, shown as ``field: reason``; the CLI shows the flag
    of the field instead (``--batch-size: ...``), a reader prefixes its file."""

    def __init__(self, field_name: str, reason: str) -> None:
        super().__init__(reason, field=field_name)
        self.reason = str(self.args[0])  # on one line (fmu.errors.one_line)

    def __str__(self) -> str:
        return f"{self.field}: {self.reason}"


def _type_problem(value: Any, annotation: str) -> str | None:
    """Why ``value`` does not fit the field's annotation (``int``, ``float``, ``bool``, ``str``, ``str | None``)."""
    if annotation == "bool":
        return None if isinstance(value, bool) else f"must be true or false, got {value!r}"
    if annotation == "int":
        if not _is_int(value):
            return f"must be an integer, got {value!r}"
        return None if abs(value) <= MAX_INT else f"must be within +-{MAX_INT} (config.json's integers), got {value}"
    if annotation == "float":
        if not (isinstance(value, (int, float)) and not isinstance(value, bool)):
            return f"must be a number, got {value!r}"
        if not math.isfinite(value):
            return f"must be a finite number, got {value!r}"
        return None if abs(value) <= MAX_FLOAT else f"must be within +-{MAX_FLOAT:.4g} (the networks' float32), got {value!r}"
    if annotation == "str":
        return None if isinstance(value, str) else f"must be a string, got {value!r}"
    if annotation == "str | None":
        return None if value is None or isinstance(value, str) else f"must be a string or null, got {value!r}"
    if annotation == "tuple[int, ...]":
        if not isinstance(value, (list, tuple)) or not all(_is_int(v) and abs(v) <= MAX_INT for v in value):
            return f"must be a list of integers, got {value!r}"
        return None
    raise AssertionError(f"no type check for {annotation!r}")


def check_type(name: str, value: Any, annotation: str) -> None:
    """ConfigError naming ``name`` when ``value`` does not fit a setting's ``annotation`` by the settings' own
    rules (``int``: within +-MAX_INT, what config.json's reader takes back): what ``berth train --episodes``
    is checked by, for arguments that are not settings (``Model.learn``'s counts)."""
    problem = _type_problem(value, annotation)
    if problem:
        raise ConfigError(name, problem)


def _arg(default: Any, help: str) -> Any:
    """A run field that ``berth train`` sets from its own arguments (not a --flag override)."""
    return field(default=default, metadata={"help": help})


def _hp(default: Any, help: str, **kw: Any) -> Any:
    """A hyper-parameter field exposed as a CLI override."""
    return field(default=default, metadata={"flag": True, "help": help, **kw})


@dataclass
class TrainConfig:
    """What every learner's run shares: the task, the seed and the settings of the shared machinery
    (networks, replay, exploration, bookkeeping). Each learner has its own subclass (``CONFIGS``);
    build one with :func:`make_config` or the subclass itself. ``config.json`` is its flat dict."""

    algo: str = _arg("sgac", "the learner: sgac, mpddpg, mpddpg-smbc or td3 (--algo)")
    case: int = _arg(1, "the start case of the harbour (--case)")
    harbor: str | None = _arg(None, "the harbour file or a shipped harbour's name (--harbor); null: the paper's")
    episodes: int = _arg(700, "training episodes (--episodes; the paper's 700)")
    seed: int = _arg(0, "seeds every generator of the run (--seed)")
    backend: str = _arg("fmu", "the vessel: fmu (the vessel FMU through the master) or twin (its numpy twin) (--backend)")
    disturbance: str | None = _arg(None, "a current and wind spec as JSON text (--disturbance, docs/cosimulation.md); "
                                   "null: the harbour's own")
    starts: str = _hp("case", "where episodes start: case (every episode from --case, the paper's) or approach (a pose drawn "
                      "per episode from the harbour's approach region, docs/harbor-format.md)", choices=STARTS)
    curriculum: int = _hp(0, "with starts = approach: the training episodes over which start poses widen from near the "
                          "berth (1 m, 30 deg) to the whole region (docs/harbor-format.md, \"A curriculum\"); 0: the "
                          "whole region from the first episode")

    # shared learner settings
    gamma: float = _hp(0.9, "discount factor (paper 0.9)")
    lr: float = _hp(1e-3, "learning rate of actor, critics and model (paper 1e-3)")
    batch_size: int = _hp(256, "minibatch size N (open)")
    tau: float = _hp(0.005, "soft target update rate, eq. (20)/(40) (open; TD3's 0.005)")
    sigma: float = _hp(0.3, "exploration and MPBE noise std, Z ~ N(0, sigma^2 I) (the paper's 1.0 did worse: docs/results/hp_sigma.md)")
    warmup_steps: int = _hp(1000, "environment steps with uniform random agent actions and no updates (open)")
    buffer_size: int = _hp(300_000, "replay capacity in transitions")
    termination_penalty: float = _hp(TERMINATION_PENALTY, "reward of a transition that ends in contact/violation/divergence")
    limit_handling: str = _hp("governor", "how training keeps the operating limits: none (reported only), terminate "
                              "(the termination penalty at the first state beyond one), governor (a rate governor "
                              "in the controller's action path, exported with it)", choices=LIMIT_HANDLING)
    governor_margin: float = _hp(GOVERNOR_MARGIN, "the rate governor holds |r| within this fraction of the yaw-rate limit")
    governor_estimate: bool = _hp(False, "the rate governor adds the yaw moment that explains the last step "
                                  "(a one-step estimate of a current's or wind's tau_d_r), exported with it")
    moor_at_berth: bool = _hp(False, "moor at the first berthed state: the lines hold the ship there until T "
                              "(docs/robustness.md, \"Mooring\"); off: the paper's task, berthed at T under its own control")
    observe_drift: bool = _hp(False, "observe the drift: the disturbance that explains the last step (3 more observation "
                              "numbers, held over MPBE's plans and given to f_hat; docs/robustness.md, \"The drift\")")
    policy_delay: int = _hp(0, "actor and target update every k critic updates; 0 = the algorithm's own (TD3 2, others 1)")
    target_noise: float = _hp(0.2, "TD3/SGAC target policy smoothing std, eq. (39)")
    noise_clip: float = _hp(0.5, "clip c of the target noise Z_c, eq. (39)")
    actor_hidden: tuple[int, ...] = _hp(ACTOR_HIDDEN, "the actor's hidden layers, their widths (berth train "
                                        "--actor-hidden 256,256; a sweep's [256, 256]): ReLU layers before its tanh "
                                        "output (paper 1 x 30, section 5; docs/training.md, \"The actor's width\")",
                                        metavar="W[,W...]")

    # bookkeeping
    eval_every: int = _hp(50, "evaluate the deterministic actor every k episodes")
    eval_episodes: int = _hp(1, "test episodes per evaluation (the task is deterministic)")
    checkpoint_every: int = _hp(10, "write checkpoints/last.pt every k episodes")

    def __post_init__(self) -> None:
        if type(self) is TrainConfig:
            raise TypeError("TrainConfig is the learners' common base: use make_config(algo, ...) or a learner's config")
        if isinstance(self.actor_hidden, list):  # config.json's and a sweep file's lists: one value, one spelling
            self.actor_hidden = tuple(self.actor_hidden)
        self.validate()

    def validate(self) -> None:
        """Raise :class:`ConfigError` (field and reason) for the first bad value: types first, then
        finiteness, then ranges."""
        for f in fields(self):
            check_type(f.name, getattr(self, f.name), f.type)
        for ok, name, message in self.checks():
            if not ok:
                raise ConfigError(name, message)
        if self.disturbance is not None:
            disturbance_spec(self.disturbance)

    def checks(self) -> list[tuple[bool, str, str]]:
        """(holds, field, reason) of every range rule; subclasses add theirs."""
        return [
            (self.algo == type(self).ALGO, "algo", f"must be {type(self).ALGO!r} for {type(self).__name__}"),
            (self.backend in BACKENDS, "backend", f"must be one of {', '.join(BACKENDS)}"),
            (self.starts in STARTS, "starts", f"must be one of {', '.join(STARTS)}"),
            (self.curriculum >= 0, "curriculum", "must be >= 0 (0: no curriculum)"),
            (self.curriculum == 0 or self.starts == "approach", "curriculum", "needs starts = approach"),
            (0 <= self.seed <= MAX_SEED, "seed", f"must be an integer in [0, {MAX_SEED}] (numpy's seed range)"),
            (self.episodes >= 1, "episodes", "must be >= 1"),
            (0.0 <= self.gamma < 1.0, "gamma", "must be in [0, 1)"),
            (self.lr > 0, "lr", "must be > 0"),
            (self.batch_size >= 1, "batch_size", "must be >= 1"),
            (0.0 < self.tau <= 1.0, "tau", "must be in (0, 1]"),
            (self.sigma > 0, "sigma", "must be > 0"),
            (self.warmup_steps >= 0, "warmup_steps", "must be >= 0"),
            (self.buffer_size >= self.batch_size, "buffer_size", "must be >= batch_size"),
            (self.buffer_size <= MAX_BUFFER, "buffer_size", f"must be <= {MAX_BUFFER:,} (the buffer is allocated up front)"),
            (self.policy_delay >= 0, "policy_delay", "must be >= 0"),
            (1 <= len(self.actor_hidden) <= MAX_ACTOR_LAYERS, "actor_hidden",
             f"must be 1 to {MAX_ACTOR_LAYERS} layer widths, got {len(self.actor_hidden)}"),
            (all(1 <= w <= MAX_ACTOR_WIDTH for w in self.actor_hidden), "actor_hidden",
             f"each width must be in [1, {MAX_ACTOR_WIDTH}], got {','.join(map(str, self.actor_hidden))}"),
            (self.limit_handling in LIMIT_HANDLING, "limit_handling", f"must be one of {', '.join(LIMIT_HANDLING)}"),
            (0.0 < self.governor_margin <= 1.0, "governor_margin", "must be in (0, 1]"),
            (not self.governor_estimate or self.limit_handling == "governor", "governor_estimate",
             "needs limit_handling = governor"),
            (self.eval_every >= 1, "eval_every", "must be >= 1"),
            (1 <= self.eval_episodes <= MAX_TEST_EPISODES, "eval_episodes", f"must be in [1, {MAX_TEST_EPISODES:,}]"),
            (self.checkpoint_every >= 1, "checkpoint_every", "must be >= 1"),
        ]

    ALGO: ClassVar[str] = ""
    DEFAULT_POLICY_DELAY: ClassVar[int] = 1

    @property
    def actor_delay(self) -> int:
        """Critic updates per actor/target update: the learner's own (TD3 2, the paper's 1) unless overridden."""
        return self.policy_delay or self.DEFAULT_POLICY_DELAY

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def differing(self, saved: TrainConfig, allowed: tuple[str, ...] = ("episodes",)) -> list[str]:
        """The settings of this config, but ``allowed``, that ``saved`` holds otherwise (or, another learner's, not); one harbour by two names is one."""
        from fmu.harbor.harbor import same_harbor

        mine, theirs = self.to_dict(), saved.to_dict()
        return [k for k in mine if k not in allowed and mine[k] != theirs.get(k, _ABSENT) and not (k == "harbor" and same_harbor(mine[k], theirs[k]))]

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> TrainConfig:
        """The config of ``data["algo"]`` (default sgac). Fields of other learners are dropped: run
        directories written before the per-learner configs hold every learner's fields."""
        algo = data.get("algo", "sgac")
        if not isinstance(algo, str) or algo not in CONFIGS:  # (a list or object is not a key of CONFIGS either)
            raise UserError(f"{source}: algo: must be one of {', '.join(ALGOS)}, got {algo!r}")
        config = CONFIGS[algo]
        own = {f.name for f in fields(config)}
        unknown = sorted(set(data) - own - ALL_FIELDS - {HARBOR_DIGEST})
        if unknown:
            raise UserError(f"{source}: unknown field(s) {', '.join(unknown)}")
        data = {**LEGACY_DEFAULTS, **data}  # a run written before a field existed ran without it
        try:
            return config(**{k: v for k, v in data.items() if k in own})
        except ConfigError as exc:
            raise UserError(f"{source}: {exc}") from None

    def save(self, path: str | os.PathLike, harbor_sha256: str | None = None) -> None:
        """``config.json``: the settings and, when given, the harbour's digest (:data:`HARBOR_DIGEST`)."""
        record = {HARBOR_DIGEST: harbor_sha256} if harbor_sha256 is not None else {}
        atomic_write(path, json.dumps({**self.to_dict(), **record}, indent=2) + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> TrainConfig:
        path = Path(path)
        if not path.exists():
            raise UserError(f"{path}: no such file (not a run directory?)")
        data = read_json(path, "run configuration", max_bytes=1024 * 1024)
        if not isinstance(data, dict):
            raise UserError(f"{path}: expected a JSON object")
        return TrainConfig.from_dict(data, str(path))


@dataclass
class TD3Config(TrainConfig):
    """TD3 (Fujimoto et al.): only the shared settings; its policy delay is 2."""

    algo: str = "td3"
    ALGO: ClassVar[str] = "td3"
    DEFAULT_POLICY_DELAY: ClassVar[int] = 2


@dataclass
class MPBEConfig(TrainConfig):
    """The learners that consult MPBE (Algorithm 1) and its dynamics model (eq. 22)."""

    sequences: int = _hp(10, "MPBE sequences M (paper 10)")
    horizon: int = _hp(10, "MPBE horizon H (paper 3; 10 chosen on the tuning seeds, docs/results/hp_levers.md)")
    model: str = _hp("learned", "MPBE dynamics: learned f_hat (eq. 22), the known twin (eq. 5 with the vessel's own "
                     "hull), greybox (eq. 5 with M and D fitted by least squares to the replay data) or ensemble (the mean of "
                     "ensemble_size f_hat networks)", choices=MODELS)
    ensemble_size: int = _hp(5, "ensemble: f_hat networks in the ensemble")
    include_actor: bool = _hp(False, "make the noise-free actor sequence one of the M MPBE candidates")
    mpbe_optimizer: str = _hp("cem", "MPBE's optimiser: cem (the cross-entropy method over the noise sequences, "
                              "warm-started; the default since 2026-12-25, chosen on the tuning seeds: "
                              "docs/results/faster-tuning.md), shooting (the paper's random shooting, Algorithm 1), mppi (model predictive path "
                              "integral: the score-weighted mean) or nmpc (the NMPC baseline as the expert, docs/nmpc.md; needs "
                              "model known and casadi)", choices=MPBE_OPTIMIZERS)
    cem_iterations: int = _hp(3, "cem and mppi: rounds of M sequences each (the first is random shooting's): "
                              "iterations x M model rollouts per label")
    cem_elites: int = _hp(3, "cem: the best sequences of a round that the next round's normal is fitted to")
    mppi_temperature: float = _hp(0.5, "mppi: the softmax temperature lambda, in units of the state's score spread (std)")
    nmpc_horizon: int = _hp(30, "nmpc: the NMPC expert's horizon in steps (docs/nmpc.md)")
    nmpc_max_iter: int = _hp(200, "nmpc: IPOPT's iteration cap per label (a capped solve returns its last iterate, docs/nmpc.md)")
    nmpc_drift: bool = _hp(False, "nmpc: the NMPC expert plans with the observed drift, read as a uniform current held "
                           "over its plan (docs/nmpc.md, \"A drift estimate\"); needs observe_drift")
    mpbe_warm_start: bool = _hp(True, "cem and mppi: start each step's search from the previous step's plan, shifted "
                                "by one (within an episode); random shooting is never warmed")
    model_updates: int = _hp(100, "f_hat gradient steps after every episode (open)")
    model_batch: int = _hp(256, "f_hat minibatch size (open)")

    def checks(self) -> list[tuple[bool, str, str]]:
        return super().checks() + [
            (self.model in MODELS, "model", f"must be one of {', '.join(MODELS)}"),
            (self.sequences >= 1, "sequences", "must be >= 1"),
            (self.horizon >= 1, "horizon", "must be >= 1"),
            (self.sequences * self.horizon <= MAX_ROLLOUT, "sequences",
             f"times horizon must be <= {MAX_ROLLOUT:,} (MPBE's rollout per step)"),
            (self.model_updates >= 0, "model_updates", "must be >= 0"),
            (self.model_batch >= 1, "model_batch", "must be >= 1"),
            (self.mpbe_optimizer in MPBE_OPTIMIZERS, "mpbe_optimizer", f"must be one of {', '.join(MPBE_OPTIMIZERS)}"),
            (1 <= self.cem_iterations <= 20, "cem_iterations", "must be in [1, 20]"),
            (1 <= self.cem_elites <= self.sequences, "cem_elites", "must be in [1, sequences]"),
            (self.mppi_temperature > 0, "mppi_temperature", "must be > 0"),
            (2 <= self.nmpc_horizon <= 500, "nmpc_horizon", "must be in [2, 500]"),
            (1 <= self.nmpc_max_iter <= 10_000, "nmpc_max_iter", "must be in [1, 10000]"),
            (1 <= self.ensemble_size <= 50, "ensemble_size", "must be in [1, 50]"),
            (self.mpbe_optimizer != "nmpc" or self.model == "known", "mpbe_optimizer",
             "nmpc plans with the vessel's own model: it needs model = known"),
            (not self.nmpc_drift or self.mpbe_optimizer == "nmpc", "nmpc_drift", "is the nmpc optimiser's: it needs "
             "mpbe_optimizer = nmpc"),
            (not self.nmpc_drift or self.observe_drift, "nmpc_drift", "plans with the observed drift: it needs observe_drift"),
        ]


@dataclass
class SGACConfig(MPBEConfig):
    """SGAC (Algorithm 3): the dual variable of eq. (36) and its ablations."""

    algo: str = "sgac"
    lambda_init: float = _hp(1.0, "initial dual variable lambda (open)")
    zeta: float = _hp(1e-3, "dual step size zeta, eq. (36) (open)")
    epsilon: float = _hp(0.0, "dual tolerance: lambda <- max(0, lambda + zeta (D - epsilon)) (paper 0; "
                         "the labels' own noise keeps D near n/2 = 1, so lambda grows unless epsilon > ~1)")
    lambda_max: float = _hp(0.0, "upper bound of the dual variable lambda (0: unbounded, the paper)")
    lambda_mode: str = _hp("dual", "dual ascent (paper) or fixed lambda normalised by |Q| (TD3+BC)", choices=LAMBDA_MODES)
    bc_alpha: float = _hp(2.5, "fixed mode: actor loss = -alpha Q/mean|Q| + D")
    q_filter: bool = _hp(False, "imitate only where Q1(s, a_E) > Q1(s, mu(s))")
    dagger_after: int = _hp(0, "a DAgger phase after this many episodes: the deterministic actor acts, the expert labels "
                            "every visited state, the actor is fitted to all labels so far (docs/training.md, \"A DAgger "
                            "phase\"); 0: none, SGAC to the end")
    dagger_episodes: int = _hp(20, "DAgger: episodes of one iteration (labels gathered before each fit)")
    dagger_steps: int = _hp(1500, "DAgger: Adam steps of each fit, minibatches of batch_size")
    dagger_lr: float = _hp(1e-4, "DAgger: the fit's learning rate")
    ALGO: ClassVar[str] = "sgac"

    def checks(self) -> list[tuple[bool, str, str]]:
        return super().checks() + [
            (self.lambda_mode in LAMBDA_MODES, "lambda_mode", f"must be one of {', '.join(LAMBDA_MODES)}"),
            (self.lambda_init >= 0, "lambda_init", "must be >= 0"),
            (self.zeta >= 0, "zeta", "must be >= 0"),
            (self.lambda_max >= 0, "lambda_max", "must be >= 0 (0: unbounded, the paper)"),
            (self.lambda_max == 0 or self.lambda_init <= self.lambda_max, "lambda_init", "must be <= lambda_max"),
            (self.dagger_after >= 0, "dagger_after", "must be >= 0 (0: no DAgger phase)"),
            (self.dagger_episodes >= 1, "dagger_episodes", "must be >= 1"),
            (not 0 < self.dagger_after < self.episodes or (self.episodes - self.dagger_after) % max(self.dagger_episodes, 1) == 0,
             "dagger_episodes", f"must divide the DAgger phase's {self.episodes - self.dagger_after} episodes (episodes - "
             "dagger_after): the labels of a last, shorter iteration would never be fitted"),
            (self.dagger_steps >= 1, "dagger_steps", "must be >= 1"),
            (self.dagger_lr > 0, "dagger_lr", "must be > 0"),
        ]


@dataclass
class MPDDPGConfig(MPBEConfig):
    """Plain MP-DDPG: MPBE acts; only the MPBE settings."""

    algo: str = "mpddpg"
    ALGO: ClassVar[str] = "mpddpg"


@dataclass
class MPDDPGSMBCConfig(MPBEConfig):
    """MP-DDPG with stochastic mixing and behaviour cloning (Algorithm 2)."""

    algo: str = "mpddpg-smbc"
    lambda_bc: float = _hp(0.5, "behaviour cloning weight, eq. (31) (paper 0.5)")
    ALGO: ClassVar[str] = "mpddpg-smbc"


CONFIGS: dict[str, type[TrainConfig]] = {c.ALGO: c for c in (SGACConfig, MPDDPGConfig, MPDDPGSMBCConfig, TD3Config)}
ALL_FIELDS = frozenset(f.name for c in CONFIGS.values() for f in fields(c))


def harbor_digest(harbor: str | None) -> str:
    """The SHA-256 of the content of the harbour ``harbor`` (a file, a shipped harbour's name, None: the
    paper's): :meth:`fmu.harbor.harbor.Harbor.sha256`, of what it describes, not of the file's bytes."""
    from fmu.harbor.harbor import resolve_harbor

    return resolve_harbor(harbor).sha256()


def recorded_harbor_digest(path: str | os.PathLike) -> str | None:
    """The harbour digest the run's ``config.json`` at ``path`` records (None: a run from before it had one)."""
    data = read_json(path, "run configuration", max_bytes=1024 * 1024)
    digest = data.get(HARBOR_DIGEST) if isinstance(data, dict) else None
    if digest is not None and not (isinstance(digest, str) and len(digest) == 64
                                   and all(c in "0123456789abcdef" for c in digest)):
        raise UserError(f"{path}: {HARBOR_DIGEST}: must be 64 lower-case hex digits, got {str(digest)[:70]!r}")
    return digest


def check_harbor(path: str | os.PathLike, cfg: TrainConfig, field: str | None = None) -> None:
    """A UserError (naming ``field``, else ``path``) when the run's ``config.json`` at ``path`` records its
    harbour's digest and ``cfg.harbor``'s content no longer has it: the file was edited since the run started,
    and going on (resuming, evaluating, exporting) would mix two tasks silently (docs/training.md, "Resuming")."""
    recorded = recorded_harbor_digest(path)
    if recorded is None or harbor_digest(cfg.harbor) == recorded:
        return
    name = cfg.harbor if cfg.harbor is not None else "the paper's harbour"
    text = f"{name} changed since the run started (its content differs from the run's): restore it, or train a new run in it"
    raise UserError(text if field else f"{path}: {text}", field=field)


def load_run_config(run_dir: str | os.PathLike) -> TrainConfig:
    """``RUN_DIR/config.json``, its harbour checked (:func:`check_harbor`): how a run is read to be used."""
    path = Path(run_dir) / "config.json"
    cfg = TrainConfig.load(path)
    check_harbor(path, cfg)
    return cfg


def disturbance_spec(text: str) -> object:
    """The parsed spec of a ``disturbance`` setting (JSON text: a current and wind, or a disturbance
    FMU by path), or ConfigError naming the field."""
    from fmu.environment.environment_fmu import parse_environment
    from fmu.parsing import parse_json

    try:
        return parse_environment(parse_json(text, "disturbance"), "spec")
    except ConfigError:
        raise
    except UserError as exc:
        raise ConfigError("disturbance", str(exc).removeprefix("disturbance: ")) from None


def disturbance_text(value: str) -> str:
    """``--disturbance SPEC``: JSON text, or the path of a .json file holding it -> canonical JSON text."""
    from fmu.environment.environment_fmu import read_environment

    if value.endswith(".json"):  # a disturbance FMU's relative path starts from the file's folder
        try:
            spec = read_environment(value, "spec")
        except UserError as exc:
            raise ConfigError("disturbance", str(exc)) from None
    else:
        spec = disturbance_spec(value)
    return json.dumps(spec.to_dict(), sort_keys=True)  # type: ignore[attr-defined]


# Named sets of settings (docs/hyperparameters.md, "Presets"): a preset gives the values it names to the learners
# that have them; a setting given beside it wins. "paper": MPBE as the paper's Algorithm 1 has it (random shooting
# over M = 10 noise sequences through the learned f_hat), the settings of docs/results.md's learner rows.
PRESETS: dict[str, dict[str, Any]] = {"paper": {"mpbe_optimizer": "shooting", "sequences": 10, "model": "learned"}}


def preset_settings(algo: str, preset: str) -> dict[str, Any]:
    """The settings preset ``preset`` gives learner ``algo`` (those of its names that are the learner's)."""
    if preset not in PRESETS:
        raise ConfigError("preset", f"must be one of {', '.join(PRESETS)}, got {preset!r}")
    own = {f.name for f in fields(CONFIGS[algo])} if algo in CONFIGS else set()
    return {k: v for k, v in PRESETS[preset].items() if k in own}


def make_config(algo: str = "sgac", *, drop_foreign: bool = False, preset: str | None = None,
                **settings: Any) -> TrainConfig:
    """The config of learner ``algo`` with ``settings`` (over the values of ``preset``, if given). A setting
    that is not this learner's is a ConfigError naming it (and the learners it belongs to), or, with
    ``drop_foreign``, left out when some other learner has it (settings shared by a grid of learners)."""
    if algo not in CONFIGS:
        raise ConfigError("algo", f"must be one of {', '.join(ALGOS)}, got {algo!r}")
    if preset is not None:
        settings = {**preset_settings(algo, preset), **settings}
    config = CONFIGS[algo]
    own = {f.name for f in fields(config)}
    if drop_foreign:
        settings = {k: v for k, v in settings.items() if k in own or k not in ALL_FIELDS}
    for name in settings:
        if name not in own:
            owners = [a for a, c in CONFIGS.items() if name in {f.name for f in fields(c)}]
            reason = f"is a setting of {', '.join(owners)}, not of {algo}" if owners else "is not a setting"
            raise ConfigError(name, reason)
    return config(algo=algo, **settings)


def override_fields() -> list[Any]:
    """The fields exposed as CLI overrides, of every learner, each once (shared ones first)."""
    seen: dict[str, Any] = {}
    for config in CONFIGS.values():
        for f in fields(config):
            if f.metadata.get("flag") and f.name not in seen:
                seen[f.name] = f
    return list(seen.values())


def field_default(name: str) -> Any:
    """The default of setting ``name`` in the first learner config that has it."""
    for config in CONFIGS.values():
        for f in fields(config):
            if f.name == name:
                return f.default
    raise KeyError(name)
