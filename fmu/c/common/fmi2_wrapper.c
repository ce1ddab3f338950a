/* The FMI 2.0 Co-Simulation face: every fmi2 function, translated onto the core (cosim_core.h).
 *
 * The state machine of FMI 2.0 section 4.2.4 is the masks below (calls outside their allowed states
 * return fmi2Error); everything else (argument checks, logging, variables, FMU state, stepping) is
 * the core's. Every fmi2Error puts the instance into the error state, where only fmi2FreeInstance,
 * fmi2Reset, fmi2Get*, fmi2SetDebugLogging and the FMU state functions are allowed (fmi2SetFMUstate
 * restores a state saved before the error). What is FMI 2.0's own: the logger's message is a printf
 * format (every '%' escaped here), fmi2SetupExperiment, the fmi2Get*Status functions.
 */
#include <string.h>

#include "cosim_core.h"

/* ---- allowed states per function (FMI 2.0.x, Co-Simulation state table) ---- */
#define ANY_LIVE (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE | STATE_STEP_IN_PROGRESS \
                  | STATE_STEP_FAILED | STATE_STEP_CANCELED | STATE_TERMINATED | STATE_ERROR)
#define MASK_SetDebugLogging ANY_LIVE
#define MASK_SetupExperiment STATE_INSTANTIATED
#define MASK_EnterInitializationMode STATE_INSTANTIATED
#define MASK_ExitInitializationMode STATE_INITIALIZATION_MODE
#define MASK_Terminate (STATE_STEP_COMPLETE | STATE_STEP_FAILED)
#define MASK_Reset (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE | STATE_STEP_FAILED \
                    | STATE_STEP_CANCELED | STATE_TERMINATED | STATE_ERROR)
#define MASK_Get (STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE | STATE_STEP_FAILED | STATE_STEP_CANCELED \
                  | STATE_TERMINATED | STATE_ERROR)
#define MASK_Set (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE)
#define MASK_FMUstate MASK_Reset /* also the states a serialized state may hold */
#define MASK_GetDirectionalDerivative MASK_Get
#define MASK_SetRealInputDerivatives (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE)
#define MASK_GetRealOutputDerivatives (STATE_STEP_COMPLETE | STATE_STEP_FAILED | STATE_STEP_CANCELED \
                                       | STATE_TERMINATED | STATE_ERROR)
#define MASK_DoStep STATE_STEP_COMPLETE
#define MASK_CancelStep STATE_STEP_IN_PROGRESS
#define MASK_GetStatus (STATE_STEP_COMPLETE | STATE_STEP_IN_PROGRESS | STATE_STEP_FAILED | STATE_TERMINATED)

/* The logger's message is itself a format string: escape '%' so that any logger prints it as is. */
void face_log_message(ModelInstance *comp, fmi2Status status, const char *category, const char *text) {
    char escaped[2 * 1024]; /* twice the longest message of the core (MAX_MESSAGE_LENGTH) */
    size_t j = 0;
    for (size_t i = 0; text[i] && j + 2 < sizeof escaped; i++) {
        if (text[i] == '%') escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    comp->logger(comp->environment, comp->instance_name, status, category, escaped);
}

/* ---- creation, destruction, logging ---- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->logger) return NULL;
    ModelInstance probe; /* lets us log before allocating */
    memset(&probe, 0, sizeof probe);
    probe.logger = functions->logger;
    probe.environment = functions->componentEnvironment;
    probe.instance_name = (char *)(instanceName ? instanceName : "?");
    if (!cosim_name_ok(&probe, instanceName, "fmi2Instantiate")) return NULL;
    if (fmuType != fmi2CoSimulation) {
        fmu_error(&probe, "fmi2Instantiate: %s supports Co-Simulation only", MODEL_IDENTIFIER_STRING);
        return NULL;
    }
    if (!cosim_token_ok(&probe, fmuGUID, "GUID", "fmi2Instantiate")) return NULL;
    return cosim_instantiate(&probe, instanceName, loggingOn, "fmi2Instantiate");
}

void fmi2FreeInstance(fmi2Component c) { cosim_free_instance(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories, const fmi2String categories[]) {
    return cosim_set_debug_logging(c, MASK_SetDebugLogging, loggingOn, nCategories, categories, "fmi2SetDebugLogging");
}

/* ---- initialization, termination, reset ---- */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    return cosim_setup_experiment(c, MASK_SetupExperiment, startTime, stopTimeDefined, stopTime, STATE_INSTANTIATED,
                                  "fmi2SetupExperiment");
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return cosim_enter_state(c, MASK_EnterInitializationMode, STATE_INITIALIZATION_MODE, "fmi2EnterInitializationMode");
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return cosim_exit_initialization(c, MASK_ExitInitializationMode, "fmi2ExitInitializationMode");
}

