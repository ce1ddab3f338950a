/* The body both fuzz drivers share: fuzz_driver.c (FMI 2.0) and fuzz3_driver.c (FMI 3.0) each include
 * it once, then define the calls of their own face (the prototypes below).
 *
 * Seeded random call sequences against one Co-Simulation FMU of this project, linked directly with
 * the FMU's own C sources and built by scripts/fuzz_fmi.py with AddressSanitizer and
 * UndefinedBehaviorSanitizer (see the drivers' headers for what is in scope). Here: the random
 * numbers, what the driver remembers of its instances, FMU states and serializations, the report of
 * a failed check or a death (FUZZ-CHECK-FAILED, FUZZ-DIED with the calls of the sequence), the
 * argument generators, the FMU state calls with their contract checks (an instance accepts only its
 * own live FMU states, freeing clears the pointer, the untouched bytes of a successful serialization
 * deserialize again, also right after a step), one sequence, the regression cases the faces share,
 * and main:
 *
 *   DRIVER --seed S --first K --count N [--max-calls M] [--leak-every L] [--sequence-timeout T] [--trace]
 *       runs sequences K .. K+N-1 of seed S (each sequence reseeds from (S, k), so any one of them
 *       replays alone with --first k --count 1 --trace) and prints
 *       "FUZZ-SUMMARY sequences=... calls=... messages=...".
 *   DRIVER --regression NAME | --regression all | --list-regressions
 *       fixed call sequences for the bugs this fuzzer found (see REGRESSIONS before main).
 *
 * On a sanitizer report or crash the driver prints "FUZZ-DIED sequence=k" and the calls of that
 * sequence (sanitizer death callback or signal handler); scripts/fuzz_fmi.py counts it and goes on
 * with sequence k+1. Leaks are looked for every --leak-every sequences (LeakSanitizer), a report
 * names the range of sequences since the last check. A sequence running longer than
 * --sequence-timeout seconds (default 20) dies as a hang.
 */
#ifndef FUZZ_CORE_H
#define FUZZ_CORE_H

#define _POSIX_C_SOURCE 200809L /* alarm() under -std=c99 */
#include <float.h>
#include <limits.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h> /* alarm */

#ifndef FMI_VERSION
#define FMI_VERSION 2
#endif

/* ---------------------------------------------------------------- the vocabulary of the face */

#define STR_(x) #x
#define STR(x) STR_(x) /* the name of a function of the vocabulary, e.g. STR(GET_STATE) */

#if FMI_VERSION == 3
#include "fmi3Functions.h"
typedef fmi3Status Status;
typedef fmi3Instance Component;
typedef fmi3FMUState FMUState;
typedef fmi3ValueReference ValueReference;
typedef fmi3Byte Byte;
typedef fmi3Float64 Real;
typedef fmi3Boolean Boolean;
typedef fmi3Int32 Integer;
typedef fmi3String String;
#define HAS_NVALUES 1
#define RESOURCES "/tmp/" /* resourcePath */
/* calls without arguments, by call_simple's ``which`` (0, entering initialization, takes the experiment) */
#define SIMPLE_CALLS {NULL, fmi3ExitInitializationMode, fmi3Terminate, fmi3Reset, fmi3EnterStepMode, fmi3EnterEventMode, \
                      fmi3EnterConfigurationMode, fmi3ExitConfigurationMode, fmi3EvaluateDiscreteStates, \
                      fmi3EnterContinuousTimeMode}
#define SIMPLE_NAMES {"fmi3EnterInitializationMode", "fmi3ExitInitializationMode", "fmi3Terminate", "fmi3Reset", \
                      "fmi3EnterStepMode", "fmi3EnterEventMode", "fmi3EnterConfigurationMode", "fmi3ExitConfigurationMode", \
                      "fmi3EvaluateDiscreteStates", "fmi3EnterContinuousTimeMode"}
#define SIMPLE_PHASES {STATE_INITIALIZATION_MODE, STATE_STEP_COMPLETE, STATE_TERMINATED, STATE_INSTANTIATED, 0, 0, 0, 0, 0, 0}
#define GET_NAMES {"fmi3GetFloat64", "fmi3GetInt32", "fmi3GetBoolean", "fmi3GetString"}
#define SET_NAMES {"fmi3SetFloat64", "fmi3SetInt32", "fmi3SetBoolean", "fmi3SetString"}
#define FMI "fmi3"
#define DRIVER "fuzz3_driver"
#define STATUS(name) fmi3##name
#define LAST_STATUS fmi3Fatal
#define ERRORS_ARE_LOGGED 1 /* every fmi3Error of an instance with a logMessage callback comes with a message */
#define GET_STATE fmi3GetFMUState
#define SET_STATE fmi3SetFMUState
#define FREE_STATE fmi3FreeFMUState
#define STATE_SIZE fmi3SerializedFMUStateSize
#define SERIALIZE fmi3SerializeFMUState
#define DESERIALIZE fmi3DeserializeFMUState
#define FREE_INSTANCE fmi3FreeInstance
#define RESET fmi3Reset
#define TERMINATE fmi3Terminate
#define SET_DEBUG_LOGGING fmi3SetDebugLogging
#define GET_REAL(c, vr, n, value) fmi3GetFloat64((c), (vr), (n), (value), (n))
#define SET_REAL(c, vr, n, value) fmi3SetFloat64((c), (vr), (n), (value), (n))
#else
#include "fmi2Functions.h"
typedef fmi2Status Status;
typedef fmi2Component Component;
typedef fmi2FMUstate FMUState;
typedef fmi2ValueReference ValueReference;
typedef fmi2Byte Byte;
typedef fmi2Real Real;
typedef fmi2Boolean Boolean;
typedef fmi2Integer Integer;
typedef fmi2String String;
#define HAS_NVALUES 0
#define RESOURCES "file:///tmp" /* fmuResourceLocation */
#define SIMPLE_CALLS {fmi2EnterInitializationMode, fmi2ExitInitializationMode, fmi2Terminate, fmi2Reset, fmi2CancelStep}
#define SIMPLE_NAMES {"fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", \
                      "fmi2CancelStep"}
#define SIMPLE_PHASES {STATE_INITIALIZATION_MODE, STATE_STEP_COMPLETE, STATE_TERMINATED, STATE_INSTANTIATED, 0}
#define GET_NAMES {"fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString"}
#define SET_NAMES {"fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString"}
#define FMI "fmi2"
#define DRIVER "fuzz_driver"
#define STATUS(name) fmi2##name
#define LAST_STATUS fmi2Pending
#define ERRORS_ARE_LOGGED 0
#define GET_STATE fmi2GetFMUstate
#define SET_STATE fmi2SetFMUstate
#define FREE_STATE fmi2FreeFMUstate
#define STATE_SIZE fmi2SerializedFMUstateSize
#define SERIALIZE fmi2SerializeFMUstate
#define DESERIALIZE fmi2DeSerializeFMUstate
#define FREE_INSTANCE fmi2FreeInstance
#define RESET fmi2Reset
#define TERMINATE fmi2Terminate
#define SET_DEBUG_LOGGING fmi2SetDebugLogging
#define GET_REAL(c, vr, n, value) fmi2GetReal((c), (vr), (n), (value))
#define SET_REAL(c, vr, n, value) fmi2SetReal((c), (vr), (n), (value))
#endif
#include "variables.h" /* the FMU's generated table: N_VARIABLES, VARIABLES, INSTANTIATION_TOKEN */

#if defined(__SANITIZE_ADDRESS__)
#include <sanitizer/common_interface_defs.h>
#include <sanitizer/lsan_interface.h>
#define HAVE_SANITIZERS 1
#else
#define HAVE_SANITIZERS 0
#endif

#define MAX_INSTANCES 3 /* live instances per sequence */
#define N_STATE_SLOTS 3 /* FMU states the driver holds per instance */
#define N_SERIALS 4 /* valid serializations kept per sequence */
#define N_FOREIGN 4 /* foreign "FMU states" per sequence: garbage memory, stale pointers */
#define RING 512 /* calls remembered for the report */
#define TEXT 200 /* characters per remembered call */
#define EXIT_CHECK 3 /* exit status of a failed contract check */

