/* FMI 3.0 fuzz driver: seeded random call sequences against the FMI 3.0 face of one Co-Simulation FMU.
 *
 * The twin of fuzz_driver.c (FMI 2.0), with the same command line, output and regression cases,
 * linked with the FMU's own C sources built for FMI 3.0 (fmi3_wrapper.c, model.c, variables.c with
 * -DFMI_VERSION=3) and the sanitizers by scripts/fuzz_fmi.py. The promise under test: whatever the
 * caller does that the FMU can detect, every fmi3 function returns a status code (fmi3Error for a
 * bad or out-of-order call, with a logged message) and never crashes.
 *
 * In scope, besides what fuzz_driver.c covers (translated to FMI 3.0): nValues different from
 * nValueReferences (the value buffer is nValues long), fmi3DoStep's out-arguments NULL, Event Mode,
 * Step Mode, Configuration Mode and clock functions this FMU does not have, Model Exchange and
 * Scheduled Execution functions on a Co-Simulation instance, the independent variable time (value
 * reference 0), a NULL logMessage callback (allowed in FMI 3.0: no messages), eventModeUsed.
 * Besides fuzz_driver.c's contract checks it checks that every fmi3Error of an instance with a
 * logMessage callback came with a logged message, and that a successful fmi3DoStep reports no
 * event, no termination, no early return and the step's end as lastSuccessfulTime.
 *
 * The body (sequences, FMU states, reports, regression cases, main, the command line) is
 * fuzz_core.h, shared with fuzz_driver.c; here are the calls of the FMI 3.0 face.
 */
#include "fuzz_core.h"

#if FMI_VERSION != 3
#error "fuzz3_driver.c is the FMI 3.0 driver: compile it with -DFMI_VERSION=3"
#endif
#define STATE_STEP_MODE STATE_STEP_COMPLETE /* Step Mode (fmi3_wrapper.c) */

/* An fmi3Boolean (C bool: only false or true may be passed). */
static fmi3Boolean boolean(void) { return below(2) ? true : false; }

/* ---------------------------------------------------------------- the environment's callbacks */

/* A logMessage callback as an environment would write it: checks its arguments (FMI 3.0: the
 * message is plain text, not a format). */
static void logger(fmi3InstanceEnvironment environment, fmi3Status status, fmi3String category, fmi3String message) {
    const char *base = (const char *)instances, *end = (const char *)(instances + MAX_INSTANCES);
    CHECK(environment == NULL || ((const char *)environment >= base && (const char *)environment < end),
          "logger: instanceEnvironment %p is not one the driver passed", environment);
    CHECK(category != NULL && message != NULL, "logger: NULL category or message");
    CHECK(status >= fmi3OK && status <= fmi3Fatal, "logger: status %d", (int)status);
    CHECK(strlen(message) < 4096, "logger: message of %zu characters", strlen(message));
    messages++;
    if (tracing) fprintf(stderr, "  log [%s] %d: %s\n", category, (int)status, message);
}


/* ---------------------------------------------------------------- the calls of the face */

/* fmi3InstantiateCoSimulation (or another interface type's) into an empty slot, with valid arguments or
 * (sometimes) one invalid one. */
static void instantiate(Instance *inst, int valid_percent) {
    fmi3Boolean event_mode = false;
    const fmi3ValueReference required[2] = {1, 2};
    const fmi3ValueReference *required_vr = NULL;
    size_t n_required = 0;
    fmi3LogMessageCallback log = logger;
    int kind = 0; /* 1: Model Exchange, 2: Scheduled Execution */
    InstantiateArguments a;
    switch (instantiate_arguments(&a, valid_percent, 5)) {
        case 0: event_mode = true; a.invalid = 1; break;
        case 1: n_required = 1 + below(2); a.invalid = 1; break; /* NULL array, count > 0 */
        case 2: kind = 1 + (int)below(2); a.invalid = 1; break;
        case 3: log = NULL; break; /* valid: no messages */
        case 4: required_vr = required; n_required = 2; break; /* valid (ignored: no intermediate update) */
        default: break;
    }
    fmi3InstanceEnvironment environment = chance(20) ? NULL : (fmi3InstanceEnvironment)inst;
    note("fmi3Instantiate%s(name=%s, token=%s, resources=%s, eventModeUsed=%d, nRequired=%zu%s) -> c%d",
         kind == 1 ? "ModelExchange" : kind == 2 ? "ScheduledExecution" : "CoSimulation", name_text(&a), token_text(&a),
         a.resources ? a.resources : "NULL", (int)event_mode, n_required, log ? "" : ", no logger", index_of(inst));
    fmi3Instance c;
    if (kind == 1) c = fmi3InstantiateModelExchange(a.name, a.token, a.resources, boolean(), boolean(), environment, log);
    else if (kind == 2) c = fmi3InstantiateScheduledExecution(a.name, a.token, a.resources, boolean(), boolean(), environment,
                                                               log, NULL, NULL, NULL);
    else c = fmi3InstantiateCoSimulation(a.name, a.token, a.resources, boolean(), boolean(), event_mode, boolean(),
                                         required_vr, n_required, environment, log, NULL);
    instantiated(inst, c, &a);
    inst->has_logger = log != NULL;
}

