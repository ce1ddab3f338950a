/* FMI 2.0 fuzz driver: seeded random call sequences against one Co-Simulation FMU of this project.
 *
 * Linked directly with the FMU's own C sources (fmi2_wrapper.c, cosim_core.c, the model's model.c,
 * the generated variables.c) and built by scripts/fuzz_fmi.py with AddressSanitizer and
 * UndefinedBehaviorSanitizer, so every out-of-bounds access, use after free, leak or undefined
 * operation inside the FMU ends the process with a sanitizer report. The FMI promise under test:
 * whatever the caller does that the FMU can detect, every fmi2 function returns a status code and
 * never crashes. The body (sequences, FMU states, reports, regression cases, main) is fuzz_core.h,
 * shared with fuzz3_driver.c; here are the calls of the FMI 2.0 face.
 *
 * In scope: every fmi2 function on a live instance (or NULL), in and out of the legal state order;
 * unknown value references; nvr larger than the variable count (the buffers really are that large);
 * NULL arrays, pointers, callbacks, names and GUIDs; NaN, inf and extreme values; FMU states that
 * are live, from another instance, already freed, or foreign memory; serialized states that are
 * corrupted, truncated or extended; odd experiment times and step sizes; instantiate/free cycles.
 * Out of scope (no FMU can detect it): buffers shorter than the count passed, calls on a freed
 * instance. Every buffer handed to the FMU is malloc'ed with exactly the size the call announces,
 * so the sanitizer sees any access beyond it.
 *
 * Besides the sanitizers the driver checks a few FMI contract points itself (FUZZ-CHECK-FAILED):
 * statuses are fmi2OK..fmi2Pending; fmi2Instantiate returns NULL exactly for invalid arguments;
 * a NULL instance is an error; an instance accepts only its own live FMU states; fmi2FreeFMUstate
 * clears the pointer; fmi2SetFMUstate takes what fmi2DeSerializeFMUstate accepted; the logger gets
 * a message that is safe as a printf format; the untouched bytes of a successful serialization
 * deserialize again, also right after a step (every reachable state must restore).
 * Command line and output: fuzz_core.h.
 */
#include "fuzz_core.h"

static fmi2CallbackFunctions callbacks; /* the valid callbacks */

/* An fmi2Boolean: mostly fmi2False or fmi2True, sometimes another int (C callers pass any). */
static fmi2Boolean boolean(void) { return chance(90) ? (fmi2Boolean)below(2) : (fmi2Boolean)(int32_t)(uint32_t)next64(); }

/* ---------------------------------------------------------------- the environment's callbacks */

/* A logger as an environment would write it: checks its arguments, then formats the message
 * (a printf format without arguments: the FMU must have escaped every '%'). */
static void logger(fmi2ComponentEnvironment environment, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    const char *base = (const char *)instances, *end = (const char *)(instances + MAX_INSTANCES);
    CHECK(environment == NULL || ((const char *)environment >= base && (const char *)environment < end),
          "logger: componentEnvironment %p is not one the driver passed", environment);
    CHECK(name != NULL && category != NULL && message != NULL, "logger: NULL instanceName, category or message");
    CHECK(status >= fmi2OK && status <= fmi2Pending, "logger: status %d", (int)status);
    for (const char *p = message; *p; p++) {
        if (*p != '%') continue;
        CHECK(p[1] == '%', "logger: message has an unescaped '%%': %s", message);
        p++;
    }
    char text[4096];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    messages++;
    if (tracing) fprintf(stderr, "  log [%s] %d: %s\n", category, (int)status, text);
}

static void *allocate(size_t n, size_t size) { return calloc(n, size); }

/* ---------------------------------------------------------------- the calls of the face */

