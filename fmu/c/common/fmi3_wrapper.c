/* Generic FMI 3.0 Co-Simulation wrapper: every fmi3 function, once, for any model behind model.h.
 *
 * The FMI 3.0 face of the models whose FMI 2.0 face is fmi2_wrapper.c (the model code, model.c and
 * the generated variable table, is the same; built with -DFMI_VERSION=3, see model.h), in the manner
 * of the Modelica Reference-FMUs. The state machine is the Co-Simulation one of FMI 3.0 section 4.2
 * without Event Mode (hasEventMode="false" in the model description: fmi3ExitInitializationMode
 * enters Step Mode) and without clocks or Configuration Mode. Calls outside their allowed states,
 * unknown value references (also of a type the model has none of), a wrong nValues, null pointers,
 * non-finite values, values outside their bounds, bad step sizes and foreign FMU states return
 * fmi3Error after a message to the logMessage callback, and put the instance into the error state,
 * where only fmi3FreeInstance, fmi3Reset, fmi3Get*, fmi3SetDebugLogging and the FMU state functions
 * are allowed. Functions of other interface types (Model Exchange, Scheduled Execution) and of
 * capabilities declared false (derivatives, clocks, output derivatives, per-element dependencies)
 * are exported, as fmi3Functions.h declares them, and return fmi3Error with a message.
 *
 * Direct feedthrough: in Step Mode an fmi3Get* after an fmi3Set* of inputs returns the outputs
 * recalculated from the new inputs (outputs whose ModelStructure <Output> lists dependencies on
 * inputs; the Reference-FMUs' Feedthrough model behaves the same): docs/export.md.
 */
#include <string.h>

#include "cosim_core.h"

#if FMI_VERSION != 3
#error "fmi3_wrapper.c is the FMI 3.0 face: compile it with -DFMI_VERSION=3"
#endif

/* The FMI 3.0 Co-Simulation states map onto ModelState (fmu_types.h): Step Mode is
 * STATE_STEP_COMPLETE, so the settable masks of the generated table hold for both faces. */
#define STATE_STEP_MODE STATE_STEP_COMPLETE

/* ---- allowed states per function (FMI 3.0, Co-Simulation state machine without Event Mode) ---- */
#define ANY_LIVE (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_MODE | STATE_TERMINATED | STATE_ERROR)
#define MASK_SetDebugLogging ANY_LIVE
#define MASK_EnterInitializationMode STATE_INSTANTIATED
#define MASK_ExitInitializationMode STATE_INITIALIZATION_MODE
#define MASK_Terminate STATE_STEP_MODE
#define MASK_Reset ANY_LIVE
#define MASK_Get (STATE_INITIALIZATION_MODE | STATE_STEP_MODE | STATE_TERMINATED | STATE_ERROR)
#define MASK_Set (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_MODE)
#define MASK_FMUState ANY_LIVE /* also the states a serialized state may hold */
#define MASK_DoStep STATE_STEP_MODE
#define MASK_None 0 /* a function no state of this FMU allows */

/* In FMI 3.0 the message is plain text (not a format string): passed on as formatted. */
void face_log_message(ModelInstance *comp, fmi2Status status, const char *category, const char *text) {
    comp->logger(comp->environment, (fmi3Status)status, category, text);
}

