/* MPBE's rollout (Algorithm 1, eq. 21-23) of one plan in C: rlfd.mpbe.MPBE.rollout's numpy path,
 * operation for operation, for the per-step query (float64 states, the stock networks, the box
 * redundancy rule). Built once per machine by rlfd/mpbe/mpbe_kernel.py; docs/benchmarks.md ("MPBE's
 * label") has the measurement and why it is not bit-identical to numpy (BLAS sums in its own order,
 * libm's sin and cos are not numpy's), tests/test_mpbe_kernel.py the agreement to rounding.
 *
 * Every row (state x candidate sequence) is independent: batches of up to MAX_ROWS rows advance
 * together through the H model steps, so that each weight is read once per step for the batch. A
 * network is a list of dense layers y = act(x W + b), W stored (in, out).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define MAX_ROWS 32 /* rows advanced together (longer inputs go in batches) */
#define ACT_NONE 0
#define ACT_RELU 1
#define ACT_TANH 2

static double clip(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

#include "governor.h" /* the controller FMU's rate governor (fmu.task.govern in C) */

/* A dense network: n layers, sizes[0..n], activations[0..n-1], parameters W0 b0 W1 b1 ... */
typedef struct {
    int n;
    const int *sizes;
    const int *activations;
    const double *params;
} Net;

/* out (rows, n_out) = x (rows, n_in) W (n_in, n_out), each sum over i in order from 0.0 (the order
 * every build of this file has summed in: a change of it would change every shipped run's labels).
 * Blocks of 4 rows x 4 outputs keep their 16 sums in named locals, which the compiler holds in
 * registers (an array of sums it kept on the stack, zeroed and copied, ran at two thirds of this
 * speed), so W is read once per 4 rows; the rows left over go 2 or 1 at a time, the outputs left over one by one. */
static void product(int rows, int n_in, int n_out, const double *x, int x_stride, const double *w, double *out,
                    int out_stride) {
    int k = 0;
    for (; k + 4 <= rows; k += 4) {
        const double *x0 = x + (size_t)k * x_stride, *x1 = x0 + x_stride, *x2 = x1 + x_stride, *x3 = x2 + x_stride;
        double *o0 = out + (size_t)k * out_stride, *o1 = o0 + out_stride, *o2 = o1 + out_stride, *o3 = o2 + out_stride;
        int j = 0;
        for (; j + 4 <= n_out; j += 4) {
            double a00 = 0.0, a01 = 0.0, a02 = 0.0, a03 = 0.0, a10 = 0.0, a11 = 0.0, a12 = 0.0, a13 = 0.0;
            double a20 = 0.0, a21 = 0.0, a22 = 0.0, a23 = 0.0, a30 = 0.0, a31 = 0.0, a32 = 0.0, a33 = 0.0;
            for (int i = 0; i < n_in; i++) {
                const double *wi = w + (size_t)i * n_out + j;
                const double w0 = wi[0], w1 = wi[1], w2 = wi[2], w3 = wi[3];
                const double u0 = x0[i], u1 = x1[i], u2 = x2[i], u3 = x3[i];
                a00 += u0 * w0; a01 += u0 * w1; a02 += u0 * w2; a03 += u0 * w3;
                a10 += u1 * w0; a11 += u1 * w1; a12 += u1 * w2; a13 += u1 * w3;
                a20 += u2 * w0; a21 += u2 * w1; a22 += u2 * w2; a23 += u2 * w3;
                a30 += u3 * w0; a31 += u3 * w1; a32 += u3 * w2; a33 += u3 * w3;
            }
            o0[j] = a00; o0[j + 1] = a01; o0[j + 2] = a02; o0[j + 3] = a03;
            o1[j] = a10; o1[j + 1] = a11; o1[j + 2] = a12; o1[j + 3] = a13;
            o2[j] = a20; o2[j + 1] = a21; o2[j + 2] = a22; o2[j + 3] = a23;
            o3[j] = a30; o3[j + 1] = a31; o3[j + 2] = a32; o3[j + 3] = a33;
        }
        for (; j < n_out; j++) {
            double a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0;
            for (int i = 0; i < n_in; i++) {
                const double wij = w[(size_t)i * n_out + j];
                a0 += x0[i] * wij; a1 += x1[i] * wij; a2 += x2[i] * wij; a3 += x3[i] * wij;
            }
            o0[j] = a0; o1[j] = a1; o2[j] = a2; o3[j] = a3;
        }
    }
    for (; k + 2 <= rows; k += 2) {
        const double *x0 = x + (size_t)k * x_stride, *x1 = x0 + x_stride;
        double *o0 = out + (size_t)k * out_stride, *o1 = o0 + out_stride;
        int j = 0;
        for (; j + 4 <= n_out; j += 4) {
            double a00 = 0.0, a01 = 0.0, a02 = 0.0, a03 = 0.0, a10 = 0.0, a11 = 0.0, a12 = 0.0, a13 = 0.0;
            for (int i = 0; i < n_in; i++) {
                const double *wi = w + (size_t)i * n_out + j;
                const double w0 = wi[0], w1 = wi[1], w2 = wi[2], w3 = wi[3];
                const double u0 = x0[i], u1 = x1[i];
                a00 += u0 * w0; a01 += u0 * w1; a02 += u0 * w2; a03 += u0 * w3;
                a10 += u1 * w0; a11 += u1 * w1; a12 += u1 * w2; a13 += u1 * w3;
            }
            o0[j] = a00; o0[j + 1] = a01; o0[j + 2] = a02; o0[j + 3] = a03;
            o1[j] = a10; o1[j + 1] = a11; o1[j + 2] = a12; o1[j + 3] = a13;
        }
        for (; j < n_out; j++) {
            double a0 = 0.0, a1 = 0.0;
            for (int i = 0; i < n_in; i++) {
                const double wij = w[(size_t)i * n_out + j];
                a0 += x0[i] * wij; a1 += x1[i] * wij;
            }
            o0[j] = a0; o1[j] = a1;
        }
    }
    for (; k < rows; k++) {
        const double *xk = x + (size_t)k * x_stride;
        double *ok = out + (size_t)k * out_stride;
        int j = 0;
        for (; j + 4 <= n_out; j += 4) {
            double a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0;
            for (int i = 0; i < n_in; i++) {
                const double *wi = w + (size_t)i * n_out + j;
                const double u = xk[i];
                a0 += u * wi[0]; a1 += u * wi[1]; a2 += u * wi[2]; a3 += u * wi[3];
            }
            ok[j] = a0; ok[j + 1] = a1; ok[j + 2] = a2; ok[j + 3] = a3;
        }
        for (; j < n_out; j++) {
            double a = 0.0;
            for (int i = 0; i < n_in; i++) a += xk[i] * w[(size_t)i * n_out + j];
            ok[j] = a;
        }
    }
}

/* y (rows, out) = act(x (rows, in) W + b) through every layer (rows at most MAX_ROWS); ``scratch``
 * holds the hidden layers: 2 * MAX_ROWS * the widest layer doubles, the caller's (reentrant). */
static void dense(const Net *net, int rows, const double *x, int x_stride, double *y, int y_stride, double *scratch) {
    int widest = 0;
    for (int l = 1; l < net->n; l++) widest = net->sizes[l] > widest ? net->sizes[l] : widest;
    double *a = scratch, *b = scratch + (size_t)MAX_ROWS * widest;
    const double *p = net->params;
    const double *in = x;
    int in_stride = x_stride;
    for (int l = 0; l < net->n; l++) {
        const int n_in = net->sizes[l], n_out = net->sizes[l + 1];
        const int last = l == net->n - 1;
        double *out = last ? y : (l % 2 ? b : a);
        const int out_stride = last ? y_stride : n_out;
        const double *w = p, *bias = p + (size_t)n_in * n_out;
        product(rows, n_in, n_out, in, in_stride, w, out, out_stride);
        for (int k = 0; k < rows; k++) {
            double *o = out + k * out_stride;
            for (int j = 0; j < n_out; j++) {
                double v = o[j] + bias[j];
                if (net->activations[l] == ACT_RELU) v = (v > 0.0 || isnan(v)) ? v : 0.0; /* np.maximum keeps NaN */
                else if (net->activations[l] == ACT_TANH) v = tanh(v);
                o[j] = v;
            }
        }
        p = bias + n_out;
        in = out;
        in_stride = out_stride;
    }
}

/* The task's constants, in this order (rlfd/mpbe/mpbe_kernel.py TaskStruct). */
typedef struct {
    double obs_offset[5], obs_scale[5], obs_bound;
    double target[6], weights[6], change_weight, log_offset, penalty, gamma;
    double box[4]; /* x_min, x_max, y_min, y_max of the redundancy rule */
    double diverged_speed, diverged_yaw_rate;
    double governed, m11, m22, m33, d11, d22, d33, cap, governor_step, tau_r_max, has_disturbance, disturbance;
    double model_known; /* 1: eq. (5) with the parameters m11 ... d33 above (the known or a fitted hull); 0: f_hat */
    double model_in_offset[5], model_in_scale[5], model_out_scale[6];
    double g_m11, g_m22, g_m33, g_d33; /* the rate governor's hull (the vessel's own) */
} Task;

/* fmu.task.state_features: (s[:5] - offset) / scale, sin psi, cos psi, extra[2] */
static void features(const double s[6], const double extra[2], const double *offset, const double *scale, double x[9]) {
    for (int i = 0; i < 5; i++) x[i] = (s[i] - offset[i]) / scale[i];
    x[5] = sin(s[5]);
    x[6] = cos(s[5]);
    x[7] = extra[0];
    x[8] = extra[1];
}

static void observe(const Task *t, const double s[6], const double prev[2], double obs[9]) {
    features(s, prev, t->obs_offset, t->obs_scale, obs);
    for (int i = 0; i < 9; i++) obs[i] = clip(obs[i], -t->obs_bound, t->obs_bound);
}

/* numpy's float remainder (floor modulo, the sign of the divisor), for fmu.task.wrap_angle */
static double py_mod(double a, double b) {
    double m = fmod(a, b);
    if (m != 0.0) {
        if ((b < 0.0) != (m < 0.0)) m += b;
    } else {
        m = copysign(0.0, b);
    }
    return m;
}

/* eq. (45): -(d + log(d + 0.001)) - w ||a - a_prev||, d = ||W (s - s_F)|| with the heading error wrapped */
static double reward(const Task *t, const double s[6], const double a[2], const double prev[2]) {
    const double pi = 3.14159265358979323846;
    double sum = 0.0;
    for (int i = 0; i < 6; i++) {
        double e = s[i] - t->target[i];
        if (i == 5) e = pi - py_mod(pi - e, 2.0 * pi);
        const double w = e * t->weights[i];
        sum += w * w;
    }
    const double d = sqrt(sum);
    const double c0 = a[0] - prev[0], c1 = a[1] - prev[1];
    return -(d + log(d + t->log_offset)) - t->change_weight * sqrt(c0 * c0 + c1 * c1);
}

/* eq. (5), fmu.twin.euler_step: s + the right-hand side of eq. (1)-(4); the "+ 0.0" terms are its zero
 * disturbance (fmu.twin.derivatives adds d_u = d_v = d_r = 0.0), kept so that the sums round alike */
static void euler_step(const Task *t, const double s[6], const double a[2], double out[6]) {
    const double u = s[0], v = s[1], r = s[2], c = cos(s[5]), sn = sin(s[5]);
    const double ds[6] = {
        (t->m22 * v * r - t->d11 * u + a[0] + 0.0) / t->m11,
        (-t->m11 * u * r - t->d22 * v + 0.0) / t->m22,
        ((t->m11 - t->m22) * u * v - t->d33 * r + a[1] + 0.0) / t->m33,
        c * u - sn * v,
        sn * u + c * v,
        r,
    };
    for (int i = 0; i < 6; i++) out[i] = s[i] + ds[i];
}

static void model_step(const Task *t, const Net *model, int rows, const double *s, const double *a, double *out,
                       double *scratch) {
    if (t->model_known != 0.0) {
        for (int k = 0; k < rows; k++) euler_step(t, s + 6 * k, a + 2 * k, out + 6 * k);
        return;
    }
    double x[MAX_ROWS * 9], delta[MAX_ROWS * 6];
    for (int k = 0; k < rows; k++) features(s + 6 * k, a + 2 * k, t->model_in_offset, t->model_in_scale, x + 9 * k);
    dense(model, rows, x, 9, delta, 6, scratch);
    for (int k = 0; k < rows * 6; k++) out[k] = s[k] + delta[k] * t->model_out_scale[k % 6]; /* eq. (22) */
}

static int diverged(const Task *t, const double s[6]) {
    const int sane = fabs(s[0]) <= t->diverged_speed && fabs(s[1]) <= t->diverged_speed
                     && fabs(s[2]) <= t->diverged_yaw_rate && isfinite(s[3]) && isfinite(s[4]) && isfinite(s[5]);
    return !sane;
}

static int outside_box(const Task *t, const double s[6]) {
    return s[3] < t->box[0] || s[3] > t->box[1] || s[4] < t->box[2] || s[4] > t->box[3];
}

/* One batch of at most MAX_ROWS rows; see mpbe_rollout. */
static long rollout_batch(int rows, int horizon, const double *states, const double *prev_actions, const double *z,
                          int z_stride, const Task *t, const Net *actor, const Net *model, int heads, const Net *head0,
                          size_t head_size, double *first, double *score, double *scratch) {
    double s[MAX_ROWS * 6], prev[MAX_ROWS * 2], a[MAX_ROWS * 2], s_next[MAX_ROWS * 6], obs[MAX_ROWS * 11];
    double mu[MAX_ROWS * 2], total[MAX_ROWS], q[MAX_ROWS], tail[MAX_ROWS];
    int alive[MAX_ROWS];
    long invalid = 0;
    memcpy(s, states, sizeof(double) * 6 * rows);
    memcpy(prev, prev_actions, sizeof(double) * 2 * rows);
    memcpy(first, prev_actions, sizeof(double) * 2 * rows);
    for (int k = 0; k < rows; k++) {
        alive[k] = 1;
        total[k] = 0.0;
    }
    double discount = 1.0;
    for (int l = 0; l < horizon; l++) {
        for (int k = 0; k < rows; k++) observe(t, s + 6 * k, prev + 2 * k, obs + 9 * k);
        dense(actor, rows, obs, 9, mu, 2, scratch);
        const double *zl = z + (size_t)l * z_stride;
        for (int k = 0; k < rows * 2; k++) a[k] = clip(mu[k] + zl[k], -1.0, 1.0); /* eq. (21) */
        if (t->governed != 0.0)
            for (int k = 0; k < rows; k++)
                a[2 * k + 1] = govern_yaw_moment(a[2 * k + 1], s + 6 * k, t->g_m11, t->g_m22, t->g_m33, t->g_d33, t->cap,
                                                 t->governor_step, t->tau_r_max,
                                                 t->has_disturbance != 0.0 ? &t->disturbance : NULL);
        if (l == 0) memcpy(first, a, sizeof(double) * 2 * rows);
        model_step(t, model, rows, s, a, s_next, scratch); /* eq. (22) */
        for (int k = 0; k < rows; k++) {
            const int bad = diverged(t, s_next + 6 * k);
            const int end = bad || outside_box(t, s_next + 6 * k);
            if (bad && alive[k]) invalid++;
            const double r = end ? t->penalty : reward(t, s + 6 * k, a + 2 * k, prev + 2 * k);
            total[k] += discount * (double)alive[k] * r; /* eq. (23), masked after a termination */
            alive[k] = alive[k] && !end;
            if (!bad) memcpy(s + 6 * k, s_next + 6 * k, sizeof(double) * 6);
        }
        memcpy(prev, a, sizeof(double) * 2 * rows);
        discount *= t->gamma;
    }
    /* eq. (23): gamma^H min_j Q_target_j(s_H, mu(s_H)), the actor's action beside the observation */
    for (int k = 0; k < rows; k++) observe(t, s + 6 * k, prev + 2 * k, obs + 11 * k);
    dense(actor, rows, obs, 11, obs + 9, 11, scratch);
    for (int j = 0; j < heads; j++) {
        Net head = *head0;
        head.params = head0->params + j * head_size;
        dense(&head, rows, obs, 11, q, 1, scratch);
        for (int k = 0; k < rows; k++) tail[k] = (j == 0 || q[k] < tail[k] || isnan(q[k])) ? q[k] : tail[k];
    }
    for (int k = 0; k < rows; k++) score[k] = total[k] + discount * (double)alive[k] * tail[k];
    return invalid;
}

/* rows: states (rows, 6), prev (rows, 2), z (horizon, rows, 2) -> first (rows, 2), score (rows);
 * critics heads of the critic net (parameters head after head). Returns the number of predicted
 * states that diverged while their sequence was alive (MPBE.invalid_count), or -1 when out of memory.
 * Reentrant: ctypes releases the GIL, so threads may plan at once. */
long mpbe_rollout(int rows, int horizon, const double *states, const double *prev_actions, const double *z,
                  const Task *t, int actor_n, const int *actor_sizes, const int *actor_acts, const double *actor_p,
                  int model_n, const int *model_sizes, const int *model_acts, const double *model_p,
                  int heads, int critic_n, const int *critic_sizes, const int *critic_acts, const double *critic_p,
                  double *first, double *score) {
    const Net actor = {actor_n, actor_sizes, actor_acts, actor_p};
    const Net model = {model_n, model_sizes, model_acts, model_p};
    const Net head0 = {critic_n, critic_sizes, critic_acts, critic_p};
    size_t head_size = 0;
    for (int l = 0; l < critic_n; l++) head_size += (size_t)critic_sizes[l] * critic_sizes[l + 1] + critic_sizes[l + 1];
    int widest = 1;
    const Net *nets[3] = {&actor, &model, &head0};
    for (int i = 0; i < 3; i++)
        for (int l = 1; l < nets[i]->n; l++) widest = nets[i]->sizes[l] > widest ? nets[i]->sizes[l] : widest;
    double *scratch = malloc(sizeof(double) * 2 * MAX_ROWS * (size_t)widest);
    if (!scratch) return -1;
    long invalid = 0;
    for (int k0 = 0; k0 < rows; k0 += MAX_ROWS) {
        const int n = rows - k0 < MAX_ROWS ? rows - k0 : MAX_ROWS;
        invalid += rollout_batch(n, horizon, states + 6 * k0, prev_actions + 2 * k0, z + 2 * k0, 2 * rows, t, &actor,
                                 &model, heads, &head0, head_size, first + 2 * k0, score + k0, scratch);
    }
    free(scratch);
    return invalid;
}

/* out (rows, n_out) = x (rows, n_in) W (n_in, n_out) as the rollout forms its products, rows of x and out
 * ``x_stride`` and ``out_stride`` doubles apart: tests/test_mpbe_kernel.py holds each sum to the order of i
 * from 0.0, which every shipped run's labels rest on. */
void mpbe_product(int rows, int n_in, int n_out, const double *x, int x_stride, const double *w, double *out,
                  int out_stride) {
    product(rows, n_in, n_out, x, x_stride, w, out, out_stride);
}
