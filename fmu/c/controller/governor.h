/* The rate governor of the controller's action path: the task core's fmu.task.govern in C
 * (docs/export.md; the limits: docs/conventions.md). Compiled in when the run trained with it
 * (CONTROLLER_GOVERNOR 1 in the generated policy_weights.h).
 *
 * With the hull's eq. (5) one step of governor_step seconds ahead, r' = r + step (free + tau_r) / m33
 * where free = (m11 - m22) u v - d33 r; tau_r is capped so that |r'| <= yaw_rate_cap and then
 * saturated at +-tau_r_max again. The thrust passes unchanged. tests/test_limit_handling.py checks
 * this equals fmu.task.govern. With CONTROLLER_GOVERNOR_ESTIMATE the prediction adds the yaw moment
 * that explained the last step (estimate.h; model.c keeps that step).
 *
 * Include after observation.h (clip).
 */
#ifndef CONTROLLER_GOVERNOR_H
#define CONTROLLER_GOVERNOR_H

#include <math.h>

/* yaw_disturbance: NULL, or the yaw moment tau_d_r (N m) the prediction adds (fmu.task.govern's argument).
 * A non-finite bound (a NaN estimate, say) gives NaN, as numpy's maximum/minimum do, never the ungoverned tau_r. */
static double govern_yaw_moment(double tau_r, const double s[6], double m11, double m22, double m33, double d33,
                                double cap, double step, double tau_r_max, const double *yaw_disturbance) {
    const double u = s[0], v = s[1], r = s[2];
    double free = (m11 - m22) * u * v - d33 * r; /* eq. (4) without tau_r */
    if (yaw_disturbance) free = free + *yaw_disturbance;
    const double lo = m33 * (-cap - r) / step - free;
    const double hi = m33 * (cap - r) / step - free;
    if (isnan(lo) || isnan(hi)) return NAN;
    return clip(tau_r < lo ? lo : (tau_r > hi ? hi : tau_r), -tau_r_max, tau_r_max);
}

#endif
