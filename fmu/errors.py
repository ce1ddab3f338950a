"""Exceptions at the boundary: mistakes a user can fix, and errors an FMU reports."""

from __future__ import annotations


class UserError(Exception):
    """A user's mistake: the CLI prints it as one line on stderr and exits with status 2.

    The message names the file, element or flag at fault, e.g. ``harbor.json: obstacle 'pier': polygon intersects itself``.
    """


class FMUError(UserError):
    """An FMU returned fmi2Error or fmi2Fatal: names the component, the simulation time and the
    message the FMU logged. A UserError, because its cause is the model or its settings (a bad
    parameter, start value or input), so the CLI reports it in one line.
    """

    def __init__(self, component: str, time: float | None, message: str) -> None:
        self.component, self.time, self.message = component, time, message
        where = "" if time is None else f" at t={time:g} s"
        super().__init__(f"{component}{where}: {message}")
