/* The shared part of the test FMUs in tests/c_fmus: the FMI 2.0 co-simulation API over a model's
 * variable tables and four model functions.
 *
 * A model file defines `const Model MODEL` (its identifier, GUID, one table per FMI type and its
 * functions) and is compiled together with slave.c. slave.c owns the instance, the values (one
 * array per type, indexed by value reference), the FMI 2.0 state machine, the rules of which
 * variable a host may set in which state, logging and the statuses.
 */
#ifndef C_FMUS_SLAVE_H
#define C_FMUS_SLAVE_H

#include <stddef.h>

#include "fmi2Functions.h"

typedef enum { PARAMETER, INPUT, OUTPUT, LOCAL } Causality;
typedef enum { CONSTANT, FIXED, TUNABLE, DISCRETE, CONTINUOUS } Variability;
typedef enum { EXACT, APPROX, CALCULATED } Initial;

/* One variable as its modelDescription.xml declares it; its value reference is its index. */
typedef struct {
    const char *name;
    Causality causality;
    Variability variability;
    Initial initial;
} Variable;

typedef enum { INSTANTIATED, INITIALIZATION_MODE, STEP_MODE, STEP_FAILED, TERMINATED, ERROR_STATE } State;

typedef struct Instance Instance;

typedef struct {
    const char *identifier;
    const char *guid;
    size_t n_real, n_integer, n_boolean, n_string;
    const Variable *reals, *integers, *booleans, *strings;  /* Enumerations are in `integers` */
    /* start values into the value arrays (they are zero, strings NULL, before); NULL: all zero, "" */
    void (*defaults)(Instance *);
    /* outputs from inputs and parameters: in initialisation mode on every get and at its exit;
       0 (after slave_error) when a value cannot be used */
    int (*initial_outputs)(Instance *);
    /* parameters fit to run: at fmi2ExitInitializationMode; 0 (after slave_error) if not; NULL: any */
    int (*check)(Instance *);
    /* one communication step from `time` to t + h; on fmi2OK slave.c sets time = t + h;
       otherwise the model sets time to its last successful time */
    fmi2Status (*step)(Instance *, double t, double h);
} Model;

struct Instance {
    const Model *model;
    char *name;
    fmi2CallbackFunctions cb;
    int logging;
    State state;
    double start_time, time;         /* s */
    fmi2Status last_step;            /* the status of the last fmi2DoStep */
    int terminated;                  /* the model ended the simulation (fmi2Terminated) */
    double *r;
    int *i;
    int *b;
    char **s;
};

extern const Model MODEL;

/* Log an error (category logStatusError) of this instance. */
void slave_error(Instance *, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* Log an information message (category logEvents) of this instance. */
void slave_info(Instance *, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* Replace String variable `vr` by a copy of `value`; 0 (after slave_error) when out of memory. */
int slave_set_string(Instance *, size_t vr, const char *value);

#endif
