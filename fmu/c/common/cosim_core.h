/* The Co-Simulation core behind both FMI faces, written once (cosim_core.c).
 *
 * As in the Modelica Reference-FMUs (src/cosimulation.c under fmi2Functions.c / fmi3Functions.c):
 * the instance life cycle, the argument checks, logging, getting and setting variables, the FMU
 * state (get, set, free, serialize, deserialize) and the step live here; fmi2_wrapper.c and
 * fmi3_wrapper.c only translate their API onto these functions. Each core function that takes an
 * instance checks it first (live, in one of the states of ``mask``, else fmi2Error and, for a live
 * instance, the error state) and names ``function`` (the face's, e.g. "fmi3GetFloat64") in every
 * message. Statuses are fmi2Status, which in the FMI 3.0 build has the values of fmi3Status (model.h).
 *
 * Each face defines face_log_message (the delivery of one formatted message to its logger).
 */
#ifndef COSIM_CORE_H
#define COSIM_CORE_H

#include <stdbool.h>
#include <stddef.h>

#include "model.h"

#if FMI_VERSION == 3
typedef fmi3Int32 IntegerValue; /* the face's integer variable type */
#else
typedef fmi2Integer IntegerValue;
#endif

/* ---- defined by each face ---- */

/* Hand the formatted ``text`` to the instance's logger (comp->logger is not NULL). */
void face_log_message(ModelInstance *comp, fmi2Status status, const char *category, const char *text);

/* ---- checks ---- */

bool cosim_is_live(const ModelInstance *comp);
fmi2Status cosim_fail(ModelInstance *comp); /* error state, fmi2Error */
bool cosim_allowed(ModelInstance *comp, int mask, const char *function);
bool cosim_not_null(ModelInstance *comp, const void *pointer, const char *function, const char *argument);

/* The prologue of every call on an instance: ``instance`` if it is live and in one of the states of
 * ``mask``, else NULL (the caller returns fmi2Error; a live instance is then in the error state). */
ModelInstance *cosim_begin(void *instance, int mask, const char *function);

/* ---- instance life cycle ---- */

/* instanceName is a non-empty string / the token is the FMU's (messages through ``probe``'s logger). */
bool cosim_name_ok(ModelInstance *probe, const char *instanceName, const char *function);
bool cosim_token_ok(ModelInstance *probe, const char *token, const char *what, const char *function);

/* A new instance with ``probe``'s logger and environment, in state Instantiated (NULL if out of memory). */
ModelInstance *cosim_instantiate(ModelInstance *probe, const char *instanceName, bool loggingOn, const char *function);
void cosim_free_instance(void *instance);
fmi2Status cosim_set_debug_logging(void *instance, int mask, bool loggingOn, size_t nCategories,
                                   const char *const categories[], const char *function);
/* Check the experiment's times, set the start time and go to state ``next``. */
fmi2Status cosim_setup_experiment(void *instance, int mask, double startTime, bool stopTimeDefined, double stopTime,
                                  ModelState next, const char *function);
fmi2Status cosim_enter_state(void *instance, int mask, ModelState next, const char *function);
/* The model's checks, the outputs of the start, then Step Complete (FMI 3.0: Step Mode). */
fmi2Status cosim_exit_initialization(void *instance, int mask, const char *function);
fmi2Status cosim_reset(void *instance, int mask, const char *function);

/* ---- variables (values: double[] for VAR_REAL, IntegerValue[] for VAR_INTEGER; nValues: FMI 3.0's) ---- */

fmi2Status cosim_get(void *instance, int mask, VariableType type, const fmi2ValueReference vr[], size_t nvr,
                     void *values, size_t nValues, const char *function);
fmi2Status cosim_set(void *instance, int mask, VariableType type, const fmi2ValueReference vr[], size_t nvr,
                     const void *values, size_t nValues, const char *function);
/* A type the model has no variables of: any value reference is unknown. */
fmi2Status cosim_no_variables(void *instance, int mask, const fmi2ValueReference vr[], size_t nvr,
                              const void *values, size_t nValues, const char *function);

/* ---- FMU state: a copy of InstanceData, on the instance's list of live states ---- */

fmi2Status cosim_get_state(void *instance, int mask, void **state, const char *function);
fmi2Status cosim_set_state(void *instance, int mask, void *state, const char *function);
fmi2Status cosim_free_state(void *instance, int mask, void **state, const char *function);
fmi2Status cosim_serialized_size(void *instance, int mask, void *state, size_t *size, const char *function);
fmi2Status cosim_serialize(void *instance, int mask, void *state, void *bytes, size_t size, const char *function);
/* ``mask`` is also the set of states a serialized state may hold. */
fmi2Status cosim_deserialize(void *instance, int mask, const void *bytes, size_t size, void **state,
                             const char *function);

/* ---- stepping and what is not provided ---- */

/* After the face's prologue: check t and dt, calculate pending outputs, step the model to t + dt. */
fmi2Status cosim_do_step(ModelInstance *comp, double t, double dt, const char *function);
/* fmi2Error with the message "function: why" (if the call is allowed in the current state at all). */
fmi2Status cosim_unsupported(void *instance, int mask, const char *function, const char *why);

#endif
