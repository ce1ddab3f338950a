"""The four learners over shared machinery (``rlfd.algos.base``); ``make_learner`` picks one by name."""

from __future__ import annotations

from rlfd.algos.base import Learner
from rlfd.algos.mpddpg import MPDDPG, MPDDPGSMBC
from rlfd.algos.sgac import SGAC
from rlfd.algos.td3 import TD3

LEARNERS: dict[str, type[Learner]] = {cls.name: cls for cls in (SGAC, MPDDPG, MPDDPGSMBC, TD3)}


def make_learner(cfg, task, terminates=None, known_model=None, harbor=None) -> Learner:
    """The learner ``cfg.algo``; ``harbor`` (its geometry) only for MPBE's nmpc optimiser."""
    return LEARNERS[cfg.algo](cfg, task, terminates, known_model, harbor)
