/* The paper's underactuated vessel, eq. (1)-(5): 3-DOF surge/sway/yaw with diagonal inertia and
 * linear damping. The outputs u, v, r, X, Y, psi are the state (no direct feedthrough); doStep
 * advances by dt in n = ceil(dt / h) equal internal steps of forward Euler or classical RK4.
 * psi is not wrapped. The arithmetic follows fmu/twin.py operation by operation.
 */
#include <math.h>

#include "model.h"

enum { EULER = 0, RK4 = 1 };

static void read_state(const ModelVariables *v, double s[N_STATES]) {
    s[0] = v->u; s[1] = v->v; s[2] = v->r; s[3] = v->X; s[4] = v->Y; s[5] = v->psi;
}

static void write_state(ModelVariables *v, const double s[N_STATES]) {
    v->u = s[0]; v->v = s[1]; v->r = s[2]; v->X = s[3]; v->Y = s[4]; v->psi = s[5];
}

/* Right-hand side of the continuous model. */
static void derivatives(const ModelVariables *p, const double s[N_STATES], double ds[N_STATES]) {
    const double u = s[0], v = s[1], r = s[2], psi = s[5];
    const double c = cos(psi), sn = sin(psi);
    ds[0] = (p->m22 * v * r - p->d11 * u + p->tau_u + p->tau_d_u) / p->m11;  /* eq. (3), (4): surge */
    ds[1] = (-p->m11 * u * r - p->d22 * v + p->tau_d_v) / p->m22;  /* sway */
    ds[2] = ((p->m11 - p->m22) * u * v - p->d33 * r + p->tau_r + p->tau_d_r) / p->m33;  /* yaw */
    ds[3] = c * u - sn * v;  /* eq. (1), (2) */
    ds[4] = sn * u + c * v;
    ds[5] = r;
}

static void euler_step(const ModelVariables *p, double s[N_STATES], double step) {
    double k1[N_STATES];
    derivatives(p, s, k1);
    for (int i = 0; i < N_STATES; i++) s[i] = s[i] + step * k1[i];  /* eq. (5) when step = 1 */
}

static void rk4_step(const ModelVariables *p, double s[N_STATES], double step) {
    double k1[N_STATES], k2[N_STATES], k3[N_STATES], k4[N_STATES], x[N_STATES];
    derivatives(p, s, k1);
    for (int i = 0; i < N_STATES; i++) x[i] = s[i] + 0.5 * step * k1[i];
    derivatives(p, x, k2);
    for (int i = 0; i < N_STATES; i++) x[i] = s[i] + 0.5 * step * k2[i];
    derivatives(p, x, k3);
    for (int i = 0; i < N_STATES; i++) x[i] = s[i] + step * k3[i];
    derivatives(p, x, k4);
    for (int i = 0; i < N_STATES; i++) s[i] = s[i] + (step / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

void model_reset(ModelInstance *comp) {
    comp->d.internal.internal_steps = 0;
}

fmi2Status model_exit_initialization(ModelInstance *comp) {
    const ModelVariables *v = &comp->d.v;
    const struct { const char *name; double value; } positive[] = {
        {"m11", v->m11}, {"m22", v->m22}, {"m33", v->m33}, {"h", v->h},
    };
    for (size_t i = 0; i < sizeof positive / sizeof positive[0]; i++) {
        if (!(positive[i].value > 0.0)) {
            fmu_error(comp, "fmi2ExitInitializationMode: parameter %s = %g must be positive", positive[i].name, positive[i].value);
            return fmi2Error;
        }
    }
    if (v->integrator != EULER && v->integrator != RK4) {
        fmu_error(comp, "fmi2ExitInitializationMode: integrator = %d must be 0 (Euler) or 1 (RK4)", v->integrator);
        return fmi2Error;
    }
    comp->d.internal.internal_steps = 0;
    return fmi2OK;
}

fmi2Status model_calculate_outputs(ModelInstance *comp) {
    (void)comp; /* the outputs are the state: nothing depends on the inputs directly */
    return fmi2OK;
}

fmi2Status model_do_step(ModelInstance *comp, double t, double dt) {
    ModelVariables *v = &comp->d.v;
    const double n_steps = ceil(dt / v->h - 1e-12);  /* same rule as fmu/twin.py integrate() */
    if (!(n_steps <= (double)MAX_INTERNAL_STEPS)) {
        fmu_error(comp, "fmi2DoStep: dt = %g with h = %g needs more than %ld internal steps", dt, v->h, MAX_INTERNAL_STEPS);
        return fmi2Error;
    }
    const long n = n_steps < 1.0 ? 1 : (long)n_steps;
    const double step = dt / (double)n;
    double s[N_STATES];
    read_state(v, s);
    for (long k = 0; k < n; k++) {
        if (v->integrator == RK4) rk4_step(v, s, step);
        else euler_step(v, s, step);
    }
    for (int i = 0; i < N_STATES; i++) {
        if (!isfinite(s[i])) {
            fmu_error(comp, "fmi2DoStep: the state became non-finite in the step from t = %g", t);
            return fmi2Error;
        }
    }
    write_state(v, s);
    comp->d.internal.internal_steps += (unsigned long long)n;
    fmu_debug(comp, "fmi2DoStep: t = %g, dt = %g: %ld internal steps of %.17g s", t, dt, n, step);
    return fmi2OK;
}
