/* Berthing controller: the trained actor mu_theta of usv-berthing as an FMU, in one of two variants
 * (CONTROLLER_PREDICTIVE, generated into policy_weights.h by rlfd/export.py; docs/export.md):
 *
 * - predictive (1, the default): no direct feedthrough. doStep from t_{k-1} to t_k predicts s_k from
 *   its inputs s_{k-1} and the action a_{k-1} it output, with the vessel's own discrete model
 *   (eq. (5): ../common/vessel_dynamics.h, hull parameters m11 ... d33, h, integrator), and outputs
 *   a_k = mu(s_hat_k, a_{k-1}), computed once per communication point. The first output,
 *   a_0 = mu(s_0, a_{-1}), comes from the inputs given before fmi2ExitInitializationMode. Under the
 *   vessel's dynamics s_hat_k = s_k, so the loop is the delay-free loop in any master algorithm.
 *   A master that gives no inputs before then (fmpy's simulate_ssp, whose connections start at zero)
 *   gets zero thrust until it passes a state: at exitInitializationMode, and at the first doStep
 *   when the inputs are still all zero (then the vessel was given zero thrust, not a real state).
 * - feedthrough (0): outputs mu(s, a_prev) of the current inputs.
 *
 * In both, the previous action is the action output: doStep makes the current output the previous
 * action, and outputs are recalculated only when inputs are set, never with a previous action that
 * was updated in the same step.
 *
 * With CONTROLLER_GOVERNOR (a run trained with the rate governor), tau_r then passes the governor
 * of governor.h: capped so that eq. (5) one governor_step ahead keeps |r| within yaw_rate_cap. With
 * CONTROLLER_GOVERNOR_ESTIMATE the governor's prediction adds the yaw moment that explained the
 * last step (a current's or wind's tau_d_r, governor.h): the feedthrough variant estimates it from
 * the state and action of the last doStep and its inputs, as the env does (rlfd.envs.berthing); the
 * predictive one, which sees s_{k-1} when it computes a_k, from the step before (one step older)
 * and adds it to its predictor too. The feedthrough variant has none before its first doStep, the
 * predictive one none for a_0 and a_1. The estimate assumes each doStep gives the state its action
 * led to: a master that sets unchanged inputs again after a doStep gets an estimate over a
 * zero-length step (ours and fmpy's do not).
 *
 * With CONTROLLER_OBSERVE_DRIFT (a run trained with observe_drift) the observation ends in the
 * disturbance that explains the last step, all three of tau_d_u, tau_d_v, tau_d_r (estimate.h, the
 * same last step): the feedthrough variant's over the step into its inputs, as the env does; the
 * predictive one's one step older, which its eq. (5) prediction then adds in full. Zero until there
 * is a step to explain, as at the env's reset.
 *
 * mu(s, a_prev) = clip(actor(obs), +-tau_max) with obs the 9 numbers of the task core's
 * observation (fmu.task.observe, docs/export.md): [u/s_u, v/s_v, r/s_r, (X - X_F)/s_p,
 * (Y - Y_F)/s_p, sin psi, cos psi, prev tau_u, prev tau_r] (and the drift's 3), clipped to +-OBS_BOUND and rounded to
 * float32 like the environment does before the torch actor; observation.h computes it with the
 * constants rlfd/export.py writes into policy_weights.h from fmu/task.py. The network (any stack
 * of dense layers, sizes, weights and activations from the generated policy_weights.h) is evaluated in double
 * precision on the float32 weights; it differs from torch's float32 arithmetic by rounding only.
 */
#include <math.h>

