/* The Co-Simulation core of both FMI faces (cosim_core.h), for any model behind model.h.
 *
 * In the spirit of the Modelica Reference-FMUs: calls outside their allowed states return an error,
 * arguments are checked (null pointers, unknown value references, non-finite values, bounds, step
 * sizes), messages go through the environment's logger, and every error puts the instance into the
 * error state, where the faces allow only freeing, resetting, getting, debug logging and the FMU
 * state functions (setting a state saved before the error restores it). Each instance keeps the FMU
 * states it handed out in a list: a state argument is accepted only if it is on that list (a
 * foreign, freed or other instance's pointer is an error and is never dereferenced), and freeing the
 * instance frees the ones the environment did not. Variables live in the generated struct
 * ModelVariables, described by the generated table VARIABLES.
 *
 * Compiled once per face (fmu/build.py passes -DFMI_VERSION=3 for FMI 3.0); the block below is all
 * that differs: magic numbers (an instance or a serialized state of one face is refused by the
 * other), the name of Step Complete / Step Mode and the argument names of the messages.
 */
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cosim_core.h"

#if FMI_VERSION == 3
#define INSTANCE_MAGIC 0x56534c33u  /* "VSL3": a live ModelInstance of the FMI 3.0 face */
#define SERIAL_MAGIC 0x33534256u  /* "VBS3": a serialized FMU state of the FMI 3.0 face */
#define SERIAL_FACE "FMI 3.0, "
#define STEP_STATE_NAME "StepMode"
#define STATE_ARGUMENT "FMUState"
#define VR_ARGUMENT "valueReferences[]"
#define VALUES_ARGUMENT "values[]"
#define TIME_VR 0u /* the independent variable time (modelDescription.xml, fmu/fmi3.py) */
#else
#define INSTANCE_MAGIC 0x56534c31u  /* "VSL1": a live ModelInstance */
#define SERIAL_MAGIC 0x55534256u  /* "USBV": a serialized FMU state */
#define SERIAL_FACE ""
#define STEP_STATE_NAME "StepComplete"
#define STATE_ARGUMENT "FMUstate"
#define VR_ARGUMENT "vr[]"
#define VALUES_ARGUMENT "value[]"
#endif

#define SERIAL_VERSION 1u
#define TOKEN_LENGTH 64
#define MAX_MESSAGE_LENGTH 1024
/* outputs are (re)calculated on demand only where they are meaningful */
#define MASK_Calculate (STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE)

static const char *const LOG_CATEGORIES[] = {"logStatusError", "logModel"}; /* fmu/build.py LOG_CATEGORIES */
#define N_LOG_CATEGORIES (sizeof(LOG_CATEGORIES) / sizeof(LOG_CATEGORIES[0]))

struct SavedState {
    struct SavedState *next;
    InstanceData d;
};

typedef struct {
    uint32_t magic;
    uint32_t version;
    uint64_t size; /* bytes of the whole serialization, header included */
    char token[TOKEN_LENGTH]; /* INSTANTIATION_TOKEN of the FMU that wrote it */
} SerialHeader;

#define SERIAL_SIZE (sizeof(SerialHeader) + sizeof(InstanceData))

/* ---- logging ---- */

static int category_index(const char *category) {
    for (size_t i = 0; i < N_LOG_CATEGORIES; i++) {
        if (category && strcmp(category, LOG_CATEGORIES[i]) == 0) return (int)i;
    }
    return -1;
}

void fmu_log(ModelInstance *comp, fmi2Status status, const char *category, const char *format, ...) {
    if (!comp || !comp->logger) return;
    if (status < fmi2Error) {
        const int index = category_index(category);
        if (!comp->logging_on || index < 0 || !(comp->log_categories & (1u << index))) return;
    }
    char text[MAX_MESSAGE_LENGTH];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    face_log_message(comp, status, category, text);
}