fmi2Status fmi2Terminate(fmi2Component c) {
    return cosim_enter_state(c, MASK_Terminate, STATE_TERMINATED, "fmi2Terminate");
}

fmi2Status fmi2Reset(fmi2Component c) { return cosim_reset(c, MASK_Reset, "fmi2Reset"); }

/* ---- getting and setting values (no Boolean or String variables: any value reference is unknown) ---- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return cosim_get(c, MASK_Get, VAR_REAL, vr, nvr, value, nvr, "fmi2GetReal");
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return cosim_get(c, MASK_Get, VAR_INTEGER, vr, nvr, value, nvr, "fmi2GetInteger");
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return cosim_set(c, MASK_Set, VAR_REAL, vr, nvr, value, nvr, "fmi2SetReal");
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    return cosim_set(c, MASK_Set, VAR_INTEGER, vr, nvr, value, nvr, "fmi2SetInteger");
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    return cosim_no_variables(c, MASK_Get, vr, nvr, value, nvr, "fmi2GetBoolean");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    return cosim_no_variables(c, MASK_Get, vr, nvr, value, nvr, "fmi2GetString");
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    return cosim_no_variables(c, MASK_Set, vr, nvr, value, nvr, "fmi2SetBoolean");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    return cosim_no_variables(c, MASK_Set, vr, nvr, value, nvr, "fmi2SetString");
}

/* ---- FMU state ---- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    return cosim_get_state(c, MASK_FMUstate, FMUstate, "fmi2GetFMUstate");
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    return cosim_set_state(c, MASK_FMUstate, FMUstate, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    return cosim_free_state(c, MASK_FMUstate, FMUstate, "fmi2FreeFMUstate");
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    return cosim_serialized_size(c, MASK_FMUstate, FMUstate, size, "fmi2SerializedFMUstateSize");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    return cosim_serialize(c, MASK_FMUstate, FMUstate, serializedState, size, "fmi2SerializeFMUstate");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size, fmi2FMUstate *FMUstate) {
    return cosim_deserialize(c, MASK_FMUstate, serializedState, size, FMUstate, "fmi2DeSerializeFMUstate");
}

/* ---- not provided (capability flags false in the model description) ---- */

#define NOT_PROVIDED "not provided by this FMU"

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return cosim_unsupported(c, MASK_GetDirectionalDerivative, "fmi2GetDirectionalDerivative", NOT_PROVIDED);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return cosim_unsupported(c, MASK_SetRealInputDerivatives, "fmi2SetRealInputDerivatives", NOT_PROVIDED);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return cosim_unsupported(c, MASK_GetRealOutputDerivatives, "fmi2GetRealOutputDerivatives", NOT_PROVIDED);
}

fmi2Status fmi2CancelStep(fmi2Component c) { return cosim_unsupported(c, MASK_CancelStep, "fmi2CancelStep", NOT_PROVIDED); }

/* ---- stepping ---- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ModelInstance *comp = cosim_begin(c, MASK_DoStep, "fmi2DoStep");
    if (!comp) return fmi2Error;
    return cosim_do_step(comp, currentCommunicationPoint, communicationStepSize, "fmi2DoStep");
}

/* fmi2DoStep never runs asynchronously: only the last successful time and "terminated" are known. */
static fmi2Status status_prologue(fmi2Component c, const void *value, const char *function) {
    ModelInstance *comp = cosim_begin(c, MASK_GetStatus, function);
    if (!comp) return fmi2Error;
    if (!cosim_not_null(comp, value, function, "value")) return cosim_fail(comp);
    return fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    const fmi2Status status = status_prologue(c, value, "fmi2GetStatus");
    return status == fmi2OK ? fmi2Discard : status;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    const fmi2Status status = status_prologue(c, value, "fmi2GetRealStatus");
    if (status != fmi2OK) return status;
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = ((ModelInstance *)c)->d.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    const fmi2Status status = status_prologue(c, value, "fmi2GetIntegerStatus");
    return status == fmi2OK ? fmi2Discard : status;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    const fmi2Status status = status_prologue(c, value, "fmi2GetBooleanStatus");
    if (status != fmi2OK) return status;
    if (s != fmi2Terminated) return fmi2Discard;
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    const fmi2Status status = status_prologue(c, value, "fmi2GetStringStatus");
    return status == fmi2OK ? fmi2Discard : status;
}
