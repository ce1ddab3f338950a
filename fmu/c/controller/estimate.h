/* The disturbance that explains the controller's last step: the residual of the vessel's eq. (5)
 * from s_prev, with the action applied over the step, to s (fmu.task.disturbance_estimate and
 * fmu.task.yaw_disturbance_estimate, the same operations in the same order; docs/robustness.md,
 * "The drift" and "The governor's estimate"). Exact, to rounding, for the vessel's Euler step under a
 * disturbance held over the step; 0 up to rounding in still water. The rate governor adds the yaw
 * entry to its prediction (CONTROLLER_GOVERNOR_ESTIMATE); a run trained with observe_drift observes
 * all three (CONTROLLER_OBSERVE_DRIFT, observation.h).
 */
#ifndef CONTROLLER_ESTIMATE_H
#define CONTROLLER_ESTIMATE_H

/* tau_d_r (N m): m33 (r - r_prev) / step minus the still-water yaw moment of eq. (4) at s_prev with tau_r. */
static double yaw_disturbance_estimate(const double s_prev[6], double tau_r, const double s[6], double m11, double m22,
                                       double m33, double d33, double step) {
    const double u = s_prev[0], v = s_prev[1], r = s_prev[2];
    return m33 * (s[2] - r) / step - ((m11 - m22) * u * v - d33 * r + tau_r);
}

/* [tau_d_u, tau_d_v, tau_d_r] (N, N, N m, body frame) into d: M (nu - nu_prev) / step minus the
 * still-water forces of eq. (3)-(4) at s_prev with the applied action (tau_u, tau_r). */
static void disturbance_estimate(const double s_prev[6], const double action[2], const double s[6], double m11,
                                 double m22, double m33, double d11, double d22, double d33, double step, double d[3]) {
    const double u = s_prev[0], v = s_prev[1], r = s_prev[2];
    d[0] = m11 * (s[0] - u) / step - (m22 * v * r - d11 * u + action[0]);
    d[1] = m22 * (s[1] - v) / step - (-m11 * u * r - d22 * v);
    d[2] = yaw_disturbance_estimate(s_prev, action[1], s, m11, m22, m33, d33, step);
}

#endif