/* ---- version, logging, creation, destruction ---- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    return (fmi3Status)cosim_set_debug_logging(instance, MASK_SetDebugLogging, loggingOn, nCategories, categories,
                                               "fmi3SetDebugLogging");
}

/* An instance that only carries the environment's logger, to log before there is an instance. */
static ModelInstance probe_of(fmi3LogMessageCallback logMessage, fmi3InstanceEnvironment instanceEnvironment) {
    ModelInstance probe;
    memset(&probe, 0, sizeof probe);
    probe.logger = logMessage;
    probe.environment = instanceEnvironment;
    return probe;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed;
    (void)intermediateUpdate;
    ModelInstance probe = probe_of(logMessage, instanceEnvironment);
    if (!cosim_name_ok(&probe, instanceName, "fmi3InstantiateCoSimulation")
        || !cosim_token_ok(&probe, instantiationToken, "instantiationToken", "fmi3InstantiateCoSimulation")) {
        return NULL;
    }
    if (eventModeUsed) {
        fmu_error(&probe, "fmi3InstantiateCoSimulation: %s has no Event Mode (hasEventMode=\"false\"): eventModeUsed "
                  "must be false", MODEL_IDENTIFIER_STRING);
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0 && !requiredIntermediateVariables) {
        fmu_error(&probe, "fmi3InstantiateCoSimulation: argument requiredIntermediateVariables[] is NULL");
        return NULL;
    }
    return cosim_instantiate(&probe, instanceName, loggingOn, "fmi3InstantiateCoSimulation");
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    ModelInstance probe = probe_of(logMessage, instanceEnvironment);
    fmu_error(&probe, "fmi3InstantiateModelExchange: %s supports Co-Simulation only", MODEL_IDENTIFIER_STRING);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    ModelInstance probe = probe_of(logMessage, instanceEnvironment);
    fmu_error(&probe, "fmi3InstantiateScheduledExecution: %s supports Co-Simulation only", MODEL_IDENTIFIER_STRING);
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { cosim_free_instance(instance); }

/* ---- initialization, termination, reset ---- */

/* FMI 2.0's fmi2SetupExperiment and fmi2EnterInitializationMode in one. */
fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    return (fmi3Status)cosim_setup_experiment(instance, MASK_EnterInitializationMode, startTime, stopTimeDefined, stopTime,
                                              STATE_INITIALIZATION_MODE, "fmi3EnterInitializationMode");
}

/* No Event Mode: straight into Step Mode. */
fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    return (fmi3Status)cosim_exit_initialization(instance, MASK_ExitInitializationMode, "fmi3ExitInitializationMode");
}

/* Event Mode, and Step Mode from it, do not exist here: no state allows these calls. */
fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    return (fmi3Status)cosim_unsupported(instance, MASK_None, "fmi3EnterEventMode", "the FMU has no Event Mode");
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return (fmi3Status)cosim_unsupported(instance, MASK_None, "fmi3EnterStepMode", "the FMU has no Event Mode");
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    return (fmi3Status)cosim_enter_state(instance, MASK_Terminate, STATE_TERMINATED, "fmi3Terminate");
}

fmi3Status fmi3Reset(fmi3Instance instance) { return (fmi3Status)cosim_reset(instance, MASK_Reset, "fmi3Reset"); }

/* ---- getting and setting values (value reference 0 is time: the core's) ---- */

#define GET(TYPE_ENUM) \
    (fmi3Status)cosim_get(instance, MASK_Get, TYPE_ENUM, valueReferences, nValueReferences, values, nValues, __func__)
#define SET(TYPE_ENUM) \
    (fmi3Status)cosim_set(instance, MASK_Set, TYPE_ENUM, valueReferences, nValueReferences, values, nValues, __func__)

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    return GET(VAR_REAL);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int32 values[], size_t nValues) {
    return GET(VAR_INTEGER);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    return SET(VAR_REAL);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int32 values[], size_t nValues) {
    return SET(VAR_INTEGER);
}

/* Types the model has no variables of (the table holds Float64 and Int32 only): any value reference is unknown. */
#define NO_VARIABLES(MASK, VALUES, NVALUES) \
    (fmi3Status)cosim_no_variables(instance, (MASK), valueReferences, nValueReferences, (VALUES), (NVALUES), __func__)
#define NO_GET(NAME, C_TYPE)                                                                                    \
    fmi3Status fmi3##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[],                   \
                          size_t nValueReferences, C_TYPE values[], size_t nValues) {                          \
        return NO_VARIABLES(MASK_Get, values, nValues);                                                        \
    }
