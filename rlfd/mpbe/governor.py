"""MPBE's plan governor: the vessel's rate governor (:func:`fmu.limits.govern`) on the actions MPBE plans,
so that the expert plans what the vessel will be given (docs/training.md, "Keeping the limits")."""

from __future__ import annotations

from fmu.limits import govern


class PlanGovernor:
    """The rate governor (``fmu.limits.govern``) as MPBE's planned actions pass it. With the governor's
    estimate (``governor_estimate``) it adds the env's latest one-step estimate of tau_d_r
    (``yaw_disturbance``, set by the train loop at every step), held over the whole plan: f_hat and
    the twin see no disturbance, and the estimate is the one the vessel's governor applies to the
    planned first action."""

    def __init__(self, limits, params, margin: float) -> None:
        self.limits, self.params, self.margin = limits, params, margin
        self.yaw_disturbance: float | None = None

    def __call__(self, state, action):
        return govern(state, action, self.limits, self.params, self.margin, yaw_disturbance=self.yaw_disturbance)
