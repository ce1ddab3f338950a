"""usv-berthing learning: the gymnasium berthing environment, MPBE and the RLfD learners.

``import rlfd`` registers ``USVBerthing-v0`` with gymnasium and imports no torch; the learning
modules (``rlfd.nets``, ``rlfd.algos`` ...) import it when used.
"""

import gymnasium

gymnasium.register(id="USVBerthing-v0", entry_point="rlfd.envs.berthing:BerthingEnv")

__version__ = "0.1.0"