static const char *state_name(ModelState state) {
    switch (state) {
        case STATE_INSTANTIATED: return "Instantiated";
        case STATE_INITIALIZATION_MODE: return "InitializationMode";
        case STATE_STEP_COMPLETE: return STEP_STATE_NAME;
        case STATE_STEP_IN_PROGRESS: return "StepInProgress";
        case STATE_STEP_FAILED: return "StepFailed";
        case STATE_STEP_CANCELED: return "StepCanceled";
        case STATE_TERMINATED: return "Terminated";
        case STATE_ERROR: return "Error";
        case STATE_FATAL: return "Fatal";
    }
    return "unknown";
}

/* ---- checks: each bool one is true when the call may go on ---- */

fmi2Status cosim_fail(ModelInstance *comp) {
    comp->d.state = STATE_ERROR;
    return fmi2Error;
}

bool cosim_is_live(const ModelInstance *comp) {
    return comp && comp->magic == INSTANCE_MAGIC;
}

bool cosim_allowed(ModelInstance *comp, int mask, const char *function) {
    if (comp->d.state & mask) return true;
    fmu_error(comp, "%s: not allowed in state %s", function, state_name(comp->d.state));
    return false;
}

bool cosim_not_null(ModelInstance *comp, const void *pointer, const char *function, const char *argument) {
    if (pointer) return true;
    fmu_error(comp, "%s: argument %s is NULL", function, argument);
    return false;
}

ModelInstance *cosim_begin(void *instance, int mask, const char *function) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!cosim_is_live(comp)) return NULL;
    if (cosim_allowed(comp, mask, function)) return comp;
    cosim_fail(comp);
    return NULL;
}

#define BEGIN(INSTANCE, MASK, FUNCTION)                                  \
    ModelInstance *comp = cosim_begin((INSTANCE), (MASK), (FUNCTION));   \
    if (!comp) return fmi2Error

static const VariableInfo *lookup(ModelInstance *comp, fmi2ValueReference vr, VariableType type, const char *function) {
#if FMI_VERSION == 3
    if (vr == TIME_VR && type == VAR_REAL) {
        fmu_error(comp, "%s: time (value reference 0) is the independent variable: it cannot be set", function);
        return NULL;
    }
#endif
    if (vr < 1 || vr > N_VARIABLES) {
        fmu_error(comp, "%s: unknown value reference %u", function, (unsigned)vr);
        return NULL;
    }
    const VariableInfo *info = &VARIABLES[vr - 1];
    if (info->type != type) {
        fmu_error(comp, "%s: value reference %u (%s) is not of this type", function, (unsigned)vr, info->name);
        return NULL;
    }
    return info;
}

/* Scalars only: nValues must equal nvr (FMI 2.0 passes nvr); arrays non-NULL when there is anything to do. */
static bool check_array_args(ModelInstance *comp, const void *vr, size_t nvr, const void *values, size_t nValues,
                             const char *function) {
    if (nValues != nvr) {
        fmu_error(comp, "%s: nValues = %zu differs from nValueReferences = %zu (all variables are scalars)", function,
                  nValues, nvr);
        return false;
    }
    if (nvr == 0) return true;
    return cosim_not_null(comp, vr, function, VR_ARGUMENT) && cosim_not_null(comp, values, function, VALUES_ARGUMENT);
}

static fmi2Status calculate_outputs(ModelInstance *comp) {
    if (!comp->d.outputs_dirty || !(comp->d.state & MASK_Calculate)) return fmi2OK;
    const fmi2Status status = model_calculate_outputs(comp);
    if (status > fmi2Warning) return cosim_fail(comp);
    comp->d.outputs_dirty = false;
    return status;
}

/* Settable in the current state, finite and within bounds: checked for all values before any is written. */
static bool check_set(ModelInstance *comp, const VariableInfo *info, double value, const char *function) {
    if (!(info->settable_in & comp->d.state)) {
        fmu_error(comp, "%s: %s cannot be set in state %s", function, info->name, state_name(comp->d.state));
        return false;
    }
    if (!isfinite(value)) {
        fmu_error(comp, "%s: %s = %g is not finite", function, info->name, value);
        return false;
    }
    if (value < info->min || value > info->max) {
        fmu_error(comp, "%s: %s = %.17g is outside [%g, %g]", function, info->name, value, info->min, info->max);
        return false;
    }
    return true;
}