typedef struct Instance Instance;

/* ---------------------------------------------------------------- defined by each driver */

static Boolean boolean(void); /* a random Boolean argument */
/* Instantiate into an empty slot, with valid arguments or (sometimes, 100 - valid_percent) one invalid one. */
static void instantiate(Instance *inst, int valid_percent);
static void call_setup(Instance *inst, int sane); /* the experiment's times */
/* 0: enter initialization, 1: exit it, 2: terminate, 3: reset, 4..: the face's own simple calls */
static void call_simple(Instance *inst, int which);
/* Get / set values of kind 0: Real, 1: Integer, 2: Boolean, 3: String (nValues: FMI 3.0's). */
static Status get_values(int kind, Component c, const ValueReference vr[], size_t n, void *values, size_t nValues);
static Status set_values(int kind, Component c, const ValueReference vr[], size_t n, const void *values, size_t nValues);
static void call_do_step(Instance *inst, int sane);
/* The face's own calls: 0 the unsupported functions, 1 its status / mode calls, 2 its version. */
static void face_call(Instance *inst, int which);
static void face_setup(void); /* before the first call (the FMI 2.0 callbacks) */
static Component regression_instance(void); /* instantiated with valid arguments and the logger */
static Status initialize(Component c); /* the experiment from time 0, initialization mode and out of it */
static Status step(Component c, double t, double dt);
static Status fmu_time(Component c, Real *time); /* the FMU's time, as the face tells it */

/* ---------------------------------------------------------------- random numbers (splitmix64) */

static uint64_t rng;

