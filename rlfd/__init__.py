"""usv-berthing learning: the gymnasium berthing environment, MPBE and the RLfD learners.

``import rlfd`` registers ``USVBerthing-v0`` with gymnasium and imports no torch; the learning
modules (``rlfd.networks.nets``, ``rlfd.algos`` ...) import it when used.
"""

import gymnasium

from fmu.task import MAX_STEPS

# gymnasium's TimeLimit at the paper's T = 150, where the env truncates on its own (docs/training.md)
gymnasium.register(id="USVBerthing-v0", entry_point="rlfd.envs.berthing:BerthingEnv", max_episode_steps=MAX_STEPS)

__version__ = "0.1.0"