static void reset_instance_data(ModelInstance *comp) {
    memset(&comp->d, 0, sizeof comp->d);
    comp->d.state = STATE_INSTANTIATED;
    comp->d.outputs_dirty = true;
    set_start_values(&comp->d.v);
    model_reset(comp);
}

/* ---- instance life cycle ---- */

bool cosim_name_ok(ModelInstance *probe, const char *instanceName, const char *function) {
    if (instanceName && instanceName[0]) return true;
    fmu_error(probe, "%s: instanceName must be a non-empty string", function);
    return false;
}

bool cosim_token_ok(ModelInstance *probe, const char *token, const char *what, const char *function) {
    if (token && strcmp(token, INSTANTIATION_TOKEN) == 0) return true;
    fmu_error(probe, "%s: %s %s does not match %s", function, what, token ? token : "(null)", INSTANTIATION_TOKEN);
    return false;
}

ModelInstance *cosim_instantiate(ModelInstance *probe, const char *instanceName, bool loggingOn, const char *function) {
    ModelInstance *comp = calloc(1, sizeof *comp);
    char *name = malloc(strlen(instanceName) + 1);
    if (!comp || !name) {
        free(comp);
        free(name);
        fmu_error(probe, "%s: out of memory", function);
        return NULL;
    }
    strcpy(name, instanceName);
    comp->magic = INSTANCE_MAGIC;
    comp->instance_name = name;
    comp->logger = probe->logger;
    comp->environment = probe->environment;
    comp->logging_on = loggingOn;
    comp->log_categories = (1u << N_LOG_CATEGORIES) - 1;
    reset_instance_data(comp);
    return comp;
}

void cosim_free_instance(void *instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!cosim_is_live(comp)) return;
    comp->magic = 0;
    while (comp->saved_states) { /* FMU states the environment did not free */
        SavedState *next = comp->saved_states->next;
        free(comp->saved_states);
        comp->saved_states = next;
    }
    free(comp->instance_name);
    free(comp);
}

fmi2Status cosim_set_debug_logging(void *instance, int mask, bool loggingOn, size_t nCategories,
                                   const char *const categories[], const char *function) {
    BEGIN(instance, mask, function);
    if (nCategories > 0 && !cosim_not_null(comp, categories, function, "categories[]")) return cosim_fail(comp);
    unsigned int selected = 0;
    for (size_t i = 0; i < nCategories; i++) {
        const int index = category_index(categories[i]);
        if (index < 0) {
            fmu_error(comp, "%s: unknown log category %s", function, categories[i] ? categories[i] : "(null)");
            return cosim_fail(comp);
        }
        selected |= 1u << index;
    }
    comp->logging_on = loggingOn;
    comp->log_categories = nCategories == 0 ? (1u << N_LOG_CATEGORIES) - 1 : selected;
    return fmi2OK;
}

fmi2Status cosim_setup_experiment(void *instance, int mask, double startTime, bool stopTimeDefined, double stopTime,
                                  ModelState next, const char *function) {
    BEGIN(instance, mask, function);
    if (!isfinite(startTime)) {
        fmu_error(comp, "%s: startTime = %g is not finite", function, startTime);
        return cosim_fail(comp);
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        fmu_error(comp, "%s: stopTime = %g is before startTime = %g", function, stopTime, startTime);
        return cosim_fail(comp);
    }
    comp->d.time = startTime;
    comp->d.state = next;
    return fmi2OK;
}

fmi2Status cosim_enter_state(void *instance, int mask, ModelState next, const char *function) {
    BEGIN(instance, mask, function);
    comp->d.state = next;
    return fmi2OK;
}