/* fmi3EnterInitializationMode with its experiment arguments (FMI 2.0's fmi2SetupExperiment). */
static void call_setup(Instance *inst, int sane) {
    double start, stop, tolerance;
    experiment_arguments(sane, &start, &stop, &tolerance);
    const fmi3Boolean tolerance_defined = boolean(), stop_defined = boolean();
    note("fmi3EnterInitializationMode(c%d, %d, %.17g, %.17g, %d, %.17g)", index_of(inst), tolerance_defined, tolerance, start,
         stop_defined, stop);
    const fmi3Status status = checked(fmi3EnterInitializationMode(inst->c, tolerance_defined, tolerance, start, stop_defined,
                                                                  stop), "fmi3EnterInitializationMode");
    if (status <= fmi3Warning) inst->time = start;
    after(inst, status, STATE_INITIALIZATION_MODE);
}





static fmi3Status get_values(int kind, fmi3Instance c, const fmi3ValueReference vr[], size_t n, void *values,
                             size_t nValues) {
    switch (kind) {
        case 0: return fmi3GetFloat64(c, vr, n, values, nValues);
        case 1: return fmi3GetInt32(c, vr, n, values, nValues);
        case 2: return fmi3GetBoolean(c, vr, n, values, nValues);
        default: return fmi3GetString(c, vr, n, values, nValues);
    }
}

static fmi3Status set_values(int kind, fmi3Instance c, const fmi3ValueReference vr[], size_t n, const void *values,
                             size_t nValues) {
    switch (kind) {
        case 0: return fmi3SetFloat64(c, vr, n, values, nValues);
        case 1: return fmi3SetInt32(c, vr, n, values, nValues);
        case 2: return fmi3SetBoolean(c, vr, n, values, nValues);
        default: return fmi3SetString(c, vr, n, values, nValues);
    }
}

static void call_do_step(Instance *inst, int sane) {
    double t, dt;
    step_arguments(inst, sane, &t, &dt);
    const fmi3Boolean flag = boolean();
    fmi3Boolean event = true, terminate = true, early = true;
    fmi3Float64 last = NAN;
    const int null_out = sane || !chance(10) ? -1 : (int)below(4); /* one out-argument NULL */
    note("fmi3DoStep(c%d, t=%.17g, dt=%.17g, %d, out-argument %d NULL)", index_of(inst), t, dt, flag, null_out);
    const fmi3Status status = checked(fmi3DoStep(inst->c, t, dt, flag, null_out == 0 ? NULL : &event,
                                                 null_out == 1 ? NULL : &terminate, null_out == 2 ? NULL : &early,
                                                 null_out == 3 ? NULL : &last), "fmi3DoStep");
    if (status <= fmi3Warning) {
        CHECK(!event && !terminate && !early && last == t + dt, "fmi3DoStep: OK but out-arguments %d %d %d %.17g", event,
              terminate, early, last);
    }
    if (status <= fmi3Warning) inst->time = t + dt;
    after(inst, status, status <= fmi3Warning ? STATE_STEP_MODE : 0);
    if (status <= fmi3Warning && chance(10)) roundtrip(inst);
}

