/* The shared part of the test FMUs in tests/c_fmus3: the FMI 3.0 co-simulation API over a model's
 * variable table and four model functions.
 *
 * A model file defines `const Model MODEL` (its identifier, instantiation token, one table of all
 * its variables and its functions) and is compiled together with slave3.c. slave3.c owns the
 * instance, the values (one array per type, indexed by value reference), the FMI 3.0 state
 * machine, the rules of which variable a host may set in which state, FMU states, logging and the
 * statuses. FMI 3.0 value references are unique over all types: a variable's value reference is
 * its index in the table, and only the array of its type holds its value.
 */
#ifndef C_FMUS3_SLAVE3_H
#define C_FMUS3_SLAVE3_H

#include <stddef.h>
#include <stdint.h>

#include "fmi3Functions.h"

typedef enum { FLOAT64, INT32, ENUMERATION, BOOLEAN, STRING, CLOCK } Type;   /* Enumerations: fmi3Get/SetInt64 */
typedef enum { PARAMETER, INPUT, OUTPUT, LOCAL, INDEPENDENT } Causality;   /* INDEPENDENT: time */
typedef enum { CONSTANT, FIXED, TUNABLE, DISCRETE, CONTINUOUS } Variability;
typedef enum { EXACT, APPROX, CALCULATED } Initial;                  /* inputs: EXACT (they have a start) */

/* One variable as its modelDescription.xml declares it; its value reference is its index. */
typedef struct {
    const char *name;
    Type type;
    Causality causality;
    Variability variability;
    Initial initial;
    int clocked;                     /* 1: a clocked variable of the model's clock (ClockInfo) */
} Variable;

typedef enum { INSTANTIATED, INITIALIZATION_MODE, STEP_MODE, TERMINATED, ERROR_STATE, EVENT_MODE } State;

typedef struct Instance Instance;
typedef struct FmuState FmuState;

/* A model's one periodic input Clock (time-based): its ticks are at start + shift + k * interval. */
typedef struct {
    size_t vr;                       /* the Clock variable */
    int fixed;                       /* 1: intervalVariability fixed (no intervalDecimal: the host reads the
                                        interval with fmi3GetIntervalDecimal); 0: constant */
    double (*interval)(const Instance *);   /* s, from the parameters */
    double (*shift)(const Instance *);      /* s */
    /* the clocked outputs from the clocked inputs while the clock is active (f_event; on the first
       get or fmi3UpdateDiscreteStates after the clock or a clocked input was set); `ticks` is the
       number of ticks before this one */
    void (*outputs)(Instance *);
    /* optional (NULL, 0: none): the fmi3UpdateDiscreteStates calls an event mode takes
       (discreteStatesNeedUpdate until then), a time event so long [s] after each tick (nextEventTime),
       whether each fmi3DoStep asks for event mode (eventHandlingNeeded), whether a tick ends the
       simulation (terminateSimulation of fmi3UpdateDiscreteStates; `ticks` counts it already), and an
       Int32 variable that counts the event modes completed */
    int (*iterations)(const Instance *);
    int (*ends)(const Instance *);
    double (*event_after)(const Instance *);
    int (*step_events)(const Instance *);
    size_t events_vr;
} ClockInfo;

typedef struct {
    const char *identifier;
    const char *token;               /* instantiationToken */
    size_t n;                        /* variables, value references 0 .. n - 1 */
    const Variable *variables;
    /* start values into the value arrays (they are zero, strings "" before); NULL: none */
    void (*defaults)(Instance *);
    /* outputs from inputs and parameters: in initialisation mode on every get and at its exit;
       0 (after slave_error) when a value cannot be used */
    int (*initial_outputs)(Instance *);
    /* parameters fit to run: at fmi3ExitInitializationMode; 0 (after slave_error) if not; NULL: any */
    int (*check)(Instance *);
    /* one communication step from t to t + h; 0 (after slave_error) on an error. A model that ends
       the simulation inside the step sets `terminated` and `time` (the time it reached) */
    int (*step)(Instance *, double t, double h);
    /* the model's periodic input clock; NULL: none (then the FMU has no event mode) */
    const ClockInfo *clock;
} Model;

struct Instance {
    const Model *model;
    char *name;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
    int log_events, log_errors;      /* the categories logEvents and logStatusError are on */
    int early_return_allowed;
    State state;
    double start_time, time;         /* s */
    int terminated;                  /* the model ended the simulation (terminateSimulation) */
    int event_mode_used;             /* instantiated with eventModeUsed = true (a model with a clock) */
    int clock_active;                /* its clock was set active in this event mode */
    int clock_done;                  /* it was active in an fmi3UpdateDiscreteStates of this event mode */
    int outputs_current;             /* the clocked outputs follow the clocked inputs of this tick */
    int interval_told;               /* fmi3GetIntervalDecimal has given the interval */
    int64_t ticks;                   /* the clock's ticks so far (completed by fmi3UpdateDiscreteStates) */
    int iteration;                   /* fmi3UpdateDiscreteStates calls in this event mode so far */
    int event_asked;                 /* the last fmi3DoStep said eventHandlingNeeded */
    double next_event;               /* s: the time event announced (nextEventTime); INFINITY: none */
    double *f;
    int32_t *i32;
    int64_t *i64;
    bool *b;
    char **s;
    FmuState **states;               /* the live FMU states this instance made */
    size_t n_states, cap_states;
};

extern const Model MODEL;

/* Log an error (category logStatusError) of this instance, if that category is on. */
void slave_error(Instance *, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* Log an information message (category logEvents) of this instance, if that category is on. */
void slave_info(Instance *, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* Replace String variable `vr` by a copy of `value`; 0 (after slave_error) when out of memory. */
int slave_set_string(Instance *, size_t vr, const char *value);

#endif