static uint64_t mix64(uint64_t z) {
    z += 0x9e3779b97f4a7c15ull;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

static uint64_t next64(void) {
    rng += 0x9e3779b97f4a7c15ull;
    return mix64(rng);
}

static uint32_t below(uint32_t n) { return n ? (uint32_t)(next64() % n) : 0; } /* 0 .. n-1 */
static int chance(int percent) { return (int)below(100) < percent; }
static double uniform(double low, double high) { return low + (high - low) * ((double)(next64() >> 11) / 9007199254740992.0); }

/* ---------------------------------------------------------------- what the driver remembers */

typedef struct {
    FMUState state;
    int phase; /* ModelState when it was saved, 0: unknown */
    double time;
} StateSlot;

struct Instance {
    Component c; /* NULL: empty */
    int phase; /* the driver's guess of the instance's ModelState, 0: unknown */
    double time; /* the driver's guess of the FMU time */
    StateSlot states[N_STATE_SLOTS];
    int has_logger; /* instantiated with a logger: with ERRORS_ARE_LOGGED every error must come with a message */
};

typedef struct {
    unsigned char *bytes; /* a successful SERIALIZE, exact size */
    size_t size;
    int phase;
    double time;
} Serial;

static Instance instances[MAX_INSTANCES];
static Serial serials[N_SERIALS];
static void *foreign[N_FOREIGN]; /* pointers that are not FMU states of any live instance */
static int foreign_owned[N_FOREIGN]; /* 1: driver memory to free; 0: a stale (freed) state pointer */
static ModelVariables start_values; /* from the generated set_start_values */

static unsigned long long current_sequence, calls, messages;
static unsigned long long messages_at_call; /* messages before the latest noted call */
static int tracing;
static char ring[RING][TEXT];
static unsigned ring_count;

static void dump_calls(void) {
    const unsigned first = ring_count > RING ? ring_count - RING : 0;
    fprintf(stderr, "FUZZ-CALLS of sequence %llu (%u calls%s):\n", current_sequence, ring_count,
            first ? ", oldest dropped" : "");
    for (unsigned i = first; i < ring_count; i++) fprintf(stderr, "  %4u %s\n", i, ring[i % RING]);
}

/* Remember one call (printf-style text); with --trace also print it at once. */
static void note(const char *format, ...) {
    char *line = ring[ring_count % RING];
    va_list args;
    va_start(args, format);
    vsnprintf(line, TEXT, format, args);
    va_end(args);
    ring_count++;
    calls++;
    messages_at_call = messages;
    if (tracing) fprintf(stderr, "call %s\n", line);
}

static void result(Status status) {
    if (tracing) fprintf(stderr, "  -> %d\n", (int)status);
    char *line = ring[(ring_count - 1) % RING];
    const size_t used = strlen(line);
    if (used + 8 < TEXT) snprintf(line + used, TEXT - used, " -> %d", (int)status);
}

static void check_failed(const char *file, int line, const char *format, ...) {
    fprintf(stderr, "FUZZ-CHECK-FAILED sequence=%llu calls=%llu (%s:%d): ", current_sequence, calls, file, line);
    va_list args;
    va_start(args, format);
    vfprintf(stderr, format, args);
    va_end(args);
    fputc('\n', stderr);
    dump_calls();
    fflush(stderr);
    _Exit(EXIT_CHECK); /* no leak check at exit: the state of the FMU is unknown */
}

#define CHECK(cond, ...) do { if (!(cond)) check_failed(__FILE__, __LINE__, __VA_ARGS__); } while (0)

static Status checked(Status status, const char *function) {
    result(status);
    CHECK(status >= STATUS(OK) && status <= LAST_STATUS, "%s returned %d, not an " FMI "Status", function, (int)status);
    return status;
}

static void on_death(void) {
    fprintf(stderr, "FUZZ-DIED sequence=%llu calls=%llu\n", current_sequence, calls);
    dump_calls();
    fflush(stderr);
}

static void on_signal(int sig) {
    fprintf(stderr, "FUZZ-DIED sequence=%llu calls=%llu signal=%d%s\n", current_sequence, calls, sig,
            sig == SIGALRM ? " (hang: the sequence ran longer than --sequence-timeout)" : "");
    dump_calls();
    fflush(stderr);
    signal(sig, SIG_DFL);
    raise(sig);
}

/* ---------------------------------------------------------------- argument generators */

static const double ODD_REALS[] = {
    0.0, -0.0, 1.0, -1.0, NAN, -NAN, INFINITY, -INFINITY, DBL_MAX, -DBL_MAX, DBL_MIN, -DBL_MIN,
    4.9406564584124654e-324, 1e300, -1e300, 1e-300, 2147483648.0, -2147483649.0, 9.3e18, 0.5, 1e6,
};
#define N_ODD_REALS (sizeof ODD_REALS / sizeof ODD_REALS[0])

static const int ODD_INTEGERS[] = {0, 1, 2, -1, 3, INT_MAX, INT_MIN, INT_MAX - 1, INT_MIN + 1, 255, 65536};
#define N_ODD_INTEGERS (sizeof ODD_INTEGERS / sizeof ODD_INTEGERS[0])

static double odd_real(void) { return ODD_REALS[below(N_ODD_REALS)]; }

static double start_of(const VariableInfo *info) {
    const char *p = (const char *)&start_values + info->offset;
    return info->type == VAR_REAL ? *(const double *)p : (double)*(const int *)p;
}

/* A plausible value of a variable: near its start value, inside its bounds. */
static double sane_value(const VariableInfo *info) {
    double x = start_of(info);
    if (info->type == VAR_INTEGER) {
        if (isfinite(info->min) && isfinite(info->max)) return info->min + below((uint32_t)(info->max - info->min + 1));
        return x;
    }
    x = x * uniform(0.5, 1.5) + uniform(-0.5, 0.5);
    if (x < info->min) x = info->min;
    if (x > info->max) x = info->max;
    return x;
}

/* A value to set for this Real variable (NULL: of any): mostly plausible, often hostile. */
static double real_for(const VariableInfo *info) {
    switch (below(10)) {
        case 0: case 1: return odd_real();
        case 2: return info ? info->min : uniform(-10, 10);
        case 3: return info ? info->max : uniform(-1e6, 1e6);
        case 4: return info ? nextafter(info->max, INFINITY) : uniform(-1, 1);
        case 5: return info ? nextafter(info->min, -INFINITY) : uniform(-1, 1);
        default: return info ? sane_value(info) : uniform(-2, 2);
    }
}

static int integer_for(const VariableInfo *info) {
    if (info && chance(60)) return (int)sane_value(info);
    return chance(70) ? ODD_INTEGERS[below(N_ODD_INTEGERS)] : (int)(int32_t)(uint32_t)next64();
}

/* A variable of this type (-1: any), or NULL if there is none. */
static const VariableInfo *pick_variable(int type) {
    for (int tries = 0; tries < 16; tries++) {
        const VariableInfo *info = &VARIABLES[below(N_VARIABLES)];
        if (type < 0 || (int)info->type == type) return info;
    }
    return NULL;
}

/* A value reference: mostly of the wanted type, sometimes of another, sometimes unknown. */
static ValueReference pick_vr(int type) {
    const int r = (int)below(100);
    if (r < 70) {
        const VariableInfo *info = pick_variable(type);
        if (info) return info->vr;
    }
    if (r < 80) return VARIABLES[below(N_VARIABLES)].vr;
    static const ValueReference odd[] = {0u, N_VARIABLES + 1u, N_VARIABLES + 2u, 1000u, UINT_MAX, UINT_MAX - 1u, 0x80000000u};
    return chance(70) ? odd[below(sizeof odd / sizeof odd[0])] : (ValueReference)next64();
}

/* nvr: usually up to the variable count, sometimes far beyond it (the buffers follow). */
static size_t pick_count(void) {
    const int r = (int)below(100);
    if (r < 8) return 0;
    if (r < 70) return 1 + below(N_VARIABLES);
    if (r < 92) return N_VARIABLES + 1 + below(3 * N_VARIABLES + 5);
    return 500 + below(4000);
}

/* An exact-size heap array of n value references (NULL for n == 0 with some luck, or on purpose). */
static ValueReference *vr_array(size_t n, int type, int null_percent) {
    if (chance(null_percent)) return NULL;
    ValueReference *vr = malloc((n ? n : 1) * sizeof *vr);
    CHECK(vr != NULL, "out of memory");
    for (size_t i = 0; i < n; i++) vr[i] = pick_vr(type);
    return vr;
}

static void *exact(size_t n, size_t size, int null_percent) {
    if (chance(null_percent)) return NULL;
    unsigned char *p = malloc(n ? n * size : 1);
    CHECK(p != NULL, "out of memory");
    for (size_t i = 0; i < n * size; i++) p[i] = (unsigned char)next64(); /* garbage: the FMU must not read it */
    return p;
}

/* ---------------------------------------------------------------- instantiation */

typedef struct {
    const char *name, *token, *resources;
    char long_name[3000];
    int invalid; /* an argument is invalid: the instantiation must fail */
} InstantiateArguments;

/* Valid arguments or (sometimes, 100 - valid_percent) one invalid name or token, or a long name
 * with '%' in it and no resources (valid but odd), or one of the face's own ``face_cases`` cases:
 * its number is returned for the face to apply (-1: none). */
static int instantiate_arguments(InstantiateArguments *a, int valid_percent, uint32_t face_cases) {
    a->name = "fuzz";
    a->token = INSTANTIATION_TOKEN;
    a->resources = RESOURCES;
    a->invalid = 0;
    if (chance(valid_percent)) return -1;
    const int r = (int)below(5 + face_cases);
    switch (r) {
        case 0: a->name = NULL; break;
        case 1: a->name = ""; break;
        case 2: a->token = NULL; break;
        case 3: a->token = "{00000000-0000-0000-0000-000000000000}"; break;
        case 4:
            memset(a->long_name, '%', sizeof a->long_name - 1);
            a->long_name[sizeof a->long_name - 1] = '\0';
            a->name = a->long_name;
            a->resources = NULL;
            return -1;
        default: return r - 5;
    }
    a->invalid = 1;
    return -1;
}

static const char *name_text(const InstantiateArguments *a) {
    return a->name ? (a->name == a->long_name ? "<3000 x %>" : a->name) : "NULL";
}

static const char *token_text(const InstantiateArguments *a) {
    return a->token ? (strcmp(a->token, INSTANTIATION_TOKEN) == 0 ? "ok" : a->token) : "NULL";
}

/* The slot after an instantiation that returned ``c``: NULL exactly for invalid arguments. */
static void instantiated(Instance *inst, Component c, const InstantiateArguments *a) {
    if (tracing) fprintf(stderr, "  -> %p\n", c);
    CHECK((c == NULL) == a->invalid, FMI "Instantiate returned %p for %s arguments", c, a->invalid ? "invalid" : "valid");
    memset(inst, 0, sizeof *inst);
    inst->c = c;
    inst->phase = c ? STATE_INSTANTIATED : 0;
}

/* ---------------------------------------------------------------- instances */

static Instance *live_instance(void) {
    int live[MAX_INSTANCES], n = 0;
    for (int i = 0; i < MAX_INSTANCES; i++) if (instances[i].c) live[n++] = i;
    return n ? &instances[live[below((uint32_t)n)]] : NULL;
}

static int index_of(const Instance *inst) { return inst ? (int)(inst - instances) : -1; }

static void forget_state_pointer(void *pointer) {
    /* a freed FMU state becomes a stale pointer the driver may pass again (only its value is used) */
    if (!pointer) return;
    for (int i = 0; i < N_FOREIGN; i++) {
        if (!foreign[i]) { foreign[i] = pointer; foreign_owned[i] = 0; return; }
    }
}

/* A pointer the FMU just handed out again is no longer stale. */
static void unstale(const void *pointer) {
    for (int i = 0; i < N_FOREIGN; i++) {
        if (foreign[i] == pointer && !foreign_owned[i]) foreign[i] = NULL;
    }
}


/* FREE_INSTANCE; the driver either frees its FMU states first or leaves them to the FMU. */
static void free_instance(Instance *inst) {
    const int leave_states = chance(50);
    for (int i = 0; i < N_STATE_SLOTS; i++) {
        StateSlot *s = &inst->states[i];
        if (!s->state) continue;
        if (!leave_states) {
            note(STR(FREE_STATE) "(c%d, &s%d)", index_of(inst), i);
            checked(FREE_STATE(inst->c, &s->state), STR(FREE_STATE));
        }
        if (leave_states) forget_state_pointer(s->state); /* gone with the instance */
        s->state = NULL;
    }
    note(STR(FREE_INSTANCE) "(c%d)%s", index_of(inst), leave_states ? " with its FMU states" : "");
    FREE_INSTANCE(inst->c);
    inst->c = NULL;
    inst->phase = 0;
}

/* ---------------------------------------------------------------- the calls */

static void roundtrip(Instance *inst);
static void call_get(Instance *inst, int kind);

/* The phase after a call: the driver's guess at the state machine. */
static void after(Instance *inst, Status status, int phase_on_success) {
    CHECK(!ERRORS_ARE_LOGGED || status != STATUS(Error) || !inst->has_logger || messages > messages_at_call,
          "%s without a logged message", FMI "Error");
    if (status == STATUS(Error) || status == STATUS(Fatal)) inst->phase = STATE_ERROR;
    else if (status <= STATUS(Warning) && phase_on_success) inst->phase = phase_on_success;
}

static void call_set_debug_logging(Instance *inst) {
    static const char *const names[] = {"logStatusError", "logModel", "logAll", "", NULL};
    const size_t n = chance(20) ? 0 : 1 + below(4);
    const char **categories = exact(n, sizeof(char *), 5);
    for (size_t i = 0; categories && i < n; i++) categories[i] = names[chance(80) ? below(2) : below(5)];
    const Boolean on = boolean();
    note(STR(SET_DEBUG_LOGGING) "(c%d, %d, %zu, %s)", index_of(inst), on, n, categories ? "[...]" : "NULL");
    after(inst, checked(SET_DEBUG_LOGGING(inst->c, on, n, categories), STR(SET_DEBUG_LOGGING)), 0);
    free(categories);
}

/* The start and stop time and tolerance of an experiment: plausible (sane), or often hostile. */
static void experiment_arguments(int sane, double *start, double *stop, double *tolerance) {
    static const double far[] = {1e15, -1e15, 1e300, -1e300, DBL_MAX, -DBL_MAX, 4.9406564584124654e-324};
    *start = sane ? (chance(60) ? 0.0 : chance(75) ? uniform(-100, 100) : far[below(7)])
                  : (chance(50) ? odd_real() : uniform(-1e3, 1e3));
    *stop = sane ? *start + uniform(0, 1000) : (chance(50) ? odd_real() : uniform(-1e3, 1e3));
    *tolerance = chance(50) ? odd_real() : 1e-6;
}

/* A call without arguments (SIMPLE_CALLS); FMI 3.0's 0, entering initialization, is call_setup. */
static void call_simple(Instance *inst, int which) {
    static const char *const names[] = SIMPLE_NAMES;
    static const int phases[] = SIMPLE_PHASES;
    static Status (*const simple[])(Component) = SIMPLE_CALLS;
    if (!simple[which]) {
        call_setup(inst, 1);
        return;
    }
    note("%s(c%d)", names[which], index_of(inst));
    const Status status = checked(simple[which](inst->c), names[which]);
    if (which == 3 && status <= STATUS(Warning)) inst->time = 0.0;
    after(inst, status, phases[which]);
}

/* nValues (FMI 3.0): mostly the count of value references (all variables are scalars), sometimes not. */
static size_t pick_nvalues(size_t n) {
    if (!HAS_NVALUES) return n;
    if (chance(90)) return n;
    return chance(50) ? n + 1 + below(4) : (n ? below((uint32_t)n) : 1 + below(4));
}

static void call_get(Instance *inst, int kind) {
    static const char *const names[] = GET_NAMES;
    static const size_t sizes[] = {sizeof(Real), sizeof(Integer), sizeof(Boolean), sizeof(String)};
    const size_t n = pick_count(), nvalues = pick_nvalues(n);
    ValueReference *vr = vr_array(n, kind == 0 ? VAR_REAL : kind == 1 ? VAR_INTEGER : -1, n ? 4 : 40);
    void *value = exact(nvalues, sizes[kind], n ? 4 : 40);
    note("%s(c%d, %s, nvr=%zu, %s, nValues=%zu)%s%u", names[kind], index_of(inst), vr ? "vr" : "NULL", n,
         value ? "value" : "NULL", nvalues, vr && n ? " vr[0]=" : "", vr && n ? vr[0] : 0u);
    after(inst, checked(get_values(kind, inst->c, vr, n, value, nvalues), names[kind]), 0);
    free(vr);
    free(value);
}

static void call_set(Instance *inst, int kind, int sane) {
    static const char *const names[] = SET_NAMES;
    static const char *const strings[] = {"", "0", "%s%n%s", "logModel", NULL};
    size_t n;
    ValueReference *vr;
    if (sane) { /* one or a few variables of the type that may be set now, plausible values */
        n = 1 + below(3);
        vr = malloc(n * sizeof *vr);
        CHECK(vr != NULL, "out of memory");
        for (size_t i = 0; i < n; i++) {
            const VariableInfo *info = NULL;
            for (int tries = 0; tries < 32 && !info; tries++) {
                const VariableInfo *candidate = pick_variable(kind == 0 ? VAR_REAL : VAR_INTEGER);
                if (candidate && (candidate->settable_in & inst->phase)) info = candidate;
            }
            vr[i] = info ? info->vr : pick_vr(kind == 0 ? VAR_REAL : VAR_INTEGER);
        }
    } else {
        n = pick_count();
        vr = vr_array(n, kind == 0 ? VAR_REAL : kind == 1 ? VAR_INTEGER : -1, n ? 4 : 40);
    }
    void *value = NULL;
    double first = 0.0;
    const size_t nvalues = sane ? n : pick_nvalues(n);
    if (!chance(sane ? 0 : (n ? 4 : 40))) {
        value = exact(nvalues, kind == 0 ? sizeof(Real) : kind == 1 ? sizeof(Integer) : kind == 2 ? sizeof(Boolean) : sizeof(String), 0);
        for (size_t i = 0; i < nvalues; i++) {
            const VariableInfo *info = vr && i < n && vr[i] >= 1 && vr[i] <= N_VARIABLES ? &VARIABLES[vr[i] - 1] : NULL;
            switch (kind) {
                case 0: ((Real *)value)[i] = sane && info ? sane_value(info) : real_for(info); break;
                case 1: ((Integer *)value)[i] = sane && info ? (int)sane_value(info) : integer_for(info); break;
                case 2: ((Boolean *)value)[i] = boolean(); break;
                default: ((String *)value)[i] = strings[below(5)]; break;
            }
        }
        if (nvalues && kind == 0) first = ((Real *)value)[0];
        if (nvalues && kind == 1) first = ((Integer *)value)[0];
    }
    note("%s(c%d, %s, nvr=%zu, %s, nValues=%zu)%s%u = %.17g", names[kind], index_of(inst), vr ? "vr" : "NULL", n,
         value ? "value" : "NULL", nvalues, vr && n ? " vr[0]=" : "", vr && n ? vr[0] : 0u, first);
    after(inst, checked(set_values(kind, inst->c, vr, n, value, nvalues), names[kind]), 0);
    free(vr);
    free(value);
}

/* The arguments of a step from the instance's time: plausible (sane), or often hostile. */
static void step_arguments(const Instance *inst, int sane, double *t, double *dt) {
    static const double odd_steps[] = {0.0, -0.0, -1.0, NAN, INFINITY, -INFINITY, 1e-300, 4.9406564584124654e-324,
                                       1e300, DBL_MAX, 1e6, 1e-9, 1e3};
    static const double large[] = {1e300, DBL_MAX, 1e15, 1e-300};
    *t = inst->time;
    *dt = chance(95) ? uniform(0.01, 2.0) : large[below(4)]; /* legal, but extreme */
    if (!sane) {
        if (chance(50)) *dt = odd_steps[below(sizeof odd_steps / sizeof odd_steps[0])];
        if (chance(30)) *t = chance(50) ? odd_real() : *t + uniform(-1, 1) * (chance(50) ? 1e-12 : 1.0);
    }
}

/* ---- FMU states */

static int owns(const Instance *inst, FMUState state) {
    for (int i = 0; state && i < N_STATE_SLOTS; i++) if (inst->states[i].state == state) return 1;
    return 0;
}

/* An FMU state argument: one of this instance's, another instance's, NULL or foreign memory.
 * *what says which ("own" and "NULL" are the only ones the FMU may accept). */
static FMUState pick_state(Instance *inst, const char **what) {
    const int r = (int)below(100);
    FMUState state = NULL;
    if (r < 70) state = inst->states[below(N_STATE_SLOTS)].state;
    else if (r < 80) {
        Instance *other = live_instance();
        state = other ? other->states[below(N_STATE_SLOTS)].state : NULL;
    }
    if (r < 85) {
        *what = !state ? "NULL" : owns(inst, state) ? "own" : "other instance's";
        return state;
    }
    const int i = (int)below(N_FOREIGN);
    if (!foreign[i]) { /* garbage memory of a random size: not made by the FMU */
        const size_t size = chance(50) ? 1 + below(16) : 1 + below(4096);
        foreign[i] = exact(size, 1, 0);
        foreign_owned[i] = 1;
    }
    *what = owns(inst, foreign[i]) ? "own" : foreign_owned[i] ? "foreign memory" : "stale (freed)";
    return foreign[i];
}

/* After GET_STATE or DESERIALIZE returned OK for &state, state == argument before:
 * NULL gives a new state (kept in slot s), else it must be one of this instance's, overwritten. */
static void got_state(Instance *inst, StateSlot *s, FMUState argument, const char *what, FMUState state,
                      const char *function, int phase, double time) {
    if (argument) CHECK(strcmp(what, "own") == 0 && state == argument, "%s accepted a %s FMU state to overwrite", function, what);
    else CHECK(state != NULL, "%s: OK but no FMU state", function);
    unstale(state);
    if (!argument) s->state = state; /* a state the slot held before is left to FREE_INSTANCE */
    for (int i = 0; i < N_STATE_SLOTS; i++) {
        if (inst->states[i].state == state) { inst->states[i].phase = phase; inst->states[i].time = time; }
    }
}

static void call_get_state(Instance *inst) {
    const int slot = (int)below(N_STATE_SLOTS);
    StateSlot *s = &inst->states[slot];
    const int null_pointer = chance(3);
    FMUState before = s->state;
    const char *what = before ? "own" : "NULL";
    FMUState argument = before;
    if (!null_pointer && chance(10)) argument = pick_state(inst, &what); /* overwrite something odd */
    note(STR(GET_STATE) "(c%d, %s) into s%d holding %s", index_of(inst), null_pointer ? "NULL" : "&state", slot, what);
    FMUState state = argument;
    const Status status = checked(GET_STATE(inst->c, null_pointer ? NULL : &state), STR(GET_STATE));
    after(inst, status, 0);
    if (null_pointer) return;
    if (status <= STATUS(Warning)) got_state(inst, s, argument, what, state, STR(GET_STATE), inst->phase, inst->time);
    else CHECK(state == argument, STR(GET_STATE) " failed but changed the state pointer");
}

static void call_set_state(Instance *inst) {
    const char *what;
    const FMUState state = pick_state(inst, &what);
    int phase = 0;
    double time = inst->time;
    for (int i = 0; i < N_STATE_SLOTS; i++) {
        if (state && inst->states[i].state == state) { phase = inst->states[i].phase; time = inst->states[i].time; }
    }
    note(STR(SET_STATE) "(c%d, %s state)", index_of(inst), what);
    const Status status = checked(SET_STATE(inst->c, state), STR(SET_STATE));
    if (status <= STATUS(Warning)) {
        inst->time = time;
        inst->phase = phase;
    } else {
        after(inst, status, 0);
    }
}

static void call_free_state(Instance *inst) {
    const char *what;
    FMUState state = pick_state(inst, &what);
    const FMUState given = state;
    const int null_pointer = chance(3);
    note(STR(FREE_STATE) "(c%d, %s) of a %s state", index_of(inst), null_pointer ? "NULL" : "&state", what);
    const Status status = checked(FREE_STATE(inst->c, null_pointer ? NULL : &state), STR(FREE_STATE));
    after(inst, status, 0);
    if (null_pointer) return;
    if (status <= STATUS(Warning)) {
        CHECK(state == NULL, STR(FREE_STATE) ": OK but the pointer is still %p", state);
        int found = 0;
        for (int i = 0; i < N_STATE_SLOTS; i++) {
            if (given && inst->states[i].state == given) { inst->states[i].state = NULL; found = 1; }
        }
        CHECK(found || given == NULL, STR(FREE_STATE) " freed a %s state", what);
        forget_state_pointer(given);
    } else {
        CHECK(state == given, STR(FREE_STATE) " failed but changed the pointer");
    }
}

static void call_state_size(Instance *inst) {
    const char *what;
    const FMUState state = pick_state(inst, &what);
    size_t *size = exact(1, sizeof(size_t), 5);
    note(STR(STATE_SIZE) "(c%d, %s state, %s)", index_of(inst), what, size ? "&size" : "NULL");
    const Status status = checked(STATE_SIZE(inst->c, state, size), STR(STATE_SIZE));
    if (status <= STATUS(Warning)) CHECK(*size > 0 && *size < (1u << 20), STR(STATE_SIZE) ": %zu bytes", *size);
    after(inst, status, 0);
    free(size);
}

static void call_serialize(Instance *inst) {
    const char *what;
    const int slot = (int)below(N_STATE_SLOTS);
    FMUState state = chance(85) ? inst->states[slot].state : pick_state(inst, &what);
    if (state == inst->states[slot].state) what = state ? "own" : "NULL";
    size_t size = 0;
    if (state && strcmp(what, "own") == 0) {
        note(STR(STATE_SIZE) "(c%d, s%d, &size)", index_of(inst), slot);
        if (checked(STATE_SIZE(inst->c, state, &size), STR(STATE_SIZE)) > STATUS(Warning)) {
            inst->phase = STATE_ERROR;
            return;
        }
    }
    const size_t correct = size;
    if (chance(25) || size == 0) { /* a wrong size, the buffer as large as announced */
        const int r = (int)below(4);
        size = r == 0 ? 0 : r == 1 ? (size ? size - 1 : 7) : r == 2 ? size + 1 + below(64) : below(512);
    }
    Byte *buffer = exact(size, 1, 4);
    note(STR(SERIALIZE) "(c%d, %s state, %s, %zu) (size %zu)", index_of(inst), what, buffer ? "buffer" : "NULL", size, correct);
    const Status status = checked(SERIALIZE(inst->c, state, buffer, size), STR(SERIALIZE));
    after(inst, status, 0);
    if (status <= STATUS(Warning) && buffer && correct && size == correct && strcmp(what, "own") == 0) {
        Serial *s = &serials[below(N_SERIALS)];
        free(s->bytes);
        s->bytes = (unsigned char *)buffer;
        s->size = size;
        s->phase = inst->states[slot].phase;
        s->time = inst->states[slot].time;
        return;
    }
    free(buffer);
}

/* A valid serialization of the instance's current state into the pool (through the FMI calls). */
static const Serial *fresh_serial(Instance *inst) {
    FMUState state = NULL;
    size_t size = 0;
    note(STR(GET_STATE) "(c%d, &temporary) for a serialization", index_of(inst));
    if (checked(GET_STATE(inst->c, &state), STR(GET_STATE)) > STATUS(Warning)) { inst->phase = STATE_ERROR; return NULL; }
    note(STR(STATE_SIZE) "(c%d, temporary, &size)", index_of(inst));
    Status status = checked(STATE_SIZE(inst->c, state, &size), STR(STATE_SIZE));
    unsigned char *bytes = status <= STATUS(Warning) ? malloc(size ? size : 1) : NULL;
    if (bytes) {
        note(STR(SERIALIZE) "(c%d, temporary, buffer, %zu)", index_of(inst), size);
        status = checked(SERIALIZE(inst->c, state, (Byte *)bytes, size), STR(SERIALIZE));
    }
    note(STR(FREE_STATE) "(c%d, &temporary)", index_of(inst));
    const Status freed = checked(FREE_STATE(inst->c, &state), STR(FREE_STATE));
    CHECK(status <= STATUS(Warning) && freed <= STATUS(Warning) && state == NULL, "serializing the current state failed");
    Serial *s = &serials[below(N_SERIALS)];
    free(s->bytes);
    s->bytes = bytes;
    s->size = size;
    s->phase = inst->phase;
    s->time = inst->time;
    return s;
}

/* Serialized bytes for DESERIALIZE: a valid serialization, damaged in one of many ways. */
static unsigned char *serialized_bytes(Instance *inst, size_t *size, int *untouched, const Serial **from) {
    const Serial *s = &serials[below(N_SERIALS)];
    if (!s->bytes || chance(20)) s = fresh_serial(inst);
    *untouched = 0;
    *from = s;
    if (!s || !s->bytes || chance(5)) { /* random bytes */
        *size = chance(20) ? 0 : below(600);
        return exact(*size, 1, 0);
    }
    size_t n = s->size;
    const int r = (int)below(8);
    if (r == 1) n = below((uint32_t)n); /* truncated */
    if (r == 2) n += 1 + below(64); /* extended */
    unsigned char *bytes = malloc(n ? n : 1);
    CHECK(bytes != NULL, "out of memory");
    for (size_t i = 0; i < n; i++) bytes[i] = i < s->size ? s->bytes[i] : (unsigned char)next64();
    switch (r) {
        case 0: *untouched = 1; break;
        case 3: { /* bit flips */
            const int flips = 1 + (int)below(8);
            for (int i = 0; i < flips; i++) { const size_t at = below((uint32_t)n); bytes[at] ^= (unsigned char)(1u << below(8)); }
            break;
        }
        case 4: case 5: { /* bytes set to random, 0x00, 0xff or small values */
            const int k = 1 + (int)below(4);
            for (int i = 0; i < k; i++) {
                const size_t at = below((uint32_t)n);
                const uint32_t v = below(4);
                bytes[at] = v == 0 ? 0x00 : v == 1 ? 0xff : v == 2 ? (unsigned char)below(4) : (unsigned char)next64();
            }
            break;
        }
        case 6: /* a double somewhere made NaN or inf */
            if (n >= 8) {
                const double odd = chance(50) ? NAN : (chance(50) ? INFINITY : -DBL_MAX);
                memcpy(bytes + 8 * below((uint32_t)(n / 8)), &odd, sizeof odd);
            }
            break;
        case 7: /* everything after the first 16..128 bytes random */
            for (size_t i = 16 + below(112); i < n; i++) bytes[i] = (unsigned char)next64();
            break;
        default: break;
    }
    *size = n;
    return bytes;
}

/* Property: the state the instance is in now serializes, and its bytes deserialize and restore. */
static void roundtrip(Instance *inst) {
    const Serial *s = fresh_serial(inst);
    if (!s) return;
    FMUState state = NULL;
    note(STR(DESERIALIZE) "(c%d, the bytes of the current state, %zu, &state)", index_of(inst), s->size);
    const Status status = checked(DESERIALIZE(inst->c, (const Byte *)s->bytes, s->size, &state), STR(DESERIALIZE));
    CHECK(status == STATUS(OK) && state != NULL, STR(DESERIALIZE) " refused the serialization of the current state");
    note(STR(SET_STATE) "(c%d, state)", index_of(inst));
    CHECK(checked(SET_STATE(inst->c, state), STR(SET_STATE)) == STATUS(OK), STR(SET_STATE) " refused it");
    note(STR(FREE_STATE) "(c%d, &state)", index_of(inst));
    CHECK(checked(FREE_STATE(inst->c, &state), STR(FREE_STATE)) == STATUS(OK) && state == NULL, STR(FREE_STATE) " refused it");
}

static void call_deserialize(Instance *inst) {
    size_t size;
    int untouched;
    const Serial *from;
    unsigned char *bytes = serialized_bytes(inst, &size, &untouched, &from);
    size_t announced = size;
    if (!untouched && chance(10)) announced = below((uint32_t)size + 1); /* claims fewer bytes than it has */
    const int null_bytes = chance(3), null_pointer = chance(3);
    const int slot = (int)below(N_STATE_SLOTS);
    StateSlot *s = &inst->states[slot];
    const char *what = s->state ? "own" : "NULL";
    FMUState argument = s->state;
    if (chance(10)) argument = pick_state(inst, &what);
    FMUState state = argument;
    note(STR(DESERIALIZE) "(c%d, %s%s, %zu of %zu, %s) into s%d holding %s", index_of(inst), null_bytes ? "NULL" : "bytes",
         untouched ? " (untouched)" : "", announced, size, null_pointer ? "NULL" : "&state", slot, what);
    const Status status = checked(DESERIALIZE(inst->c, null_bytes ? NULL : (Byte *)bytes, announced,
                                                              null_pointer ? NULL : &state), STR(DESERIALIZE));
    if (untouched && !null_bytes && !null_pointer && (argument == NULL || strcmp(what, "own") == 0)) {
        CHECK(status == STATUS(OK), STR(DESERIALIZE) " refused the untouched bytes of a serialization (status %d)", (int)status);
    }
    after(inst, status, 0);
    if (!null_pointer && status <= STATUS(Warning)) {
        got_state(inst, s, argument, what, state, STR(DESERIALIZE), untouched ? from->phase : 0,
                  untouched ? from->time : inst->time);
        if (chance(50)) { /* use what was accepted: restore it, then read and step */
            note(STR(SET_STATE) "(c%d, the deserialized state)", index_of(inst));
            const Status restored = checked(SET_STATE(inst->c, state), STR(SET_STATE));
            CHECK(restored <= STATUS(Warning), STR(SET_STATE) " refused a state " STR(DESERIALIZE) " accepted");
            inst->phase = untouched ? from->phase : 0;
            inst->time = untouched ? from->time : inst->time;
            call_get(inst, 0);
            call_do_step(inst, 1);
        }
    } else if (!null_pointer) {
        CHECK(state == argument, STR(DESERIALIZE) " failed but changed the state pointer");
    }
    free(bytes);
}


/* The arguments of a call with a NULL instance (arrays of one value; an FMU state that must stay NULL). */
typedef struct {
    ValueReference vr[1];
    Real r[1];
    Integer i[1];
    Boolean b[1];
    String str[1];
    FMUState state;
    Byte bytes[16];
} NullArguments;

/* Function ``which`` of the face's own with a NULL instance and ``a``. */
static Status null_call(int which, NullArguments *a);

/* Every function called with a NULL instance (0 .. 19; the face's own in null_call): an error, or
 * nothing for freeing the instance. */
static void call_null_component(void) {
    NullArguments a;
    memset(&a, 0, sizeof a);
    a.vr[0] = 1;
    a.str[0] = "";
    size_t size = 0;
    const int which = (int)below(20);
    note("%s function %d with a NULL instance", FMI, which);
    Status s;
    switch (which) {
        case 0: s = SET_DEBUG_LOGGING(NULL, 1, 0, NULL); break;
        case 4: s = TERMINATE(NULL); break;
        case 5: s = RESET(NULL); break;
        case 6: s = GET_REAL(NULL, a.vr, 1, a.r); break;
        case 10: s = GET_STATE(NULL, &a.state); break;
        case 11: s = SET_STATE(NULL, NULL); break;
        case 12: s = STATE_SIZE(NULL, NULL, &size); break;
        case 13: s = DESERIALIZE(NULL, a.bytes, sizeof a.bytes, &a.state); break;
        case 18: s = FREE_STATE(NULL, &a.state); break;
        case 19: FREE_INSTANCE(NULL); result(STATUS(OK)); return;
        default: s = null_call(which, &a); break;
    }
    checked(s, "an " FMI " function with a NULL instance");
    CHECK(s == STATUS(Error), "function %d with a NULL instance returned %d, not %sError", which, (int)s, FMI);
    CHECK(a.state == NULL, "function %d with a NULL instance wrote an FMU state", which);
}

/* A call that moves the instance along the legal order (with plausible arguments). */
static void legal_call(Instance *inst) {
    switch (inst->phase) {
        case STATE_INSTANTIATED:
            if (chance(30)) call_set(inst, below(4) ? 0 : 1, 1);
            else if (chance(40)) call_setup(inst, 1);
            else call_simple(inst, 0);
            break;
        case STATE_INITIALIZATION_MODE:
            if (chance(30)) call_set(inst, below(4) ? 0 : 1, 1);
            else if (chance(20)) call_get(inst, 0);
            else call_simple(inst, 1);
            break;
        case STATE_STEP_COMPLETE: { /* FMI 3.0: Step Mode */
            const int r = (int)below(100);
            if (r < 45) call_do_step(inst, 1);
            else if (r < 65) call_set(inst, 0, 1);
            else if (r < 75) call_get(inst, 0);
            else if (r < 85) call_get_state(inst);
            else if (r < 93) call_serialize(inst);
            else if (r < 97) call_deserialize(inst);
            else call_simple(inst, 2);
            break;
        }
        default: /* terminated, error or unknown: start again, or restore a state */
            if (chance(70)) call_simple(inst, 3);
            else call_set_state(inst);
            break;
    }
}

/* Any function with random (often hostile) arguments (the face's own in face_call). */
static void random_call(Instance *inst) {
    switch (below(30)) {
        case 0: call_set_debug_logging(inst); break;
        case 1: call_setup(inst, 0); break;
        case 2: call_simple(inst, 0); break;
        case 3: call_simple(inst, 1); break;
        case 4: call_simple(inst, 2); break;
        case 5: call_simple(inst, 3); break;
        case 6: call_simple(inst, 4); break;
        case 7: case 8: call_get(inst, (int)below(4)); break;
        case 9: case 10: case 11: call_set(inst, (int)below(4), 0); break;
        case 12: case 13: call_get_state(inst); break;
        case 14: case 15: call_set_state(inst); break;
        case 16: call_free_state(inst); break;
        case 17: call_state_size(inst); break;
        case 18: case 19: call_serialize(inst); break;
        case 20: case 21: case 22: call_deserialize(inst); break;
        case 23: face_call(inst, 0); break;
        case 24: case 25: call_do_step(inst, 0); break;
        case 26: face_call(inst, 1); break;
        case 27: call_null_component(); break;
        case 28: face_call(inst, 2); break;
        default: /* free this instance and make a new one (sometimes with bad arguments) */
            free_instance(inst);
            instantiate(inst, 70);
            break;
    }
}

static void clear_sequence(void) {
    for (int i = 0; i < MAX_INSTANCES; i++) if (instances[i].c) free_instance(&instances[i]);
    for (int i = 0; i < N_SERIALS; i++) { free(serials[i].bytes); serials[i].bytes = NULL; }
    for (int i = 0; i < N_FOREIGN; i++) {
        if (foreign_owned[i]) free(foreign[i]);
        foreign[i] = NULL;
        foreign_owned[i] = 0;
    }
}

static void run_sequence(uint64_t seed, unsigned long long k, unsigned max_calls) {
    rng = mix64(seed ^ mix64(k + 0x5eed));
    current_sequence = k;
    ring_count = 0;
    const int n = 1 + (int)below(MAX_INSTANCES);
    for (int i = 0; i < n; i++) instantiate(&instances[i], 90);
    const unsigned length = 1 + below(max_calls);
    static const int legal_percents[] = {20, 50, 80, 95}; /* how hostile this sequence is */
    const int legal_percent = legal_percents[below(4)];
    for (unsigned j = 0; j < length; j++) {
        Instance *inst = live_instance();
        if (!inst) { /* every instantiation failed: try again */
            instantiate(&instances[below(MAX_INSTANCES)], 90);
            continue;
        }
        if (chance(legal_percent)) legal_call(inst);
        else random_call(inst);
    }
    clear_sequence();
}

/* ---------------------------------------------------------------- regression cases */

/* Each case: a fixed call sequence for one bug found by this fuzzer, with the statuses FMI requires.
 * They run under the sanitizers like the random sequences (tests/test_fuzz_fmi.py). */

static int failures;

#define EXPECT(cond) do { if (!(cond)) { fprintf(stderr, "regression %s:%d: %s\n", __func__, __LINE__, #cond); failures++; } } while (0)

static Component initialized_instance(void) {
    Component c = regression_instance();
    if (initialize(c) != STATUS(OK)) {
        fprintf(stderr, "regression: initialization failed\n");
        exit(1);
    }
    return c;
}

static void regression_smoke(void) { /* the legal order, as a baseline */
    Component c = initialized_instance();
    EXPECT(step(c, 0.0, 1.0) == STATUS(OK));
    EXPECT(TERMINATE(c) == STATUS(OK));
    FREE_INSTANCE(c);
}

/* Bug 1: an FMUstate argument was trusted: the wrapper read a magic number through any pointer, so
 * foreign memory smaller than that was read out of bounds (heap-buffer-overflow in checked_state),
 * and a freed state was read after free. Now an instance accepts only the states on its own list. */
static void regression_foreign_state_pointer(void) {
    Component c = initialized_instance();
    unsigned char *tiny = malloc(1), *small = malloc(3);
    tiny[0] = 0x31; small[0] = 0x31; small[1] = 0x54; small[2] = 0x53;
    void *const foreign_states[] = {tiny, small};
    size_t size = 0;
    Byte bytes[1024] = {0};
    for (int i = 0; i < 2; i++) {
        FMUState state = foreign_states[i];
        EXPECT(SET_STATE(c, state) == STATUS(Error));
        EXPECT(GET_STATE(c, &state) == STATUS(Error) && state == foreign_states[i]);
        EXPECT(STATE_SIZE(c, state, &size) == STATUS(Error));
        EXPECT(SERIALIZE(c, state, bytes, sizeof bytes) == STATUS(Error));
        EXPECT(FREE_STATE(c, &state) == STATUS(Error) && state == foreign_states[i]);
        EXPECT(RESET(c) == STATUS(OK));
    }
    free(tiny);
    free(small);
    FREE_INSTANCE(c);
}

/* Bug 1, freed state: a copy of the pointer to a freed FMU state is refused without reading it. */
static void regression_stale_state_pointer(void) {
    Component c = initialized_instance();
    FMUState state = NULL;
    EXPECT(GET_STATE(c, &state) == STATUS(OK) && state != NULL);
    FMUState copy = state;
    EXPECT(FREE_STATE(c, &state) == STATUS(OK) && state == NULL);
    EXPECT(SET_STATE(c, copy) == STATUS(Error));
    EXPECT(RESET(c) == STATUS(OK));
    EXPECT(FREE_STATE(c, &copy) == STATUS(Error)); /* no double free */
    FREE_INSTANCE(c);
}

/* Bug 1, another instance's state: freeing it through the wrong instance freed it under its owner,
 * whose next use of it was a use after free. Now the other instance refuses it. */
static void regression_other_instance_state(void) {
    Component a = initialized_instance(), b = initialized_instance();
    FMUState state = NULL;
    EXPECT(GET_STATE(a, &state) == STATUS(OK));
    FMUState copy = state;
    EXPECT(FREE_STATE(b, &copy) == STATUS(Error) && copy == state);
    EXPECT(SET_STATE(b, state) == STATUS(Error));
    EXPECT(SET_STATE(a, state) == STATUS(OK)); /* still the owner's */
    EXPECT(FREE_STATE(a, &state) == STATUS(OK) && state == NULL);
    FREE_INSTANCE(a);
    FREE_INSTANCE(b);
}

/* Bug 2: FREE_INSTANCE did not free the FMU states the environment had not freed (FMI 2.0:
 * it frees all memory the FMU allocated), a leak LeakSanitizer reports. */
static void regression_states_left_to_free_instance(void) {
    Component c = initialized_instance();
    FMUState first = NULL, second = NULL, restored = NULL;
    EXPECT(GET_STATE(c, &first) == STATUS(OK));
    EXPECT(step(c, 0.0, 0.5) == STATUS(OK));
    EXPECT(GET_STATE(c, &second) == STATUS(OK));
    size_t size = 0;
    EXPECT(STATE_SIZE(c, second, &size) == STATUS(OK));
    Byte *bytes = malloc(size);
    EXPECT(SERIALIZE(c, second, bytes, size) == STATUS(OK));
    EXPECT(DESERIALIZE(c, bytes, size, &restored) == STATUS(OK));
    EXPECT(FREE_STATE(c, &second) == STATUS(OK)); /* one freed, two left to FREE_INSTANCE */
    free(bytes);
    FREE_INSTANCE(c);
}

/* Serialize the instance's current state into a new exact-size buffer. */
static unsigned char *serialize_now(Component c, size_t *size) {
    FMUState state = NULL;
    *size = 0;
    EXPECT(GET_STATE(c, &state) == STATUS(OK));
    EXPECT(STATE_SIZE(c, state, size) == STATUS(OK));
    unsigned char *bytes = malloc(*size);
    EXPECT(bytes && SERIALIZE(c, state, (Byte *)bytes, *size) == STATUS(OK));
    EXPECT(FREE_STATE(c, &state) == STATUS(OK));
    return bytes;
}

/* Bug 3: DESERIALIZE copied the bool "outputs dirty" from the bytes unchecked; a byte
 * other than 0 or 1 there was accepted and loading it later (getting a Real, stepping) is undefined
 * behaviour. The byte is found as the one difference between the serializations of a state with
 * fresh outputs and of the same state after setting an unchanged input value. */
static void regression_deserialize_invalid_bool(void) {
    Component c = initialized_instance();
    const VariableInfo *input = NULL;
    for (int i = 0; i < N_VARIABLES && !input; i++) {
        if (VARIABLES[i].type == VAR_REAL && (VARIABLES[i].settable_in & STATE_STEP_COMPLETE)) input = &VARIABLES[i];
    }
    EXPECT(input != NULL);
    Real value = 0;
    EXPECT(GET_REAL(c, &input->vr, 1, &value) == STATUS(OK)); /* outputs calculated: not dirty */
    size_t n_clean, n_dirty;
    unsigned char *clean = serialize_now(c, &n_clean);
    EXPECT(SET_REAL(c, &input->vr, 1, &value) == STATUS(OK)); /* same value: only "dirty" changes */
    unsigned char *dirty = serialize_now(c, &n_dirty);
    EXPECT(n_clean == n_dirty);
    size_t differences = 0, at = 0;
    for (size_t i = 0; i < n_clean && n_clean == n_dirty; i++) if (clean[i] != dirty[i]) { differences++; at = i; }
    EXPECT(differences == 1);
    for (int bad = 2; bad < 256 && differences == 1; bad += 97) {
        clean[at] = (unsigned char)bad;
        FMUState state = NULL;
        EXPECT(DESERIALIZE(c, (Byte *)clean, n_clean, &state) == STATUS(Error));
        EXPECT(state == NULL);
        EXPECT(RESET(c) == STATUS(OK));
        if (state) { /* before the fix: accepted, and the next get loads the invalid bool */
            SET_STATE(c, state);
            GET_REAL(c, &input->vr, 1, &value);
            FREE_STATE(c, &state);
        }
    }
    free(clean);
    free(dirty);
    FREE_INSTANCE(c);
}
/* Bug 4: stepping accepted a step whose end t + dt overflows to inf: the FMU time became inf, and
 * the FMU state saved then could be serialized but DESERIALIZE refused the bytes ("corrupt"). Now
 * that step is refused. (The vessel needs h = DBL_MAX to take such a step at all.) */
static void regression_step_to_infinite_time(void) {
    Component c = regression_instance();
    for (int i = 0; i < N_VARIABLES; i++) {
        if (strcmp(VARIABLES[i].name, "h") == 0) {
            const Real h = DBL_MAX;
            EXPECT(SET_REAL(c, &VARIABLES[i].vr, 1, &h) == STATUS(OK));
        }
    }
    EXPECT(initialize(c) == STATUS(OK));
    EXPECT(step(c, 0.0, 1e300) == STATUS(OK)); /* large, but the time stays finite */
    size_t size;
    unsigned char *bytes = serialize_now(c, &size);
    FMUState state = NULL;
    EXPECT(DESERIALIZE(c, (Byte *)bytes, size, &state) == STATUS(OK));
    EXPECT(step(c, 1e300, DBL_MAX) == STATUS(Error)); /* 1e300 + DBL_MAX = inf */
    EXPECT(SET_STATE(c, state) == STATUS(OK)); /* back to t = 1e300 */
    Real time = 0;
    EXPECT(fmu_time(c, &time) == STATUS(OK) && time == 1e300);
    EXPECT(FREE_STATE(c, &state) == STATUS(OK));
    free(bytes);
    FREE_INSTANCE(c);
}

typedef struct { const char *name; void (*run)(void); } Regression;

static const Regression REGRESSIONS[] = {
    {"smoke", regression_smoke},
    {"foreign_state_pointer", regression_foreign_state_pointer},
    {"stale_state_pointer", regression_stale_state_pointer},
    {"other_instance_state", regression_other_instance_state},
    {"states_left_to_free_instance", regression_states_left_to_free_instance},
    {"deserialize_invalid_bool", regression_deserialize_invalid_bool},
    {"step_to_infinite_time", regression_step_to_infinite_time},
};
#define N_REGRESSIONS (sizeof REGRESSIONS / sizeof REGRESSIONS[0])

static int run_regressions(const char *name) {
    int found = 0;
    for (size_t r = 0; r < N_REGRESSIONS; r++) {
        if (strcmp(name, "all") != 0 && strcmp(name, REGRESSIONS[r].name) != 0) continue;
        found = 1;
        const int before = failures;
        ring_count = 0;
        REGRESSIONS[r].run();
#if HAVE_SANITIZERS
        if (__lsan_do_recoverable_leak_check()) { /* reported on stderr by LeakSanitizer */
            fprintf(stderr, "regression %s: memory leaked\n", REGRESSIONS[r].name);
            failures++;
        }
#endif
        printf("REGRESSION %s %s\n", REGRESSIONS[r].name, failures == before ? "ok" : "FAILED");
    }
    if (!found) { fprintf(stderr, "no regression named %s\n", name); return 2; }
    return failures ? 1 : 0;
}

/* ---------------------------------------------------------------- main */

static void leak_check(unsigned long long from, unsigned long long to) {
#if HAVE_SANITIZERS
    if (__lsan_do_recoverable_leak_check()) {
        fprintf(stderr, "FUZZ-DIED sequence=%llu calls=%llu leak in sequences %llu..%llu\n", to, calls, from, to);
        fflush(stderr);
        _Exit(1); /* LeakSanitizer already reported; no second report at exit */
    }
#else
    (void)from; (void)to;
#endif
}

static void usage(void) {
    fprintf(stderr, "usage: " DRIVER " --seed S --first K --count N [--max-calls M] [--leak-every L] [--sequence-timeout T] [--trace]\n"
                    "       " DRIVER " --regression NAME|all | --list-regressions\n");
    exit(2);
}

int main(int argc, char **argv) {
    uint64_t seed = 1;
    unsigned long long first = 0, count = 1000, leak_every = 1000;
    unsigned max_calls = 60, sequence_timeout = 20;
    const char *regression = NULL;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(a, "--trace") == 0) tracing = 1;
        else if (strcmp(a, "--list-regressions") == 0) {
            for (size_t r = 0; r < N_REGRESSIONS; r++) printf("%s\n", REGRESSIONS[r].name);
            return 0;
        } else if (!v) usage();
        else if (strcmp(a, "--seed") == 0) seed = strtoull(v, NULL, 0), i++;
        else if (strcmp(a, "--first") == 0) first = strtoull(v, NULL, 0), i++;
        else if (strcmp(a, "--count") == 0) count = strtoull(v, NULL, 0), i++;
        else if (strcmp(a, "--max-calls") == 0) max_calls = (unsigned)strtoul(v, NULL, 0), i++;
        else if (strcmp(a, "--leak-every") == 0) leak_every = strtoull(v, NULL, 0), i++;
        else if (strcmp(a, "--sequence-timeout") == 0) sequence_timeout = (unsigned)strtoul(v, NULL, 0), i++;
        else if (strcmp(a, "--regression") == 0) regression = v, i++;
        else usage();
    }
#if HAVE_SANITIZERS
    __sanitizer_set_death_callback(on_death);
#endif
    signal(SIGABRT, on_signal);
    signal(SIGSEGV, on_signal); /* only without sanitizers: AddressSanitizer installs its own */
    signal(SIGALRM, on_signal); /* the watchdog of one sequence */
    face_setup();
    set_start_values(&start_values);
    setvbuf(stderr, NULL, _IOLBF, 0);

    if (regression) return run_regressions(regression);

    unsigned long long checked_from = first;
    for (unsigned long long k = first; k < first + count; k++) {
        alarm(sequence_timeout); /* 0: no watchdog */
        run_sequence(seed, k, max_calls ? max_calls : 1);
        if (leak_every && (k - first + 1) % leak_every == 0) {
            leak_check(checked_from, k);
            checked_from = k + 1;
        }
    }
    if (checked_from < first + count) leak_check(checked_from, first + count - 1);
    printf("FUZZ-SUMMARY sequences=%llu calls=%llu messages=%llu\n", count, calls, messages);
    return 0;
}
#endif