/* Functions of capabilities this FMU declares false, or of other interface types: always an error. */
static void call_unsupported(Instance *inst, int which) {
    const size_t n = pick_count(), m = pick_count();
    fmi3ValueReference *a = vr_array(n, VAR_REAL, 10), *b = vr_array(m, VAR_REAL, 10);
    fmi3Float64 *x = exact(m, sizeof(fmi3Float64), 10), *y = exact(n, sizeof(fmi3Float64), 10);
    fmi3Int32 *order = exact(n, sizeof(fmi3Int32), 10);
    fmi3UInt64 *counters = exact(n, sizeof(fmi3UInt64), 10), *resolutions = exact(n, sizeof(fmi3UInt64), 10);
    fmi3IntervalQualifier *qualifiers = exact(n, sizeof(fmi3IntervalQualifier), 10);
    fmi3Boolean *clocks = exact(n, sizeof(fmi3Boolean), 10);
    for (size_t i = 0; clocks && i < n; i++) clocks[i] = below(2) ? true : false;
    fmi3Boolean f1, f2, f3, f4, f5;
    fmi3Float64 t = 0;
    size_t count = 0;
    fmi3Status status;
    switch (which) {
        case 0: note("fmi3GetDirectionalDerivative(c%d, %zu, %zu)", index_of(inst), n, m);
            status = fmi3GetDirectionalDerivative(inst->c, a, n, b, m, x, m, y, n); break;
        case 1: note("fmi3GetAdjointDerivative(c%d, %zu, %zu)", index_of(inst), n, m);
            status = fmi3GetAdjointDerivative(inst->c, a, n, b, m, y, n, x, m); break;
        case 2: note("fmi3GetOutputDerivatives(c%d, %zu)", index_of(inst), n);
            status = fmi3GetOutputDerivatives(inst->c, a, n, order, y, n); break;
        case 3: note("fmi3GetClock(c%d, %zu)", index_of(inst), n);
            status = fmi3GetClock(inst->c, a, n, clocks); break;
        case 4: note("fmi3SetClock(c%d, %zu)", index_of(inst), n);
            status = fmi3SetClock(inst->c, a, n, clocks); break;
        case 5: note("fmi3GetIntervalDecimal(c%d, %zu)", index_of(inst), n);
            status = fmi3GetIntervalDecimal(inst->c, a, n, y, qualifiers); break;
        case 6: note("fmi3SetIntervalFraction(c%d, %zu)", index_of(inst), n);
            status = fmi3SetIntervalFraction(inst->c, a, n, counters, resolutions); break;
        case 7: note("fmi3GetShiftFraction(c%d, %zu)", index_of(inst), n);
            status = fmi3GetShiftFraction(inst->c, a, n, counters, resolutions); break;
        case 8: note("fmi3UpdateDiscreteStates(c%d)", index_of(inst));
            status = fmi3UpdateDiscreteStates(inst->c, &f1, &f2, &f3, &f4, &f5, &t); break;
        case 9: note("fmi3GetNumberOfVariableDependencies(c%d, %u)", index_of(inst), a && n ? a[0] : 1u);
            status = fmi3GetNumberOfVariableDependencies(inst->c, a && n ? a[0] : 1u, &count); break;
        case 10: note("fmi3SetTime(c%d)", index_of(inst));
            status = fmi3SetTime(inst->c, odd_real()); break;
        case 11: note("fmi3GetContinuousStates(c%d, %zu)", index_of(inst), n);
            status = fmi3GetContinuousStates(inst->c, y, n); break;
        case 12: note("fmi3CompletedIntegratorStep(c%d)", index_of(inst));
            status = fmi3CompletedIntegratorStep(inst->c, boolean(), &f1, &f2); break;
        default: note("fmi3ActivateModelPartition(c%d)", index_of(inst));
            status = fmi3ActivateModelPartition(inst->c, a && n ? a[0] : 1u, odd_real()); break;
    }
    checked(status, "an unsupported fmi3 function");
    if (which != 3 && which != 4) CHECK(status == fmi3Error, "unsupported function %d returned %d", which, (int)status);
    else if (n > 0 && a && clocks) CHECK(status == fmi3Error, "fmi3Get/SetClock of a value reference returned %d", (int)status);
    after(inst, status, 0);
    free(a); free(b); free(x); free(y); free(order); free(counters); free(resolutions); free(qualifiers); free(clocks);
}

/* The FMI 3.0 functions of call_null_component's which that the core does not call. */
static fmi3Status null_call(int which, NullArguments *a) {
    switch (which) {
        case 1: return fmi3EnterInitializationMode(NULL, false, 0, 0, false, 0);
        case 2: return fmi3EnterStepMode(NULL);
        case 3: return fmi3ExitInitializationMode(NULL);
        case 7: return fmi3SetInt32(NULL, a->vr, 1, a->i, 1);
        case 8: return fmi3GetBoolean(NULL, a->vr, 1, a->b, 1);
        case 9: return fmi3SetString(NULL, a->vr, 1, a->str, 1);
        case 14: return fmi3DoStep(NULL, 0, 1, true, a->b, a->b, a->b, a->r);
        case 15: return fmi3GetClock(NULL, a->vr, 1, a->b);
        case 16: return fmi3GetDirectionalDerivative(NULL, a->vr, 1, a->vr, 1, a->r, 1, a->r, 1);
        default: return fmi3EnterEventMode(NULL);
    }
}


static void face_call(Instance *inst, int which) {
    if (which == 0) call_unsupported(inst, (int)below(14));
    else if (which == 1) call_simple(inst, 4 + (int)below(6));
    else {
        note("fmi3GetVersion()");
        const char *version = fmi3GetVersion();
        CHECK(version && strcmp(version, fmi3Version) == 0, "fmi3GetVersion: %s", version ? version : "NULL");
        result(fmi3OK);
    }
}

static void face_setup(void) {} /* the logMessage callback is an argument of each instantiation */

/* ---------------------------------------------------------------- for the regression cases */

static fmi3Instance regression_instance(void) {
    fmi3Instance c = fmi3InstantiateCoSimulation("regression", INSTANTIATION_TOKEN, "", false, false, false, false, NULL, 0,
                                                 NULL, logger, NULL);
    if (!c) { fprintf(stderr, "regression: fmi3InstantiateCoSimulation failed\n"); exit(1); }
    return c;
}

static fmi3Status initialize(fmi3Instance c) {
    const fmi3Status status = fmi3EnterInitializationMode(c, false, 0, 0.0, false, 0);
    return status == fmi3OK ? fmi3ExitInitializationMode(c) : status;
}

static fmi3Status step(fmi3Instance c, double t, double dt) {
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    return fmi3DoStep(c, t, dt, true, &event, &terminate, &early, &last);
}

/* the independent variable time, value reference 0 */
static fmi3Status fmu_time(fmi3Instance c, fmi3Float64 *time) {
    const fmi3ValueReference time_vr = 0;
    return fmi3GetFloat64(c, &time_vr, 1, time, 1);
}
