/* Types shared by the Co-Simulation core (cosim_core.c), its faces and the generated variable tables. */
#ifndef FMU_TYPES_H
#define FMU_TYPES_H

#include <stddef.h>

/* States of the FMI 2.0 Co-Simulation state machine (spec section 4.2.4), one bit each. */
typedef enum {
    STATE_INSTANTIATED = 1 << 0,
    STATE_INITIALIZATION_MODE = 1 << 1,
    STATE_STEP_COMPLETE = 1 << 2,
    STATE_STEP_IN_PROGRESS = 1 << 3,
    STATE_STEP_FAILED = 1 << 4,
    STATE_STEP_CANCELED = 1 << 5,
    STATE_TERMINATED = 1 << 6,
    STATE_ERROR = 1 << 7,
    STATE_FATAL = 1 << 8
} ModelState;

typedef enum { VAR_REAL, VAR_INTEGER } VariableType;

/* One row of the variable table generated from the Python ModelSpec (fmu/build.py). */
typedef struct {
    unsigned int vr;       /* value reference: table index + 1 */
    VariableType type;
    size_t offset;         /* offsetof(ModelVariables, <name>) */
    int settable_in;       /* mask of ModelState in which fmi2Set* may write it (0: never) */
    double min, max;       /* inclusive bounds checked on set (-inf, +inf when absent) */
    const char *name;
} VariableInfo;

#endif