#define NO_SET(NAME, C_TYPE)                                                                                    \
    fmi3Status fmi3##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[],                   \
                          size_t nValueReferences, const C_TYPE values[], size_t nValues) {                    \
        return NO_VARIABLES(MASK_Set, values, nValues);                                                        \
    }

NO_GET(GetFloat32, fmi3Float32)
NO_GET(GetInt8, fmi3Int8)
NO_GET(GetUInt8, fmi3UInt8)
NO_GET(GetInt16, fmi3Int16)
NO_GET(GetUInt16, fmi3UInt16)
NO_GET(GetUInt32, fmi3UInt32)
NO_GET(GetInt64, fmi3Int64)
NO_GET(GetUInt64, fmi3UInt64)
NO_GET(GetBoolean, fmi3Boolean)
NO_GET(GetString, fmi3String)
NO_SET(SetFloat32, fmi3Float32)
NO_SET(SetInt8, fmi3Int8)
NO_SET(SetUInt8, fmi3UInt8)
NO_SET(SetInt16, fmi3Int16)
NO_SET(SetUInt16, fmi3UInt16)
NO_SET(SetUInt32, fmi3UInt32)
NO_SET(SetInt64, fmi3Int64)
NO_SET(SetUInt64, fmi3UInt64)
NO_SET(SetBoolean, fmi3Boolean)
NO_SET(SetString, fmi3String)

/* Binaries: valueSizes[] is checked too. */
static fmi3Status binary_sizes_ok(fmi3Instance instance, size_t nValueReferences, const size_t valueSizes[],
                                  const char *function) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (cosim_is_live(comp) && nValueReferences > 0 && !cosim_not_null(comp, valueSizes, function, "valueSizes[]")) {
        return (fmi3Status)cosim_fail(comp);
    }
    return fmi3OK;
}

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    if (binary_sizes_ok(instance, nValueReferences, valueSizes, __func__) != fmi3OK) return fmi3Error;
    return NO_VARIABLES(MASK_Get, values, nValues);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    if (binary_sizes_ok(instance, nValueReferences, valueSizes, __func__) != fmi3OK) return fmi3Error;
    return NO_VARIABLES(MASK_Set, values, nValues);
}

/* No clocks: Get/SetClock take no value references. */
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[]) {
    return NO_VARIABLES(MASK_Get, values, nValueReferences);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[]) {
    return NO_VARIABLES(MASK_Set, values, nValueReferences);
}

/* ---- FMU state ---- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    return (fmi3Status)cosim_get_state(instance, MASK_FMUState, FMUState, "fmi3GetFMUState");
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    return (fmi3Status)cosim_set_state(instance, MASK_FMUState, FMUState, "fmi3SetFMUState");
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    return (fmi3Status)cosim_free_state(instance, MASK_FMUState, FMUState, "fmi3FreeFMUState");
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    return (fmi3Status)cosim_serialized_size(instance, MASK_FMUState, FMUState, size, "fmi3SerializedFMUStateSize");
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size) {
    return (fmi3Status)cosim_serialize(instance, MASK_FMUState, FMUState, serializedState, size, "fmi3SerializeFMUState");
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    return (fmi3Status)cosim_deserialize(instance, MASK_FMUState, serializedState, size, FMUState,
                                         "fmi3DeserializeFMUState");
}

/* ---- not provided (capability flags false, other interface types, no clocks) ---- */

