/* Berthing controller: the trained actor mu_theta of usv-berthing as a feedthrough FMU.
 *
 * Outputs (tau_u, tau_r) = clip(mu(obs), +-tau_max) with obs the 9 numbers of rlfd.task.observation
 * (CONVENTIONS §3): [u/s_u, v/s_v, r/s_r, (X - X_F)/s_p, (Y - Y_F)/s_p, sin psi, cos psi,
 * prev tau_u, prev tau_r], clipped to +-OBS_BOUND and rounded to float32 like the environment
 * (rlfd/envs/berthing.py) does before the torch actor. The network (any stack of dense layers,
 * sizes, weights and activations from the generated policy_weights.h) is evaluated in double
 * precision on the float32 weights; it differs from torch's float32 arithmetic by rounding only.
 * The previous action starts at prev_tau_u/prev_tau_r (default 0, a_{-1} = 0) and becomes the
 * current output in every doStep.
 */
#include <math.h>

#include "model.h"
#include "policy_weights.h"

#if POLICY_N_INPUTS != 9 || POLICY_N_OUTPUTS != 2
#error "the berthing controller needs a policy with 9 observations and 2 actions"
#endif

static double clip(double x, double low, double high) {
    return x < low ? low : (x > high ? high : x);
}

/* rlfd.task.observation, then the environment's clip and float32 cast. */
static void observe(const ModelVariables *v, double obs[POLICY_N_INPUTS]) {
    const double raw[POLICY_N_INPUTS] = {
        v->u / OBS_SCALE_U,
        v->v / OBS_SCALE_V,
        v->r / OBS_SCALE_R,
        (v->X - OBS_TARGET_X) / OBS_SCALE_POSITION,
        (v->Y - OBS_TARGET_Y) / OBS_SCALE_POSITION,
        sin(v->psi),
        cos(v->psi),
        v->prev_tau_u,
        v->prev_tau_r,
    };
    for (int i = 0; i < POLICY_N_INPUTS; i++) {
        const double clipped = clip(raw[i], -OBS_BOUND, OBS_BOUND);
        obs[i] = OBS_ROUND_TO_FLOAT32 ? (double)(float)clipped : clipped;
    }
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

void model_reset(ModelInstance *comp) {
    comp->d.internal.steps = 0;
}

fmi2Status model_exit_initialization(ModelInstance *comp) {
    comp->d.internal.steps = 0; /* parameter and start value bounds are checked by the wrapper on set */
    return fmi2OK;
}

fmi2Status model_calculate_outputs(ModelInstance *comp) {
    ModelVariables *v = &comp->d.v;
    double obs[POLICY_N_INPUTS], action[POLICY_N_OUTPUTS];
    observe(v, obs);
    forward(obs, action);
    if (!isfinite(action[0]) || !isfinite(action[1])) {
        fmu_error(comp, "the policy gave a non-finite action at t = %g", comp->d.time);
        return fmi2Error;
    }
    v->tau_u = clip(action[0], -v->tau_u_max, v->tau_u_max);
    v->tau_r = clip(action[1], -v->tau_r_max, v->tau_r_max);
    return fmi2OK;
}

fmi2Status model_do_step(ModelInstance *comp, double t, double dt) {
    ModelVariables *v = &comp->d.v; /* the wrapper calculated the outputs for the current inputs */
    v->prev_tau_u = v->tau_u;
    v->prev_tau_r = v->tau_r;
    comp->d.internal.steps += 1;
    fmu_debug(comp, "fmi2DoStep: t = %g, dt = %g: action (%.17g, %.17g) applied", t, dt, v->tau_u, v->tau_r);
    return fmi2OK;
}