fmi2Status cosim_exit_initialization(void *instance, int mask, const char *function) {
    BEGIN(instance, mask, function);
    const fmi2Status status = model_exit_initialization(comp);
    if (status > fmi2Warning) return cosim_fail(comp);
    comp->d.outputs_dirty = true;
    const fmi2Status calculated = calculate_outputs(comp);
    if (calculated > fmi2Warning) return calculated;
    comp->d.state = STATE_STEP_COMPLETE; /* FMI 3.0 without Event Mode: straight into Step Mode */
    return status > calculated ? status : calculated;
}

fmi2Status cosim_reset(void *instance, int mask, const char *function) {
    BEGIN(instance, mask, function);
    reset_instance_data(comp);
    return fmi2OK;
}

/* ---- getting and setting values ---- */

fmi2Status cosim_get(void *instance, int mask, VariableType type, const fmi2ValueReference vr[], size_t nvr,
                     void *values, size_t nValues, const char *function) {
    BEGIN(instance, mask, function);
    if (!check_array_args(comp, vr, nvr, values, nValues, function)) return cosim_fail(comp);
    if (nvr == 0) return fmi2OK;
    const fmi2Status calculated = calculate_outputs(comp);
    if (calculated > fmi2Warning) return calculated;
    for (size_t i = 0; i < nvr; i++) {
#if FMI_VERSION == 3
        if (type == VAR_REAL && vr[i] == TIME_VR) {
            ((double *)values)[i] = comp->d.time;
            continue;
        }
#endif
        const VariableInfo *info = lookup(comp, vr[i], type, function);
        if (!info) return cosim_fail(comp);
        const char *field = (const char *)&comp->d.v + info->offset;
        if (type == VAR_REAL) ((double *)values)[i] = *(const double *)field;
        else ((IntegerValue *)values)[i] = *(const int *)field;
    }
    return calculated;
}

fmi2Status cosim_set(void *instance, int mask, VariableType type, const fmi2ValueReference vr[], size_t nvr,
                     const void *values, size_t nValues, const char *function) {
    BEGIN(instance, mask, function);
    if (!check_array_args(comp, vr, nvr, values, nValues, function)) return cosim_fail(comp);
    for (size_t i = 0; i < nvr; i++) {
        const VariableInfo *info = lookup(comp, vr[i], type, function);
        const double value = type == VAR_REAL ? ((const double *)values)[i] : (double)((const IntegerValue *)values)[i];
        if (!info || !check_set(comp, info, value, function)) return cosim_fail(comp);
    }
    for (size_t i = 0; i < nvr; i++) {
        char *field = (char *)&comp->d.v + VARIABLES[vr[i] - 1].offset;
        if (type == VAR_REAL) *(double *)field = ((const double *)values)[i];
        else *(int *)field = ((const IntegerValue *)values)[i];
    }
    model_variables_set(comp, vr, nvr);
    if (nvr > 0) comp->d.outputs_dirty = true;
    return fmi2OK;
}

fmi2Status cosim_no_variables(void *instance, int mask, const fmi2ValueReference vr[], size_t nvr,
                              const void *values, size_t nValues, const char *function) {
    BEGIN(instance, mask, function);
    if (!check_array_args(comp, vr, nvr, values, nValues, function)) return cosim_fail(comp);
    if (nvr == 0) return fmi2OK;
    fmu_error(comp, "%s: unknown value reference %u (the model has no variables of this type)", function, (unsigned)vr[0]);
    return cosim_fail(comp);
}

/* ---- FMU state ---- */

/* The FMU state ``state`` points to if it is a live state of this instance (found by address only:
 * a pointer that is not on the list is never dereferenced), else NULL after logging the error. */
static SavedState *checked_state(ModelInstance *comp, const void *state, const char *function) {
    if (!cosim_not_null(comp, state, function, STATE_ARGUMENT)) return NULL;
    for (SavedState *saved = comp->saved_states; saved; saved = saved->next) {
        if ((const void *)saved == state) return saved;
    }
    fmu_error(comp, "%s: " STATE_ARGUMENT " is not a live FMU state of this %s instance", function, MODEL_IDENTIFIER_STRING);
    return NULL;
}

