"""usv-berthing simulation: the vessel FMU (C sources, build, stepping), the co-simulation master,
the pymunk harbor layer, harbor files and the numpy twin. Imports neither torch nor ``rlfd``."""

from fmu.errors import UserError
from fmu.vessel import PAPER_HULL, PAPER_VESSEL, START_CASES, TARGET_STATE, Hull, VesselParams

__all__ = ["UserError", "Hull", "VesselParams", "PAPER_HULL", "PAPER_VESSEL", "START_CASES", "TARGET_STATE"]