#include "model.h"
#include "policy_weights.h"
#include "observation.h"
#include "vessel_dynamics.h"
#if CONTROLLER_GOVERNOR
#include "governor.h"
#endif
#define CONTROLLER_ESTIMATES (CONTROLLER_GOVERNOR_ESTIMATE || CONTROLLER_OBSERVE_DRIFT)
#if CONTROLLER_ESTIMATES
#include "estimate.h"
#endif
#if CONTROLLER_GOVERNOR_ESTIMATE && !CONTROLLER_GOVERNOR
#error "the governor's estimate needs the governor"
#endif
#if CONTROLLER_OBSERVE_DRIFT != (OBS_DRIFT > 0)
#error "a controller that observes the drift needs the drift entries of the observation, and only it"
#endif

#if POLICY_N_INPUTS != OBS_DIM || POLICY_N_OUTPUTS != 2
#error "the berthing controller needs a policy with OBS_DIM observations and 2 actions"
#endif

static void read_inputs(const ModelVariables *v, double s[VESSEL_N_STATES]) {
    s[0] = v->u; s[1] = v->v; s[2] = v->r; s[3] = v->X; s[4] = v->Y; s[5] = v->psi;
}

static double activate(int activation, double x) {
    switch (activation) {
        case ACTIVATION_RELU: return x > 0.0 ? x : 0.0;
        case ACTIVATION_TANH: return tanh(x);
        default: return x;
    }
}

/* y = f_L(W_L ... f_1(W_1 x + b_1) ... + b_L), weights row-major (out, in) as in torch. */
static void forward(const double x[POLICY_N_INPUTS], double y[POLICY_N_OUTPUTS]) {
    double buffers[2][POLICY_MAX_WIDTH];
    const double *in = x;
    for (int layer = 0; layer < POLICY_N_LAYERS; layer++) {
        const int n_in = POLICY_LAYER_SIZES[layer], n_out = POLICY_LAYER_SIZES[layer + 1];
        const double *w = POLICY_WEIGHTS[layer], *b = POLICY_BIASES[layer];
        double *out = layer == POLICY_N_LAYERS - 1 ? y : buffers[layer % 2];
        for (int j = 0; j < n_out; j++) {
            double sum = b[j];
            for (int i = 0; i < n_in; i++) sum += w[j * n_in + i] * in[i];
            out[j] = activate(POLICY_ACTIVATIONS[layer], sum);
        }
        in = out;
    }
}

/* The disturbance [tau_d_u, tau_d_v, tau_d_r] that explains the last step, ending in s (estimate.h), into d:
 * d, or NULL before the first step (and for a controller that uses no estimate). */
static const double *last_step_disturbance(const ModelInstance *comp, const double s[VESSEL_N_STATES], double d[3]) {
#if CONTROLLER_ESTIMATES
    const ModelVariables *v = &comp->d.v;
    const ModelInternal *last = &comp->d.internal;
    if (!last->have_last) return NULL;
    disturbance_estimate(last->last_state, last->last_action, s, v->m11, v->m22, v->m33, v->d11, v->d22, v->d33,
                         last->last_dt, d);
    return d;
#else
    (void)comp; (void)s; (void)d;
    return NULL;
#endif
}

/* Keep the step just applied (the state it started from, its action, its length) for the next estimate. */
static void remember_step(ModelInstance *comp, const double s[VESSEL_N_STATES], const double action[2], double dt) {
    for (int i = 0; i < VESSEL_N_STATES; i++) comp->d.internal.last_state[i] = s[i];
    comp->d.internal.last_action[0] = action[0];
    comp->d.internal.last_action[1] = action[1];
    comp->d.internal.last_dt = dt;
    comp->d.internal.have_last = 1;
}

/* action = mu(s, prev[, drift]) saturated at +-tau_max, then governed; disturbance: the last step's estimate
 * (NULL: none yet), observed with CONTROLLER_OBSERVE_DRIFT and its yaw entry added to the governor's
 * prediction with CONTROLLER_GOVERNOR_ESTIMATE. fmi2Error when the network or the governor gives a
 * non-finite action. */