/* The caller's earlier state ``*state`` (checked) or a new one on the instance's list (NULL after logging). */
static SavedState *state_to_fill(ModelInstance *comp, void *state, const char *function) {
    if (state) return checked_state(comp, state, function);
    SavedState *saved = calloc(1, sizeof *saved);
    if (!saved) {
        fmu_error(comp, "%s: out of memory", function);
        return NULL;
    }
    saved->next = comp->saved_states;
    comp->saved_states = saved;
    return saved;
}

fmi2Status cosim_get_state(void *instance, int mask, void **state, const char *function) {
    BEGIN(instance, mask, function);
    if (!cosim_not_null(comp, state, function, STATE_ARGUMENT)) return cosim_fail(comp);
    SavedState *saved = state_to_fill(comp, *state, function);
    if (!saved) return cosim_fail(comp);
    saved->d = comp->d;
    *state = saved;
    return fmi2OK;
}

fmi2Status cosim_set_state(void *instance, int mask, void *state, const char *function) {
    BEGIN(instance, mask, function);
    const SavedState *saved = checked_state(comp, state, function);
    if (!saved) return cosim_fail(comp);
    comp->d = saved->d;
    return fmi2OK;
}

fmi2Status cosim_free_state(void *instance, int mask, void **state, const char *function) {
    BEGIN(instance, mask, function);
    if (!cosim_not_null(comp, state, function, STATE_ARGUMENT)) return cosim_fail(comp);
    if (!*state) return fmi2OK;
    SavedState *saved = checked_state(comp, *state, function);
    if (!saved) return cosim_fail(comp);
    SavedState **link = &comp->saved_states;
    while (*link != saved) link = &(*link)->next;
    *link = saved->next;
    free(saved);
    *state = NULL;
    return fmi2OK;
}

fmi2Status cosim_serialized_size(void *instance, int mask, void *state, size_t *size, const char *function) {
    BEGIN(instance, mask, function);
    if (!checked_state(comp, state, function)) return cosim_fail(comp);
    if (!cosim_not_null(comp, size, function, "size")) return cosim_fail(comp);
    *size = SERIAL_SIZE;
    return fmi2OK;
}

fmi2Status cosim_serialize(void *instance, int mask, void *state, void *bytes, size_t size, const char *function) {
    BEGIN(instance, mask, function);
    const SavedState *saved = checked_state(comp, state, function);
    if (!saved) return cosim_fail(comp);
    if (!cosim_not_null(comp, bytes, function, "serializedState[]")) return cosim_fail(comp);
    if (size < SERIAL_SIZE) {
        fmu_error(comp, "%s: buffer of %zu bytes is smaller than %zu", function, size, (size_t)SERIAL_SIZE);
        return cosim_fail(comp);
    }
    SerialHeader header;
    memset(&header, 0, sizeof header);
    header.magic = SERIAL_MAGIC;
    header.version = SERIAL_VERSION;
    header.size = SERIAL_SIZE;
    strncpy(header.token, INSTANTIATION_TOKEN, TOKEN_LENGTH - 1);
    memcpy(bytes, &header, sizeof header);
    memcpy((unsigned char *)bytes + sizeof header, &saved->d, sizeof saved->d);
    return fmi2OK;
}

/* One of the states of ``mask``: a ModelState read from bytes may hold any value. */
static bool valid_state_value(ModelState state, int mask) {
    for (int bit = STATE_INSTANTIATED; bit <= STATE_FATAL; bit <<= 1) {
        if ((mask & bit) && state == (ModelState)bit) return true;
    }
    return false;
}

