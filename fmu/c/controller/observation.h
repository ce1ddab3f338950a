/* The controller's observation: the task core's (fmu/task.py, fmu.task.observe; docs/export.md).
 *
 * Nothing here is a copy of a task constant: the layout sizes (OBS_DIM, OBS_AFFINE, OBS_HEADING),
 * the offsets and scales, the clip OBS_BOUND and the float32 rounding OBS_ROUND_TO_FLOAT32 are
 * written into policy_weights.h by rlfd/export.py from fmu.task.observation_c_defines. The
 * arithmetic is the Python one, in double:
 *   obs[i] = (s[i] - OBS_OFFSET[i]) / OBS_SCALE[i] for i < OBS_AFFINE,
 *   then sin and cos of s[OBS_HEADING], then the previous action,
 *   then, with OBS_DRIFT (a run trained with observe_drift), drift[i] / OBS_DRIFT_SCALE[i]: the
 *   disturbance that explains the last step (fmu.task.drift_features; estimate.h), 0 before the first;
 * each entry clipped to +-OBS_BOUND and rounded to float32 like the environment does before the
 * torch actor. tests/test_task_core.py compiles this header and checks it equals fmu.task.observe.
 *
 * Include after policy_weights.h.
 */
#ifndef CONTROLLER_OBSERVATION_H
#define CONTROLLER_OBSERVATION_H

#include <math.h>

#if OBS_DIM != OBS_AFFINE + 2 + 2 + OBS_DRIFT
#error "the observation is OBS_AFFINE scaled state entries, sin and cos of the heading, the previous action and OBS_DRIFT drift entries"
#endif

static double clip(double x, double low, double high) {
    return x < low ? low : (x > high ? high : x);
}

/* fmu.task.observe of state s (6 numbers), previous action prev (2 numbers) and, with OBS_DRIFT, the
 * disturbance estimate drift (OBS_DRIFT numbers in N, N, N m; NULL: none yet, zeros). */
static void observe(const double s[], const double prev[2], const double *drift, double obs[OBS_DIM]) {
    double raw[OBS_DIM];
    for (int i = 0; i < OBS_AFFINE; i++) raw[i] = (s[i] - OBS_OFFSET[i]) / OBS_SCALE[i];
    raw[OBS_AFFINE] = sin(s[OBS_HEADING]);
    raw[OBS_AFFINE + 1] = cos(s[OBS_HEADING]);
    raw[OBS_AFFINE + 2] = prev[0];
    raw[OBS_AFFINE + 3] = prev[1];
#if OBS_DRIFT
    for (int i = 0; i < OBS_DRIFT; i++) raw[OBS_AFFINE + 4 + i] = drift ? drift[i] / OBS_DRIFT_SCALE[i] : 0.0;
#else
    (void)drift;
#endif
    for (int i = 0; i < OBS_DIM; i++) {
        const double clipped = clip(raw[i], -OBS_BOUND, OBS_BOUND);
        obs[i] = OBS_ROUND_TO_FLOAT32 ? (double)(float)clipped : clipped;
    }
}

#endif