static fmi2Status policy_action(ModelInstance *comp, const double s[VESSEL_N_STATES], const double prev[2],
                                const double *disturbance, double action[2]) {
    const ModelVariables *v = &comp->d.v;
    double obs[POLICY_N_INPUTS], raw[POLICY_N_OUTPUTS];
    observe(s, prev, disturbance, obs);  /* observation.h reads it only with the drift entries (OBS_DRIFT) */
    forward(obs, raw);
    if (!isfinite(raw[0]) || !isfinite(raw[1])) {
        fmu_error(comp, "the policy gave a non-finite action at t = %g", comp->d.time);
        return fmi2Error;
    }
    action[0] = clip(raw[0], -v->tau_u_max, v->tau_u_max);
    action[1] = clip(raw[1], -v->tau_r_max, v->tau_r_max);
#if CONTROLLER_GOVERNOR
    /* the rate governor the run trained with (governor.h): the next |r| within yaw_rate_cap */
    const double *yaw_disturbance = CONTROLLER_GOVERNOR_ESTIMATE && disturbance ? &disturbance[2] : NULL;
    action[1] = govern_yaw_moment(action[1], s, v->m11, v->m22, v->m33, v->d33, v->yaw_rate_cap, v->governor_step,
                                  v->tau_r_max, yaw_disturbance);
    if (!isfinite(action[1])) {
        fmu_error(comp, "the rate governor gave a non-finite tau_r at t = %g (its yaw disturbance estimate is not finite)",
                  comp->d.time);
        return fmi2Error;
    }
#endif
    return fmi2OK;
}

void model_reset(ModelInstance *comp) {
    comp->d.internal.steps = 0;
    comp->d.internal.state_given = 0;
    comp->d.internal.have_last = 0;
}

void model_variables_set(ModelInstance *comp, const fmi2ValueReference vr[], size_t nvr) {
    if (!(comp->d.state & (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE))) return;
    for (size_t i = 0; i < nvr; i++) {
        switch (vr[i]) {
            case VR_u: case VR_v: case VR_r: case VR_X: case VR_Y: case VR_psi: comp->d.internal.state_given = 1; break;
            default: break;
        }
    }
}

#if CONTROLLER_PREDICTIVE
/* No state passed yet: nothing given before initialization and, at the first step, inputs all zero. */
static int without_state(const ModelInstance *comp, const double s[VESSEL_N_STATES]) {
    if (comp->d.internal.state_given) return 0;
    if (comp->d.state == STATE_INITIALIZATION_MODE) return 1;
    if (comp->d.internal.steps > 0) return 0;
    for (int i = 0; i < VESSEL_N_STATES; i++) {
        if (s[i] != 0.0) return 0;
    }
    return 1;
}
#endif

fmi2Status model_exit_initialization(ModelInstance *comp) {
    comp->d.internal.steps = 0; /* parameter and start value bounds are checked by the wrapper on set */
    comp->d.internal.have_last = 0;
#if CONTROLLER_PREDICTIVE || CONTROLLER_GOVERNOR || CONTROLLER_OBSERVE_DRIFT
    const ModelVariables *v = &comp->d.v;
    double value;
    const char *bad = vessel_nonpositive(v->m11, v->m22, v->m33, v->h, &value);
    if (bad) {
        fmu_error(comp, FMI_FUNCTION("ExitInitializationMode") ": parameter %s = %g must be positive", bad, value);
        return fmi2Error;
    }
#endif
#if CONTROLLER_GOVERNOR
    if (!(v->yaw_rate_cap > 0.0) || !(v->governor_step > 0.0)) {
        fmu_error(comp, FMI_FUNCTION("ExitInitializationMode") ": parameters yaw_rate_cap = %g and governor_step = %g must be positive",
                  v->yaw_rate_cap, v->governor_step);
        return fmi2Error;
    }
#endif
    return fmi2OK;
}