/* The header of a serialized state of this face and FMU, of the right size (else false after logging). */
static bool valid_header(ModelInstance *comp, const unsigned char *bytes, size_t size, const char *function) {
    SerialHeader header;
    if (size < sizeof header) {
        fmu_error(comp, "%s: %zu bytes are too few for a serialized state", function, size);
        return false;
    }
    memcpy(&header, bytes, sizeof header);
    header.token[TOKEN_LENGTH - 1] = '\0';
    if (header.magic != SERIAL_MAGIC || header.version != SERIAL_VERSION) {
        fmu_error(comp, "%s: not a serialized state of this wrapper (" SERIAL_FACE "version %u)", function, SERIAL_VERSION);
        return false;
    }
    if (strcmp(header.token, INSTANTIATION_TOKEN) != 0) {
        fmu_error(comp, "%s: state was serialized by another FMU (%s)", function, header.token);
        return false;
    }
    if (header.size != SERIAL_SIZE || size != SERIAL_SIZE) {
        fmu_error(comp, "%s: got %zu bytes, expected %zu", function, size, (size_t)SERIAL_SIZE);
        return false;
    }
    return true;
}

fmi2Status cosim_deserialize(void *instance, int mask, const void *bytes, size_t size, void **state,
                             const char *function) {
    BEGIN(instance, mask, function);
    if (!cosim_not_null(comp, bytes, function, "serializedState[]") || !cosim_not_null(comp, state, function, STATE_ARGUMENT)) {
        return cosim_fail(comp);
    }
    const unsigned char *serialized = bytes;
    if (!valid_header(comp, serialized, size, function)) return cosim_fail(comp);
    InstanceData d;
    memcpy(&d, serialized + sizeof(SerialHeader), sizeof d);
    /* a bool may hold only the bytes of false or true (loading any other is undefined): check the bytes */
    const bool no = false, yes = true;
    const unsigned char *dirty = serialized + sizeof(SerialHeader) + offsetof(InstanceData, outputs_dirty);
    const bool valid_bool = memcmp(dirty, &no, sizeof no) == 0 || memcmp(dirty, &yes, sizeof yes) == 0;
    if (!valid_bool || !valid_state_value(d.state, mask) || !isfinite(d.time)) {
        fmu_error(comp, "%s: serialized state is corrupt", function);
        return cosim_fail(comp);
    }
    SavedState *saved = state_to_fill(comp, *state, function);
    if (!saved) return cosim_fail(comp);
    saved->d = d;
    *state = saved;
    return fmi2OK;
}

/* ---- stepping, not provided ---- */

fmi2Status cosim_do_step(ModelInstance *comp, double t, double dt, const char *function) {
    if (!isfinite(dt) || !(dt > 0.0)) {
        fmu_error(comp, "%s: communicationStepSize = %g must be positive and finite", function, dt);
        return cosim_fail(comp);
    }
    /* FMI 2.0 section 4.2.2: the communication point must be consistent with the FMU's time */
    if (!isfinite(t) || fabs(t - comp->d.time) > 1e-9 * fmax(1.0, fabs(comp->d.time))) {
        fmu_error(comp, "%s: currentCommunicationPoint = %.17g differs from the FMU time %.17g", function, t, comp->d.time);
        return cosim_fail(comp);
    }
    if (!isfinite(t + dt)) { /* the FMU time must stay finite (a saved state with time inf would not restore) */
        fmu_error(comp, "%s: the step from %.17g by %.17g ends beyond the largest finite time", function, t, dt);
        return cosim_fail(comp);
    }
    const fmi2Status status = calculate_outputs(comp);
    if (status > fmi2Warning) return status;
    const fmi2Status stepped = model_do_step(comp, t, dt);
    if (stepped > fmi2Warning) return cosim_fail(comp);
    comp->d.time = t + dt;
    /* the outputs of t + dt are the step's: not recalculated until a variable is set (a controller's
     * previous action must stay the action it output, whatever the master reads next) */
    return stepped > status ? stepped : status;
}

fmi2Status cosim_unsupported(void *instance, int mask, const char *function, const char *why) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!cosim_is_live(comp)) return fmi2Error;
    if (cosim_allowed(comp, mask, function)) fmu_error(comp, "%s: %s", function, why);
    return cosim_fail(comp);
}