/* fmi2Instantiate into an empty slot, with valid arguments or (sometimes) one invalid one. */
static void instantiate(Instance *inst, int valid_percent) {
    static fmi2CallbackFunctions no_logger;
    const fmi2CallbackFunctions *functions = &callbacks;
    fmi2Type type = fmi2CoSimulation;
    InstantiateArguments a;
    switch (instantiate_arguments(&a, valid_percent, 4)) {
        case 0: functions = NULL; a.invalid = 1; break;
        case 1: no_logger = callbacks; no_logger.logger = NULL; functions = &no_logger; a.invalid = 1; break;
        case 2: type = fmi2ModelExchange; a.invalid = 1; break;
        case 3: type = (fmi2Type)7; a.invalid = 1; break;
        default: break;
    }
    callbacks.componentEnvironment = chance(20) ? NULL : (fmi2ComponentEnvironment)inst;
    note("fmi2Instantiate(name=%s, type=%d, guid=%s, resources=%s, functions=%s%s) -> c%d", name_text(&a), (int)type,
         token_text(&a), a.resources ? a.resources : "NULL", functions ? "ok" : "NULL",
         functions == &no_logger ? " (no logger)" : "", index_of(inst));
    instantiated(inst, fmi2Instantiate(a.name, type, a.token, a.resources, functions, boolean(), boolean()), &a);
}

static void call_setup(Instance *inst, int sane) {
    double start, stop, tolerance;
    experiment_arguments(sane, &start, &stop, &tolerance);
    const fmi2Boolean tolerance_defined = boolean(), stop_defined = boolean();
    note("fmi2SetupExperiment(c%d, %d, %.17g, %.17g, %d, %.17g)", index_of(inst), tolerance_defined, tolerance, start, stop_defined, stop);
    const fmi2Status status = checked(fmi2SetupExperiment(inst->c, tolerance_defined, tolerance, start, stop_defined, stop), "fmi2SetupExperiment");
    if (status <= fmi2Warning) inst->time = start;
    after(inst, status, 0);
}




/* FMI 2.0 has no nValues: as many values as value references. */
static fmi2Status get_values(int kind, fmi2Component c, const fmi2ValueReference vr[], size_t n, void *values,
                             size_t nValues) {
    (void)nValues;
    if (kind == 0) return fmi2GetReal(c, vr, n, values);
    if (kind == 1) return fmi2GetInteger(c, vr, n, values);
    return kind == 2 ? fmi2GetBoolean(c, vr, n, values) : fmi2GetString(c, vr, n, values);
}

static fmi2Status set_values(int kind, fmi2Component c, const fmi2ValueReference vr[], size_t n, const void *values,
                             size_t nValues) {
    (void)nValues;
    if (kind == 0) return fmi2SetReal(c, vr, n, values);
    if (kind == 1) return fmi2SetInteger(c, vr, n, values);
    return kind == 2 ? fmi2SetBoolean(c, vr, n, values) : fmi2SetString(c, vr, n, values);
}

static void call_do_step(Instance *inst, int sane) {
    double t, dt;
    step_arguments(inst, sane, &t, &dt);
    const fmi2Boolean flag = boolean();
    note("fmi2DoStep(c%d, t=%.17g, dt=%.17g, %d)", index_of(inst), t, dt, flag);
    const fmi2Status status = checked(fmi2DoStep(inst->c, t, dt, flag), "fmi2DoStep");
    if (status <= fmi2Warning) inst->time = t + dt;
    after(inst, status, status <= fmi2Warning ? STATE_STEP_COMPLETE : 0);
    if (status <= fmi2Warning && chance(10)) roundtrip(inst);
}

static void call_status(Instance *inst, int which) {
    static const char *const names[] = {"fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus", "fmi2GetStringStatus"};
    static const int kinds[] = {fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated, 4, -1, 1000};
    const fmi2StatusKind kind = (fmi2StatusKind)kinds[below(7)];
    static const size_t sizes[] = {sizeof(fmi2Status), sizeof(fmi2Real), sizeof(fmi2Integer), sizeof(fmi2Boolean), sizeof(fmi2String)};
    void *value = exact(1, sizes[which], 10); /* exactly one value of the function's type */
    note("%s(c%d, %d, %s)", names[which], index_of(inst), (int)kind, value ? "&value" : "NULL");
    fmi2Status status;
    switch (which) {
        case 0: status = fmi2GetStatus(inst->c, kind, value); break;
        case 1: status = fmi2GetRealStatus(inst->c, kind, value); break;
        case 2: status = fmi2GetIntegerStatus(inst->c, kind, value); break;
        case 3: status = fmi2GetBooleanStatus(inst->c, kind, value); break;
        default: status = fmi2GetStringStatus(inst->c, kind, value); break;
    }
    after(inst, checked(status, names[which]), 0);
    free(value);
}

