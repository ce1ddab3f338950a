/* The interface between the Co-Simulation core (cosim_core.c, under its two FMI faces) and one model.
 *
 * A model directory holds config.h (includes the generated variables.h and defines ModelInternal,
 * the model's non-FMI state) and model.c, which implements the hooks below. Everything FMI
 * (argument checks, logging, FMU state, serialization, the step) lives in the Co-Simulation core
 * (cosim_core.c), the state machine of each version in its face.
 *
 * As in the Modelica Reference-FMUs, one model.c builds for either FMI version: compiled with
 * -DFMI_VERSION=3 (fmu/build.py does so for an FMI 3.0 FMU) it goes with cosim_core.c and
 * fmi3_wrapper.c, otherwise with cosim_core.c and fmi2_wrapper.c. The hooks keep the spelling
 * fmi2Status / fmi2ValueReference in both builds;
 * in the FMI 3.0 build these are defined below with the numeric values of fmi3Status (OK, Warning,
 * Discard, Error, Fatal are 0 .. 4 in both standards) and as fmi3ValueReference, so a model needs
 * no #if of its own. FMI_FUNCTION("DoStep") is the current face's function name for messages.
 */
#ifndef FMU_MODEL_H
#define FMU_MODEL_H

#include <stdbool.h>

#ifndef FMI_VERSION
#define FMI_VERSION 2
#endif

#if FMI_VERSION == 3
#include "fmi3Functions.h"
typedef enum { fmi2OK = fmi3OK, fmi2Warning = fmi3Warning, fmi2Discard = fmi3Discard, fmi2Error = fmi3Error,
               fmi2Fatal = fmi3Fatal } fmi2Status;
typedef fmi3ValueReference fmi2ValueReference;
#define FMI_FUNCTION(name) "fmi3" name
#elif FMI_VERSION == 2
#include "fmi2Functions.h"
#define FMI_FUNCTION(name) "fmi2" name
#else
#error "FMI_VERSION must be 2 or 3"
#endif
#include "config.h" /* the model's: variables.h (ModelVariables, VARIABLES, ...) and ModelInternal */

/* Everything fmi2GetFMUstate copies: core state, all FMI variables, the model's internal state. */
typedef struct {
    ModelState state;
    double time;
    bool outputs_dirty; /* variables were set since outputs were last calculated */
    ModelVariables v;
    ModelInternal internal;
} InstanceData;

typedef struct SavedState SavedState; /* an fmi2FMUstate / fmi3FMUState (the core's) */

typedef struct {
    unsigned int magic; /* INSTANCE_MAGIC while alive */
    InstanceData d;
    char *instance_name;
#if FMI_VERSION == 3
    fmi3LogMessageCallback logger; /* may be NULL: no messages */
    fmi3InstanceEnvironment environment;
#else
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
#endif
    bool logging_on;
    unsigned int log_categories; /* bit i: LOG_CATEGORIES[i] enabled for debug messages */
    SavedState *saved_states; /* FMU states handed out and not yet freed (freed with the instance) */
} ModelInstance;

/* ---- hooks every model implements ---- */

/* Put ModelInternal to its initial value (after the generated start values are set). */
void model_reset(ModelInstance *comp);

/* fmi2ExitInitializationMode: check parameters and start values, prepare internal state. */
fmi2Status model_exit_initialization(ModelInstance *comp);

/* fmi2Set* has written these variables (already checked): e.g. a parameter that also sets the
 * start value of an output. Called in any state where fmi2Set* is allowed. */
void model_variables_set(ModelInstance *comp, const fmi2ValueReference vr[], size_t nvr);

/* Outputs from inputs and internal state. Called lazily by fmi2Get* and before a step when
 * variables were set since the last call (and at fmi2ExitInitializationMode, still in
 * initialization mode); a model without feedthrough may do nothing outside initialization. */
fmi2Status model_calculate_outputs(ModelInstance *comp);

/* Advance from t to t + dt (dt > 0, finite, t equal to the instance time) and leave the outputs
 * of t + dt: the core does not recalculate them until a variable is set again. */
fmi2Status model_do_step(ModelInstance *comp, double t, double dt);

/* ---- services of the core (cosim_core.c) ---- */

/* printf-style message through the environment's logger; errors are always logged, other
 * statuses only with logging on and the category enabled. */
void fmu_log(ModelInstance *comp, fmi2Status status, const char *category, const char *format, ...);

#define fmu_error(comp, ...) fmu_log((comp), fmi2Error, "logStatusError", __VA_ARGS__)
#define fmu_debug(comp, ...) fmu_log((comp), fmi2OK, "logModel", __VA_ARGS__)

#endif