fmi2Status model_calculate_outputs(ModelInstance *comp) {
#if CONTROLLER_PREDICTIVE
    /* no feedthrough: after initialization the outputs change in doStep only */
    if (comp->d.state != STATE_INITIALIZATION_MODE) return fmi2OK;
#endif
    ModelVariables *v = &comp->d.v;
    double s[VESSEL_N_STATES], action[2] = {0.0, 0.0};
    const double prev[2] = {v->prev_tau_u, v->prev_tau_r};
    read_inputs(v, s);
#if CONTROLLER_PREDICTIVE
    const int act = !without_state(comp, s);  /* else zero thrust */
#else
    const int act = 1;
#endif
    double d[3];
    const double *estimate = last_step_disturbance(comp, s, d);  /* feedthrough: over the last step, ending in s */
    if (act && policy_action(comp, s, prev, estimate, action) != fmi2OK) return fmi2Error;
    v->tau_u = action[0];
    v->tau_r = action[1];
    return fmi2OK;
}

fmi2Status model_do_step(ModelInstance *comp, double t, double dt) {
    ModelVariables *v = &comp->d.v; /* tau_u, tau_r: the action output for this step */
#if CONTROLLER_PREDICTIVE
    const long n = vessel_internal_steps(dt, v->h, MAX_INTERNAL_STEPS);
    if (n == 0) {
        fmu_error(comp, FMI_FUNCTION("DoStep") ": dt = %g with h = %g needs more than %ld internal steps", dt, v->h, MAX_INTERNAL_STEPS);
        return fmi2Error;
    }
    const VesselHull hull = {v->m11, v->m22, v->m33, v->d11, v->d22, v->d33};
    const double applied[2] = {v->tau_u, v->tau_r};
    double s[VESSEL_N_STATES], given[VESSEL_N_STATES], action[2] = {0.0, 0.0};
    read_inputs(v, s);  /* s_{k-1} */
    read_inputs(v, given);
    const int hold = without_state(comp, s);
    double d[3];
    const double *estimate = hold ? NULL : last_step_disturbance(comp, s, d);  /* over the step into s_{k-1} */
    VesselForces forces = {v->tau_u, v->tau_r, 0.0, 0.0, 0.0};
    if (estimate && CONTROLLER_OBSERVE_DRIFT) {  /* the drift it observes, in full */
        forces.tau_d_u = estimate[0];
        forces.tau_d_v = estimate[1];
    }
    if (estimate) forces.tau_d_r = estimate[2];  /* the governor's estimate, or the drift's yaw moment */
    if (!hold && !vessel_advance(&hull, &forces, v->integrator, dt, n, s)) {  /* s_hat_k, eq. (5) */
        fmu_error(comp, FMI_FUNCTION("DoStep") ": the predicted state became non-finite in the step from t = %g", t);
        return fmi2Error;
    }
    if (!hold && policy_action(comp, s, applied, estimate, action) != fmi2OK) return fmi2Error;
    if (!hold) remember_step(comp, given, applied, dt);
    v->prev_tau_u = applied[0];
    v->prev_tau_r = applied[1];
    v->tau_u = action[0];  /* a_k = mu(s_hat_k, a_{k-1}): the output at t + dt */
    v->tau_r = action[1];
    fmu_debug(comp, FMI_FUNCTION("DoStep") ": t = %g, dt = %g: action (%.17g, %.17g) applied, (%.17g, %.17g) output next",
              t, dt, applied[0], applied[1], action[0], action[1]);
#else
    double given[VESSEL_N_STATES];
    const double applied[2] = {v->tau_u, v->tau_r};
    read_inputs(v, given);
    remember_step(comp, given, applied, dt);  /* the action output at these inputs was applied */
    v->prev_tau_u = v->tau_u;  /* the outputs stay until inputs are set */
    v->prev_tau_r = v->tau_r;
    fmu_debug(comp, FMI_FUNCTION("DoStep") ": t = %g, dt = %g: action (%.17g, %.17g) applied", t, dt, v->tau_u, v->tau_r);
#endif
    comp->d.internal.steps += 1;
    return fmi2OK;
}