static void call_derivatives(Instance *inst, int which) {
    const size_t n = pick_count(), m = pick_count();
    fmi2ValueReference *a = vr_array(n, VAR_REAL, 10), *b = vr_array(m, VAR_REAL, 10);
    fmi2Real *x = exact(m, sizeof(fmi2Real), 10), *y = exact(n, sizeof(fmi2Real), 10);
    fmi2Integer *order = exact(n, sizeof(fmi2Integer), 10);
    for (size_t i = 0; order && i < n; i++) order[i] = integer_for(NULL);
    for (size_t i = 0; x && i < m; i++) x[i] = real_for(NULL);
    fmi2Status status;
    if (which == 0) {
        note("fmi2GetDirectionalDerivative(c%d, nUnknown=%zu, nKnown=%zu)", index_of(inst), n, m);
        status = checked(fmi2GetDirectionalDerivative(inst->c, a, n, b, m, x, y), "fmi2GetDirectionalDerivative");
    } else if (which == 1) {
        note("fmi2SetRealInputDerivatives(c%d, nvr=%zu)", index_of(inst), n);
        status = checked(fmi2SetRealInputDerivatives(inst->c, a, n, order, y), "fmi2SetRealInputDerivatives");
    } else {
        note("fmi2GetRealOutputDerivatives(c%d, nvr=%zu)", index_of(inst), n);
        status = checked(fmi2GetRealOutputDerivatives(inst->c, a, n, order, y), "fmi2GetRealOutputDerivatives");
    }
    after(inst, status, 0);
    free(a); free(b); free(x); free(y); free(order);
}

/* The FMI 2.0 functions of call_null_component's which that the core does not call. */
static fmi2Status null_call(int which, NullArguments *a) {
    switch (which) {
        case 1: return fmi2SetupExperiment(NULL, 0, 0, 0, 0, 0);
        case 2: return fmi2EnterInitializationMode(NULL);
        case 3: return fmi2ExitInitializationMode(NULL);
        case 7: return fmi2SetInteger(NULL, a->vr, 1, a->i);
        case 8: return fmi2GetBoolean(NULL, a->vr, 1, a->b);
        case 9: return fmi2SetString(NULL, a->vr, 1, a->str);
        case 14: return fmi2DoStep(NULL, 0, 1, 1);
        case 15: return fmi2GetRealStatus(NULL, fmi2LastSuccessfulTime, a->r);
        case 16: return fmi2GetDirectionalDerivative(NULL, a->vr, 1, a->vr, 1, a->r, a->r);
        default: return fmi2CancelStep(NULL);
    }
}

static void face_call(Instance *inst, int which) {
    if (which == 0) call_derivatives(inst, (int)below(3));
    else if (which == 1) call_status(inst, (int)below(5));
    else { /* version and platform strings */
        note("fmi2GetVersion() and fmi2GetTypesPlatform()");
        const char *version = fmi2GetVersion(), *platform = fmi2GetTypesPlatform();
        CHECK(version && strcmp(version, "2.0") == 0 && platform && strcmp(platform, "default") == 0,
              "fmi2GetVersion/fmi2GetTypesPlatform: %s %s", version ? version : "NULL", platform ? platform : "NULL");
        result(fmi2OK);
    }
}

static void face_setup(void) {
    callbacks.logger = logger;
    callbacks.allocateMemory = allocate;
    callbacks.freeMemory = free;
}

/* ---------------------------------------------------------------- for the regression cases */

static fmi2Component regression_instance(void) {
    callbacks.componentEnvironment = NULL;
    fmi2Component c = fmi2Instantiate("regression", fmi2CoSimulation, INSTANTIATION_TOKEN, "", &callbacks, 0, 0);
    if (!c) { fprintf(stderr, "regression: fmi2Instantiate failed\n"); exit(1); }
    return c;
}

static fmi2Status initialize(fmi2Component c) {
    fmi2Status status = fmi2SetupExperiment(c, 0, 0, 0.0, 0, 0);
    if (status == fmi2OK) status = fmi2EnterInitializationMode(c);
    return status == fmi2OK ? fmi2ExitInitializationMode(c) : status;
}

static fmi2Status step(fmi2Component c, double t, double dt) { return fmi2DoStep(c, t, dt, fmi2True); }

static fmi2Status fmu_time(fmi2Component c, fmi2Real *time) {
    return fmi2GetRealStatus(c, fmi2LastSuccessfulTime, time);
}