#define NOT_PROVIDED(call, mask, why) return (fmi3Status)cosim_unsupported(instance, (mask), call, why)
#define NOT_CS "not a Co-Simulation function (this FMU supports Co-Simulation only)"
#define NO_CLOCKS "the FMU has no clocks"

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference; (void)nDependencies;
    NOT_PROVIDED("fmi3GetNumberOfVariableDependencies", MASK_Get,
                 "not provided (providesPerElementDependencies=\"false\"; see ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies;
    NOT_PROVIDED("fmi3GetVariableDependencies", MASK_Get,
                 "not provided (providesPerElementDependencies=\"false\"; see ModelStructure)");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    NOT_PROVIDED("fmi3GetDirectionalDerivative", MASK_Get, "not provided by this FMU");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    NOT_PROVIDED("fmi3GetAdjointDerivative", MASK_Get, "not provided by this FMU");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    NOT_PROVIDED("fmi3EnterConfigurationMode", STATE_INSTANTIATED | STATE_STEP_MODE, "the FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    NOT_PROVIDED("fmi3ExitConfigurationMode", MASK_None, "the FMU has no Configuration Mode");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers;
    NOT_PROVIDED("fmi3GetIntervalDecimal", MASK_None, NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; (void)qualifiers;
    NOT_PROVIDED("fmi3GetIntervalFraction", MASK_None, NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    NOT_PROVIDED("fmi3GetShiftDecimal", MASK_None, NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    NOT_PROVIDED("fmi3GetShiftFraction", MASK_None, NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals;
    NOT_PROVIDED("fmi3SetIntervalDecimal", MASK_None, NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    NOT_PROVIDED("fmi3SetIntervalFraction", MASK_None, NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    NOT_PROVIDED("fmi3SetShiftDecimal", MASK_None, NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    NOT_PROVIDED("fmi3SetShiftFraction", MASK_None, NO_CLOCKS);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    NOT_PROVIDED("fmi3EvaluateDiscreteStates", MASK_None, "the FMU has no Event Mode");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation; (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged; (void)nextEventTimeDefined; (void)nextEventTime;
    NOT_PROVIDED("fmi3UpdateDiscreteStates", MASK_None, "the FMU has no Event Mode");
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    NOT_PROVIDED("fmi3EnterContinuousTimeMode", MASK_None, NOT_CS);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    NOT_PROVIDED("fmi3CompletedIntegratorStep", MASK_None, NOT_CS);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    NOT_PROVIDED("fmi3SetTime", MASK_None, NOT_CS);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    NOT_PROVIDED("fmi3SetContinuousStates", MASK_None, NOT_CS);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives; (void)nContinuousStates;
    NOT_PROVIDED("fmi3GetContinuousStateDerivatives", MASK_None, NOT_CS);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators; (void)nEventIndicators;
    NOT_PROVIDED("fmi3GetEventIndicators", MASK_None, NOT_CS);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    NOT_PROVIDED("fmi3GetContinuousStates", MASK_None, NOT_CS);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    (void)nominals; (void)nContinuousStates;
    NOT_PROVIDED("fmi3GetNominalsOfContinuousStates", MASK_None, NOT_CS);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    NOT_PROVIDED("fmi3GetNumberOfEventIndicators", MASK_None, NOT_CS);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    NOT_PROVIDED("fmi3GetNumberOfContinuousStates", MASK_None, NOT_CS);
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    NOT_PROVIDED("fmi3GetOutputDerivatives", STATE_STEP_MODE | STATE_TERMINATED | STATE_ERROR,
                 "not provided (maxOutputDerivativeOrder=\"0\")");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    NOT_PROVIDED("fmi3ActivateModelPartition", MASK_None, "not a Co-Simulation function (Scheduled Execution)");
}

/* ---- stepping ---- */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ModelInstance *comp = cosim_begin(instance, MASK_DoStep, "fmi3DoStep");
    if (!comp) return fmi3Error;
    if (!cosim_not_null(comp, eventHandlingNeeded, "fmi3DoStep", "eventHandlingNeeded")
        || !cosim_not_null(comp, terminateSimulation, "fmi3DoStep", "terminateSimulation")
        || !cosim_not_null(comp, earlyReturn, "fmi3DoStep", "earlyReturn")
        || !cosim_not_null(comp, lastSuccessfulTime, "fmi3DoStep", "lastSuccessfulTime")) {
        return (fmi3Status)cosim_fail(comp);
    }
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    const fmi3Status status = (fmi3Status)cosim_do_step(comp, currentCommunicationPoint, communicationStepSize, "fmi3DoStep");
    *lastSuccessfulTime = comp->d.time; /* the step's end, or its start if it failed */
    return status;
}
