/* The FMI 3.0 co-simulation API of the test FMUs in tests/c_fmus3 (see slave3.h).
 *
 * States and calls follow the FMI 3.0 standard's co-simulation state machine: instantiated,
 * initialization mode, step mode, terminated, and event mode for a model with a clock (hasEventMode
 * "true", instantiated with eventModeUsed = true, which such a model requires). A call made in
 * a state where the standard does not allow it, a value reference the model does not have or of
 * another type than the function's, a variable the host may not set in the current state, an
 * nValues other than the number of value references (every variable is a scalar) or a non-finite
 * Float64 is refused with fmi3Error and a logged message that names the call, the variable, the
 * value and what is accepted. Every fmi3Error puts the instance into state terminated, as FMI 3.0
 * says ("terminated after an fmi3Error" in the messages): the getters, the FMU state functions,
 * fmi3Reset and fmi3FreeInstance are allowed there.
 *
 * FMU states (fmi3GetFMUState ...) hold every value, the time and the state of the state machine;
 * their serialised form (native byte order) starts with a tag and the instantiation token, so the
 * bytes of another model are refused. fmi3SetFMUState, fmi3FreeFMUState and the serialisation
 * functions accept only the live states this instance made (compared by address, never
 * dereferenced otherwise). A model ends the simulation itself with terminateSimulation = true and
 * lastSuccessfulTime the time it reached; with earlyReturnAllowed it says earlyReturn = true when
 * that time is before the end of the step.
 *
 * A model's clock (ClockInfo) is a time-based periodic input clock: fmi3ExitInitializationMode enters
 * event mode; fmi3SetClock sets it active in event mode at its tick instants only (start + shift +
 * k * interval), once per event mode; its clocked variables are set and got only while it is active
 * or in initialisation mode; fmi3UpdateDiscreteStates ends the tick (the clock is deactivated);
 * fmi3EnterStepMode is refused while it is active or an event iteration is asked for; fmi3DoStep
 * refuses a step that passes a tick or an announced time event without event mode, or follows its
 * own eventHandlingNeeded without one; fmi3GetIntervalDecimal and fmi3GetShiftDecimal answer in
 * initialisation and event mode (fmi3IntervalChanged once in initialisation mode for a fixed clock).
 *
 * Not supported, refused with fmi3Error and a message naming the modelDescription.xml attribute that
 * says so: event mode without a clock, intermediate update, directional and adjoint derivatives,
 * output derivatives, variable dependencies, configuration mode, model exchange and scheduled
 * execution, the fraction and set functions of clocks.
 *
 * Log categories: logEvents (fmi3OK: what a model did inside a step) and logStatusError (fmi3Error).
 * With loggingOn = fmi3False nothing is logged (FMI 3.0: the logger is not called) but the reason a
 * fmi3Instantiate... returned NULL; fmi3SetDebugLogging turns categories on and off.
 */
#include "slave3.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *STATE_NAMES[] = {"instantiated", "initialization mode", "step mode", "terminated",
                                     "terminated after an fmi3Error", "event mode"};
static const char *CAUSALITY_NAMES[] = {"parameter", "input", "output", "local", "independent"};
static const char *VARIABILITY_NAMES[] = {"constant", "fixed", "tunable", "discrete", "continuous"};
static const char *TYPE_NAMES[] = {"Float64", "Int32", "Enumeration", "Boolean", "String", "Clock"};
static const char *TYPE_FUNCTIONS[] = {"Float64", "Int32", "Int64", "Boolean", "String", "Clock"};

#define IN(state, mask) (((mask) >> (state)) & 1u)
#define S(state) (1u << (state))
#define ANY_STATE (S(INSTANTIATED) | S(INITIALIZATION_MODE) | S(STEP_MODE) | S(TERMINATED) | S(ERROR_STATE) | \
                   S(EVENT_MODE))
#define GET_STATES (S(INITIALIZATION_MODE) | S(STEP_MODE) | S(TERMINATED) | S(ERROR_STATE) | S(EVENT_MODE))
#define SET_STATES (S(INSTANTIATED) | S(INITIALIZATION_MODE) | S(STEP_MODE) | S(EVENT_MODE))

static void vlog(Instance *c, fmi3Status status, const char *category, const char *fmt, va_list ap) {
    char msg[1024];
    vsnprintf(msg, sizeof msg, fmt, ap);
    if (c->logger) c->logger(c->env, status, category, msg);
}

void slave_error(Instance *c, const char *fmt, ...) {
    if (!c->log_errors) return;
    va_list ap;
    va_start(ap, fmt);
    vlog(c, fmi3Error, "logStatusError", fmt, ap);
    va_end(ap);
}

void slave_info(Instance *c, const char *fmt, ...) {
    if (!c->log_events) return;
    va_list ap;
    va_start(ap, fmt);
    vlog(c, fmi3OK, "logEvents", fmt, ap);
    va_end(ap);
}

/* fmi3Error: FMI 3.0 puts the instance into state terminated. */
static fmi3Status fail(Instance *c) {
    c->state = ERROR_STATE;
    return fmi3Error;
}

int slave_set_string(Instance *c, size_t vr, const char *value) {
    size_t n = strlen(value);
    char *copy = malloc(n + 1);
    if (!copy) {
        slave_error(c, "out of memory for String %s (%zu bytes)", c->model->variables[vr].name, n + 1);
        return 0;
    }
    memcpy(copy, value, n + 1);
    free(c->s[vr]);
    c->s[vr] = copy;
    return 1;
}

static const char *ALLOWED_IN[] = {
    "the setters, fmi3EnterInitializationMode, fmi3Reset and the FMU state functions",
    "the getters and setters, fmi3ExitInitializationMode, fmi3Reset and the FMU state functions",
    "the getters and setters, fmi3DoStep, fmi3Terminate, fmi3Reset and the FMU state functions",
    "the getters, fmi3Reset, fmi3FreeInstance and the FMU state functions",
    "the getters, fmi3SetFMUState, fmi3Reset and fmi3FreeInstance",
    "the getters and setters, fmi3SetClock, fmi3UpdateDiscreteStates, fmi3EnterStepMode, fmi3Terminate, fmi3Reset "
    "and the FMU state functions"};

/* The call is allowed in this state; otherwise logged and the instance goes to the error state. */
static int allowed(Instance *c, const char *function, unsigned states) {
    if (IN(c->state, states)) return 1;
    slave_error(c, "%s is not allowed in state %s (FMI 3.0 co-simulation; allowed there: %s)", function,
                STATE_NAMES[c->state], ALLOWED_IN[c->state]);
    fail(c);
    return 0;
}

/* Arrays given for n values, and nValues = n (every variable is a scalar). */
static int arrays_given(Instance *c, const char *function, size_t n, const void *vr, const void *value,
                        size_t n_values) {
    if (n > 0 && !(vr && value)) {
        slave_error(c, "%s with %zu value references but a NULL array", function, n);
        fail(c);
        return 0;
    }
    if (n_values != n) {
        slave_error(c, "%s with %zu value references and nValues = %zu: %s has scalar variables only, "
                    "one value each", function, n, n_values, c->model->identifier);
        fail(c);
        return 0;
    }
    return 1;
}

/* The variable of value reference vr, if it has the function's type (`type`, or -1: no variable
   of these FMUs has it); otherwise NULL, logged, and the instance is in the error state. */
static const Variable *of_type(Instance *c, const char *function, int type, const char *type_name,
                               fmi3ValueReference vr) {
    const Model *m = c->model;
    if (vr >= m->n) {
        slave_error(c, "%s: %s has no variable with value reference %u", function, m->identifier, vr);
        fail(c);
        return NULL;
    }
    const Variable *v = &m->variables[vr];
    if ((int)v->type != type) {
        slave_error(c, "%s: value reference %u is %s, a %s variable (use fmi3Get%s or fmi3Set%s), not %s", function,
                    vr, v->name, TYPE_NAMES[v->type], TYPE_FUNCTIONS[v->type], TYPE_FUNCTIONS[v->type], type_name);
        fail(c);
        return NULL;
    }
    return v;
}

/* FMI 3.0: which variables a host may set in which state. */
static int settable(const Instance *c, const Variable *v) {
    switch (c->state) {
    case INSTANTIATED:
        return v->variability != CONSTANT && (v->initial == EXACT || v->initial == APPROX);
    case INITIALIZATION_MODE:
        return v->variability != CONSTANT && (v->initial == EXACT || v->causality == INPUT);
    case STEP_MODE:
    case EVENT_MODE:
        return v->causality == INPUT || (v->causality == PARAMETER && v->variability == TUNABLE);
    default:
        return 0;
    }
}

static const char *WHAT_IS_SETTABLE[] = {
    "before initialisation a host may set variables with initial exact or approx",
    "in initialisation mode a host may set inputs and variables with initial exact",
    "in step mode a host may set inputs and tunable parameters", "", "",
    "in event mode a host may set inputs and tunable parameters"};

/* A clocked variable is set or got only while its clock is active, or in initialisation mode
   (FMI 3.0, clocked variables); 0 (logged, error state) if not. */
static int clock_allows(Instance *c, const char *function, const Variable *v) {
    if (!v->clocked || c->state == INITIALIZATION_MODE || c->state == TERMINATED || c->state == ERROR_STATE ||
        (c->state == EVENT_MODE && c->clock_active))
        return 1;
    slave_error(c, "%s: %s is clocked by %s, which is not active in state %s: a clocked variable is set and got "
                "only in event mode while its clock is active (after fmi3SetClock, before "
                "fmi3UpdateDiscreteStates), or in initialisation mode", function, v->name,
                c->model->variables[c->model->clock->vr].name, STATE_NAMES[c->state]);
    fail(c);
    return 0;
}

/* The variable of this type and value reference that the host may set now, or NULL (logged). */
static const Variable *to_set(Instance *c, const char *function, Type type, fmi3ValueReference vr) {
    const Variable *v = of_type(c, function, (int)type, TYPE_NAMES[type], vr);
    if (!v || !clock_allows(c, function, v)) return NULL;
    if (v->clocked && c->state == EVENT_MODE) c->outputs_current = 0;
    if (!settable(c, v)) {
        slave_error(c, "%s: %s (causality %s, variability %s) cannot be set in state %s: %s", function, v->name,
                    CAUSALITY_NAMES[v->causality], VARIABILITY_NAMES[v->variability], STATE_NAMES[c->state],
                    WHAT_IS_SETTABLE[c->state]);
        fail(c);
        return NULL;
    }
    return v;
}

/* Outputs are current before a get: in initialisation mode they follow the inputs set so far. */
static int ready_to_get(Instance *c, const char *function, size_t n, const void *vr, const void *value,
                        size_t n_values) {
    if (!allowed(c, function, GET_STATES) || !arrays_given(c, function, n, vr, value, n_values)) return 0;
    if (c->state == INITIALIZATION_MODE && n > 0 && !c->model->initial_outputs(c)) {
        fail(c);
        return 0;
    }
    return 1;
}

/* The variable of this type and value reference that the host may get now, or NULL (logged); a clocked
   output got while its clock is active is computed first. */
static const Variable *to_get(Instance *c, const char *function, Type type, const char *type_name,
                              fmi3ValueReference vr) {
    const Variable *v = of_type(c, function, (int)type, type_name, vr);
    if (!v || !clock_allows(c, function, v)) return NULL;
    if (v->clocked && c->state == EVENT_MODE && !c->outputs_current) {
        c->model->clock->outputs(c);
        c->outputs_current = 1;
    }
    return v;
}

static void free_values(Instance *c) {
    if (c->s)
        for (size_t k = 0; k < c->model->n; k++) free(c->s[k]);
    free(c->f);
    free(c->i32);
    free(c->i64);
    free(c->b);
    free(c->s);
    c->f = NULL;
    c->i32 = NULL;
    c->i64 = NULL;
    c->b = NULL;
    c->s = NULL;
}

/* Values at their start values, state instantiated; 0 (logged) when out of memory. */
static int start_values(Instance *c) {
    const Model *m = c->model;
    free_values(c);
    c->f = calloc(m->n, sizeof *c->f);
    c->i32 = calloc(m->n, sizeof *c->i32);
    c->i64 = calloc(m->n, sizeof *c->i64);
    c->b = calloc(m->n, sizeof *c->b);
    c->s = calloc(m->n, sizeof *c->s);
    if (!c->f || !c->i32 || !c->i64 || !c->b || !c->s) {
        slave_error(c, "out of memory for the variables of %s", m->identifier);
        return 0;
    }
    for (size_t k = 0; k < m->n; k++)
        if (m->variables[k].type == STRING && !slave_set_string(c, k, "")) return 0;
    if (m->defaults) m->defaults(c);
    c->state = INSTANTIATED;
    c->start_time = c->time = 0.0;
    c->terminated = 0;
    c->clock_active = c->clock_done = c->outputs_current = c->interval_told = 0;
    c->ticks = 0;
    c->iteration = c->event_asked = 0;
    c->next_event = INFINITY;
    return 1;
}

/* ---- FMU states ------------------------------------------------------------------------- */
struct FmuState {
    State state;
    int terminated;
    int clock_active, clock_done, outputs_current, interval_told, iteration, event_asked;
    int64_t ticks;
    double next_event;
    double start_time, time;
    double *f;
    int32_t *i32;
    int64_t *i64;
    bool *b;
    char **s;
};

static void free_state(const Model *m, FmuState *st) {
    if (!st) return;
    if (st->s)
        for (size_t k = 0; k < m->n; k++) free(st->s[k]);
    free(st->f);
    free(st->i32);
    free(st->i64);
    free(st->b);
    free(st->s);
    free(st);
}

static FmuState *new_state(const Model *m) {
    FmuState *st = calloc(1, sizeof *st);
    if (!st) return NULL;
    st->f = calloc(m->n, sizeof *st->f);
    st->i32 = calloc(m->n, sizeof *st->i32);
    st->i64 = calloc(m->n, sizeof *st->i64);
    st->b = calloc(m->n, sizeof *st->b);
    st->s = calloc(m->n, sizeof *st->s);
    if (!st->f || !st->i32 || !st->i64 || !st->b || !st->s) {
        free_state(m, st);
        return NULL;
    }
    return st;
}

/* Copy the instance's values into st (its strings replaced); 0 when out of memory. */
static int capture(const Instance *c, FmuState *st) {
    const Model *m = c->model;
    for (size_t k = 0; k < m->n; k++) {
        if (m->variables[k].type != STRING) continue;
        char *copy = malloc(strlen(c->s[k]) + 1);
        if (!copy) return 0;
        free(st->s[k]);
        st->s[k] = strcpy(copy, c->s[k]);
    }
    memcpy(st->f, c->f, m->n * sizeof *st->f);
    memcpy(st->i32, c->i32, m->n * sizeof *st->i32);
    memcpy(st->i64, c->i64, m->n * sizeof *st->i64);
    memcpy(st->b, c->b, m->n * sizeof *st->b);
    st->state = c->state;
    st->terminated = c->terminated;
    st->clock_active = c->clock_active;
    st->clock_done = c->clock_done;
    st->outputs_current = c->outputs_current;
    st->interval_told = c->interval_told;
    st->ticks = c->ticks;
    st->iteration = c->iteration;
    st->event_asked = c->event_asked;
    st->next_event = c->next_event;
    st->start_time = c->start_time;
    st->time = c->time;
    return 1;
}

/* The index of st among the live states of this instance, or -1. */
static long live_index(const Instance *c, const void *st) {
    for (size_t k = 0; k < c->n_states; k++)
        if (c->states[k] == st) return (long)k;
    return -1;
}

static int keep_state(Instance *c, FmuState *st) {
    if (c->n_states == c->cap_states) {
        size_t cap = c->cap_states ? 2 * c->cap_states : 8;
        FmuState **grown = realloc(c->states, cap * sizeof *grown);
        if (!grown) return 0;
        c->states = grown;
        c->cap_states = cap;
    }
    c->states[c->n_states++] = st;
    return 1;
}

/* A live state of this instance, or NULL (logged, error state). */
static FmuState *live_state(Instance *c, const char *function, const void *st) {
    long k = live_index(c, st);
    if (k >= 0) return c->states[k];
    slave_error(c, "%s: FMU state %p was not made by this instance's fmi3GetFMUState or fmi3DeserializeFMUState, "
                "or it was freed", function, st);
    fail(c);
    return NULL;
}

/* ---- common functions ------------------------------------------------------------------- */
const char *fmi3GetVersion(void) { return fmi3Version; }

static const char *CATEGORIES = "logEvents, logStatusError";

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean on, size_t n, const fmi3String categories[]) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    if (n > 0 && !categories) {
        slave_error(c, "fmi3SetDebugLogging with %zu categories but a NULL array", n);
        return fail(c);
    }
    for (size_t k = 0; k < n; k++) {
        const char *cat = categories[k];
        if (!cat || (strcmp(cat, "logEvents") && strcmp(cat, "logStatusError"))) {
            slave_error(c, "fmi3SetDebugLogging: unknown log category '%s' (known: %s)", cat ? cat : "(null)",
                        CATEGORIES);
            return fail(c);
        }
    }
    if (n == 0) {
        c->log_events = c->log_errors = on;
        return fmi3OK;
    }
    if (on) c->log_events = c->log_errors = 0;          /* only the categories named */
    for (size_t k = 0; k < n; k++) {
        if (!strcmp(categories[k], "logEvents")) c->log_events = on;
        else c->log_errors = on;
    }
    return fmi3OK;
}

/* The reason an instantiation failed, through the host's logger whatever loggingOn says. */
static void refuse_instance(fmi3LogMessageCallback logger, fmi3InstanceEnvironment env, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static void refuse_instance(fmi3LogMessageCallback logger, fmi3InstanceEnvironment env, const char *fmt, ...) {
    Instance tmp = {.model = &MODEL, .env = env, .logger = logger, .log_errors = 1};
    va_list ap;
    va_start(ap, fmt);
    vlog(&tmp, fmi3Error, "logStatusError", fmt, ap);
    va_end(ap);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resource_path,
                                         fmi3Boolean visible, fmi3Boolean logging, fmi3Boolean event_mode_used,
                                         fmi3Boolean early_return_allowed,
                                         const fmi3ValueReference required_intermediate[], size_t n_intermediate,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback logger,
                                         fmi3IntermediateUpdateCallback intermediate_update) {
    const char *f = "fmi3InstantiateCoSimulation";
    if (!name || !*name) {
        refuse_instance(logger, env, "%s: the instance name is empty", f);
        return NULL;
    }
    if (!token || strcmp(token, MODEL.token) != 0) {
        refuse_instance(logger, env, "%s: instantiation token %s does not match this binary's %s", f,
                        token ? token : "(null)", MODEL.token);
        return NULL;
    }
    if (event_mode_used && !MODEL.clock) {
        refuse_instance(logger, env, "%s: eventModeUsed = true, but %s has no event mode (hasEventMode=\"false\")",
                        f, MODEL.identifier);
        return NULL;
    }
    if (!event_mode_used && MODEL.clock) {
        refuse_instance(logger, env, "%s: eventModeUsed = false, but %s has the Clock %s: FMI 3.0 requires "
                        "eventModeUsed = true for an FMU with clocks", f, MODEL.identifier,
                        MODEL.variables[MODEL.clock->vr].name);
        return NULL;
    }
    if (n_intermediate > 0) {
        refuse_instance(logger, env, "%s: %zu required intermediate variables, but %s provides no intermediate "
                        "update (providesIntermediateUpdate=\"false\")", f, n_intermediate, MODEL.identifier);
        return NULL;
    }
    Instance *c = calloc(1, sizeof *c);
    char *copy = malloc(strlen(name) + 1);
    if (!c || !copy) {
        refuse_instance(logger, env, "%s: out of memory", f);
        free(c);
        free(copy);
        return NULL;
    }
    c->model = &MODEL;
    c->name = strcpy(copy, name);
    c->env = env;
    c->logger = logger;
    c->log_events = c->log_errors = logging;
    c->early_return_allowed = early_return_allowed;
    c->event_mode_used = event_mode_used;
    if (!start_values(c)) {
        free_values(c);
        free(c->name);
        free(c);
        return NULL;
    }
    return c;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resource_path,
                                          fmi3Boolean visible, fmi3Boolean logging, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback logger) {
    refuse_instance(logger, env, "fmi3InstantiateModelExchange: %s is a co-simulation FMU only (no <ModelExchange> "
                    "in its modelDescription.xml)", MODEL.identifier);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resource_path,
                                               fmi3Boolean visible, fmi3Boolean logging, fmi3InstanceEnvironment env,
                                               fmi3LogMessageCallback logger, fmi3ClockUpdateCallback clock_update,
                                               fmi3LockPreemptionCallback lock,
                                               fmi3UnlockPreemptionCallback unlock) {
    refuse_instance(logger, env, "fmi3InstantiateScheduledExecution: %s is a co-simulation FMU only (no "
                    "<ScheduledExecution> in its modelDescription.xml)", MODEL.identifier);
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Instance *c = instance;
    if (!c) return;
    for (size_t k = 0; k < c->n_states; k++) free_state(c->model, c->states[k]);
    free(c->states);
    free_values(c);
    free(c->name);
    free(c);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean tol_defined, fmi3Float64 tol,
                                       fmi3Float64 start, fmi3Boolean stop_defined, fmi3Float64 stop) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    if (!allowed(c, "fmi3EnterInitializationMode", S(INSTANTIATED))) return fmi3Error;
    if (!isfinite(start) || (stop_defined && !(isfinite(stop) && stop >= start))) {
        slave_error(c, "fmi3EnterInitializationMode: start time %g s, stop time %g s: both must be finite, "
                    "stop >= start", start, stop);
        return fail(c);
    }
    c->start_time = c->time = start;
    c->state = INITIALIZATION_MODE;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    if (!allowed(c, "fmi3ExitInitializationMode", S(INITIALIZATION_MODE))) return fmi3Error;
    if ((c->model->check && !c->model->check(c)) || !c->model->initial_outputs(c)) return fail(c);
    c->state = c->event_mode_used ? EVENT_MODE : STEP_MODE;    /* FMI 3.0: event mode first, if used */
    c->clock_active = c->clock_done = 0;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    if (!allowed(c, "fmi3Terminate", S(STEP_MODE) | S(EVENT_MODE))) return fmi3Error;
    c->state = TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    return start_values(c) ? fmi3OK : fail(c);
}

/* ---- getters and setters of the types the models have ------------------------------------ */
#define GETTER(NAME, CTYPE, TYPE, ARRAY)                                                                   \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, CTYPE value[],  \
                             size_t n_values) {                                                            \
        Instance *c = instance;                                                                            \
        if (!c) return fmi3Error;                                                                          \
        if (!ready_to_get(c, "fmi3Get" #NAME, n, vr, value, n_values)) return fmi3Error;                  \
        for (size_t k = 0; k < n; k++) {                                                                   \
            if (!to_get(c, "fmi3Get" #NAME, TYPE, #NAME, vr[k])) return fmi3Error;                         \
            value[k] = c->ARRAY[vr[k]];                                                                    \
        }                                                                                                  \
        return fmi3OK;                                                                                     \
    }

GETTER(Int32, fmi3Int32, INT32, i32)
GETTER(Int64, fmi3Int64, ENUMERATION, i64)
GETTER(Boolean, fmi3Boolean, BOOLEAN, b)

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Float64 value[],
                          size_t n_values) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    if (!ready_to_get(c, "fmi3GetFloat64", n, vr, value, n_values)) return fmi3Error;
    for (size_t k = 0; k < n; k++) {
        const Variable *v = to_get(c, "fmi3GetFloat64", FLOAT64, "Float64", vr[k]);
        if (!v) return fmi3Error;
        value[k] = v->causality == INDEPENDENT ? c->time : c->f[vr[k]];
    }
    return fmi3OK;
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3String value[],
                         size_t n_values) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    if (!ready_to_get(c, "fmi3GetString", n, vr, value, n_values)) return fmi3Error;
    for (size_t k = 0; k < n; k++) {
        if (!to_get(c, "fmi3GetString", STRING, "String", vr[k])) return fmi3Error;
        value[k] = c->s[vr[k]];
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Float64 value[],
                          size_t n_values) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    if (!allowed(c, "fmi3SetFloat64", SET_STATES) || !arrays_given(c, "fmi3SetFloat64", n, vr, value, n_values))
        return fmi3Error;
    for (size_t k = 0; k < n; k++) {
        const Variable *v = to_set(c, "fmi3SetFloat64", FLOAT64, vr[k]);
        if (!v) return fmi3Error;
        if (!isfinite(value[k])) {
            slave_error(c, "fmi3SetFloat64: %s = %g is not a finite number", v->name, value[k]);
            return fail(c);
        }
        c->f[vr[k]] = value[k];
    }
    return fmi3OK;
}

#define SETTER(NAME, CTYPE, TYPE, ARRAY)                                                                   \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,               \
                             const CTYPE value[], size_t n_values) {                                       \
        Instance *c = instance;                                                                            \
        if (!c) return fmi3Error;                                                                          \
        if (!allowed(c, "fmi3Set" #NAME, SET_STATES) ||                                                    \
            !arrays_given(c, "fmi3Set" #NAME, n, vr, value, n_values))                                     \
            return fmi3Error;                                                                              \
        for (size_t k = 0; k < n; k++) {                                                                   \
            if (!to_set(c, "fmi3Set" #NAME, TYPE, vr[k])) return fmi3Error;                                \
            c->ARRAY[vr[k]] = value[k];                                                                    \
        }                                                                                                  \
        return fmi3OK;                                                                                     \
    }

SETTER(Int32, fmi3Int32, INT32, i32)
SETTER(Int64, fmi3Int64, ENUMERATION, i64)
SETTER(Boolean, fmi3Boolean, BOOLEAN, b)

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3String value[],
                         size_t n_values) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    if (!allowed(c, "fmi3SetString", SET_STATES) || !arrays_given(c, "fmi3SetString", n, vr, value, n_values))
        return fmi3Error;
    for (size_t k = 0; k < n; k++) {
        const Variable *v = to_set(c, "fmi3SetString", STRING, vr[k]);
        if (!v) return fmi3Error;
        if (!value[k]) {
            slave_error(c, "fmi3SetString: %s = NULL: give a string (\"\" for empty)", v->name);
            return fail(c);
        }
        if (!slave_set_string(c, vr[k], value[k])) return fail(c);
    }
    return fmi3OK;
}

/* ---- getters and setters of the types no model here has ----------------------------------- */
/* In a state where the call is allowed: nothing to do for no value reference, else refused by name. */
static fmi3Status no_such_type(fmi3Instance instance, const char *function, unsigned states, const char *type,
                               size_t n, const void *vr, const void *value, size_t n_values) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    if (!allowed(c, function, states) || !arrays_given(c, function, n, vr, value, n_values)) return fmi3Error;
    return n == 0 || of_type(c, function, -1, type, ((const fmi3ValueReference *)vr)[0]) ? fmi3OK : fmi3Error;
}

#define NO_SUCH_GETTER(NAME, CTYPE)                                                                        \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, CTYPE value[],  \
                             size_t n_values) {                                                            \
        return no_such_type(instance, "fmi3Get" #NAME, GET_STATES, #NAME, n, vr, value, n_values);         \
    }
#define NO_SUCH_SETTER(NAME, CTYPE)                                                                        \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,               \
                             const CTYPE value[], size_t n_values) {                                       \
        return no_such_type(instance, "fmi3Set" #NAME, SET_STATES, #NAME, n, vr, value, n_values);         \
    }
#define NO_SUCH_TYPE(NAME, CTYPE) NO_SUCH_GETTER(NAME, CTYPE) NO_SUCH_SETTER(NAME, CTYPE)

NO_SUCH_TYPE(Float32, fmi3Float32)
NO_SUCH_TYPE(Int8, fmi3Int8)
NO_SUCH_TYPE(UInt8, fmi3UInt8)
NO_SUCH_TYPE(Int16, fmi3Int16)
NO_SUCH_TYPE(UInt16, fmi3UInt16)
NO_SUCH_TYPE(UInt32, fmi3UInt32)
NO_SUCH_TYPE(UInt64, fmi3UInt64)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, size_t sizes[],
                         fmi3Binary value[], size_t n_values) {
    return no_such_type(instance, "fmi3GetBinary", GET_STATES, "Binary", n, vr, value, n_values);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const size_t sizes[],
                         const fmi3Binary value[], size_t n_values) {
    return no_such_type(instance, "fmi3SetBinary", SET_STATES, "Binary", n, vr, value, n_values);
}

/* ---- the clock (a model with one; see ClockInfo) ------------------------------------------ */
static double tick_time(const Instance *c, int64_t k) {
    const ClockInfo *k_ = c->model->clock;
    return c->start_time + k_->shift(c) + (double)k * k_->interval(c);
}

static int same_time(double a, double b) { return fabs(a - b) <= 1e-9 * fmax(1.0, fabs(b)); }

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Clock value[]) {
    Instance *c = instance;
    if (!c || !c->model->clock) return no_such_type(instance, "fmi3GetClock", GET_STATES, "Clock", n, vr, value, n);
    if (!allowed(c, "fmi3GetClock", GET_STATES) || !arrays_given(c, "fmi3GetClock", n, vr, value, n))
        return fmi3Error;
    for (size_t k = 0; k < n; k++) {
        if (!of_type(c, "fmi3GetClock", CLOCK, "Clock", vr[k])) return fmi3Error;
        value[k] = c->clock_active ? fmi3ClockActive : fmi3ClockInactive;
    }
    return fmi3OK;
}

/* An input clock is set active in event mode at its tick instants only, once per event mode. */
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Clock value[]) {
    Instance *c = instance;
    const char *f = "fmi3SetClock";
    if (!c || !c->model->clock) return no_such_type(instance, f, SET_STATES, "Clock", n, vr, value, n);
    if (!allowed(c, f, S(EVENT_MODE)) || !arrays_given(c, f, n, vr, value, n)) return fmi3Error;
    for (size_t k = 0; k < n; k++) {
        const Variable *v = of_type(c, f, CLOCK, "Clock", vr[k]);
        if (!v) return fmi3Error;
        if (!value[k]) {
            c->clock_active = 0;
            continue;
        }
        if (c->clock_done) {
            slave_error(c, "%s: %s was already active in this event mode (a time-based clock is active for one "
                        "fmi3UpdateDiscreteStates per event mode)", f, v->name);
            return fail(c);
        }
        double due = tick_time(c, c->ticks);
        if (!same_time(c->time, due)) {
            slave_error(c, "%s: %s set active at t = %.17g s, but its next tick is at t = %.17g s (start %.17g s + "
                        "shift %.17g s + %lld intervals of %.17g s)", f, v->name, c->time, due, c->start_time,
                        c->model->clock->shift(c), (long long)c->ticks, c->model->clock->interval(c));
            return fail(c);
        }
        c->clock_active = 1;
        c->outputs_current = 0;
    }
    return fmi3OK;
}

/* ---- FMU state functions ------------------------------------------------------------------ */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    if (!allowed(c, "fmi3GetFMUState", ANY_STATE & ~S(ERROR_STATE))) return fmi3Error;
    if (!state) {
        slave_error(c, "fmi3GetFMUState: NULL pointer for the state");
        return fail(c);
    }
    FmuState *st = *state ? live_state(c, "fmi3GetFMUState", *state) : new_state(c->model);
    if (!st) {
        if (!*state) slave_error(c, "fmi3GetFMUState: out of memory");
        return fail(c);
    }
    if (!capture(c, st) || (!*state && !keep_state(c, st))) {
        if (!*state) free_state(c->model, st);
        slave_error(c, "fmi3GetFMUState: out of memory");
        return fail(c);
    }
    *state = st;
    return fmi3OK;
}

/* Put st's values into the instance; 0 when out of memory. */
static int restore(Instance *c, const FmuState *st) {
    const Model *m = c->model;
    for (size_t k = 0; k < m->n; k++)
        if (m->variables[k].type == STRING && !slave_set_string(c, k, st->s[k])) return 0;
    memcpy(c->f, st->f, m->n * sizeof *c->f);
    memcpy(c->i32, st->i32, m->n * sizeof *c->i32);
    memcpy(c->i64, st->i64, m->n * sizeof *c->i64);
    memcpy(c->b, st->b, m->n * sizeof *c->b);
    c->state = st->state;
    c->terminated = st->terminated;
    c->clock_active = st->clock_active;
    c->clock_done = st->clock_done;
    c->outputs_current = st->outputs_current;
    c->interval_told = st->interval_told;
    c->ticks = st->ticks;
    c->iteration = st->iteration;
    c->event_asked = st->event_asked;
    c->next_event = st->next_event;
    c->start_time = st->start_time;
    c->time = st->time;
    return 1;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    FmuState *st = live_state(c, "fmi3SetFMUState", state);
    if (!st) return fmi3Error;
    return restore(c, st) ? fmi3OK : fail(c);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    if (!state || !*state) return fmi3OK;                   /* FMI 3.0: a NULL state is ignored */
    long k = live_index(c, *state);
    if (k < 0) {
        live_state(c, "fmi3FreeFMUState", *state);
        return fmi3Error;
    }
    free_state(c->model, c->states[k]);
    c->states[k] = c->states[--c->n_states];
    *state = NULL;
    return fmi3OK;
}

/* The serialised form: TAG, token length and token, state, terminated, start time, time, the
   number of variables, then each variable's value (Float64 8 bytes, Int32 4, Enumeration 8,
   Boolean 1, String its length in 8 bytes and its bytes). */
static const char TAG[8] = "SMNFMI3";

typedef struct {
    fmi3Byte *out;                   /* NULL: only count */
    const fmi3Byte *in;
    size_t at, size;
} Bytes;

static void put(Bytes *b, const void *p, size_t n) {
    if (b->out) memcpy(b->out + b->at, p, n);
    b->at += n;
}

static int take(Bytes *b, void *p, size_t n) {
    if (b->size - b->at < n) return 0;
    memcpy(p, b->in + b->at, n);
    b->at += n;
    return 1;
}

static size_t serialise(const Model *m, const FmuState *st, fmi3Byte *out) {
    Bytes b = {.out = out};
    uint64_t token_length = strlen(m->token), n = m->n;
    int32_t state = st->state, terminated = st->terminated;
    put(&b, TAG, sizeof TAG);
    put(&b, &token_length, sizeof token_length);
    put(&b, m->token, token_length);
    put(&b, &state, sizeof state);
    put(&b, &terminated, sizeof terminated);
    put(&b, &st->start_time, sizeof st->start_time);
    put(&b, &st->time, sizeof st->time);
    if (m->clock) {
        int32_t flags[6] = {st->clock_active, st->clock_done, st->outputs_current, st->interval_told,
                            st->event_asked, st->iteration};
        put(&b, flags, sizeof flags);
        put(&b, &st->ticks, sizeof st->ticks);
        put(&b, &st->next_event, sizeof st->next_event);
    }
    put(&b, &n, sizeof n);
    for (size_t k = 0; k < m->n; k++) {
        switch (m->variables[k].type) {
        case FLOAT64: put(&b, &st->f[k], sizeof st->f[k]); break;
        case INT32: put(&b, &st->i32[k], sizeof st->i32[k]); break;
        case ENUMERATION: put(&b, &st->i64[k], sizeof st->i64[k]); break;
        case BOOLEAN:
        case CLOCK: {
            uint8_t v = st->b[k];
            put(&b, &v, 1);
            break;
        }
        case STRING: {
            uint64_t len = strlen(st->s[k]);
            put(&b, &len, sizeof len);
            put(&b, st->s[k], len);
            break;
        }
        }
    }
    return b.at;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state, size_t *size) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    FmuState *st = live_state(c, "fmi3SerializedFMUStateSize", state);
    if (!st) return fmi3Error;
    if (!size) {
        slave_error(c, "fmi3SerializedFMUStateSize: NULL pointer for the size");
        return fail(c);
    }
    *size = serialise(c->model, st, NULL);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state, fmi3Byte bytes[], size_t size) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    FmuState *st = live_state(c, "fmi3SerializeFMUState", state);
    if (!st) return fmi3Error;
    size_t needed = serialise(c->model, st, NULL);
    if (!bytes || size < needed) {
        slave_error(c, "fmi3SerializeFMUState: a buffer of %zu bytes%s, the state needs %zu "
                    "(fmi3SerializedFMUStateSize)", size, bytes ? "" : " (NULL)", needed);
        return fail(c);
    }
    serialise(c->model, st, bytes);
    return fmi3OK;
}

/* The clock's part of a state (a model with a clock); 0 if cut off or not flags. */
static int take_clock(Bytes *b, FmuState *st) {
    int32_t flags[6];
    if (!take(b, flags, sizeof flags) || !take(b, &st->ticks, sizeof st->ticks) || st->ticks < 0 ||
        !take(b, &st->next_event, sizeof st->next_event) || isnan(st->next_event) || flags[5] < 0)
        return 0;
    for (int k = 0; k < 5; k++)
        if (flags[k] != 0 && flags[k] != 1) return 0;
    st->event_asked = flags[4];
    st->iteration = flags[5];
    st->clock_active = flags[0];
    st->clock_done = flags[1];
    st->outputs_current = flags[2];
    st->interval_told = flags[3];
    return 1;
}

/* st from the bytes; NULL with the reason in `why` when they are no state of this model. */
static int deserialise(const Model *m, Bytes *b, FmuState *st, char *why, size_t n_why) {
    char tag[sizeof TAG];
    uint64_t token_length, n;
    int32_t state, terminated;
    if (!take(b, tag, sizeof tag) || memcmp(tag, TAG, sizeof TAG) != 0) {
        snprintf(why, n_why, "they are not a serialised FMU state of the FMUs in tests/c_fmus3");
        return 0;
    }
    if (!take(b, &token_length, sizeof token_length) || token_length != strlen(m->token) ||
        b->size - b->at < token_length || memcmp(b->in + b->at, m->token, token_length) != 0) {
        snprintf(why, n_why, "they are a state of another FMU (not instantiation token %s)", m->token);
        return 0;
    }
    b->at += token_length;
    if (!take(b, &state, sizeof state) || !take(b, &terminated, sizeof terminated) ||
        !take(b, &st->start_time, sizeof st->start_time) || !take(b, &st->time, sizeof st->time) ||
        (m->clock && !take_clock(b, st)) || !take(b, &n, sizeof n)) {
        snprintf(why, n_why, "they end after %zu bytes, inside the header", b->at);
        return 0;
    }
    if (state < INSTANTIATED || (state > TERMINATED && !(m->clock && state == EVENT_MODE)) ||
        (terminated != 0 && terminated != 1) ||
        !isfinite(st->start_time) || !isfinite(st->time) || n != m->n) {
        snprintf(why, n_why, "their header is not that of a state of %s (state %d, terminated %d, times %g s and "
                 "%g s, %llu variables of %zu)", m->identifier, (int)state, (int)terminated, st->start_time,
                 st->time, (unsigned long long)n, m->n);
        return 0;
    }
    st->state = (State)state;
    st->terminated = terminated;
    for (size_t k = 0; k < m->n; k++) {
        const Variable *v = &m->variables[k];
        int ok = 1;
        switch (v->type) {
        case FLOAT64: ok = take(b, &st->f[k], sizeof st->f[k]) && isfinite(st->f[k]); break;
        case INT32: ok = take(b, &st->i32[k], sizeof st->i32[k]); break;
        case ENUMERATION: ok = take(b, &st->i64[k], sizeof st->i64[k]); break;
        case BOOLEAN:
        case CLOCK: {
            uint8_t x;
            ok = take(b, &x, 1) && x <= 1;
            st->b[k] = x;
            break;
        }
        case STRING: {
            uint64_t len;
            ok = take(b, &len, sizeof len) && b->size - b->at >= len && !memchr(b->in + b->at, 0, len);
            if (ok) {
                st->s[k] = malloc(len + 1);
                if (!st->s[k]) {
                    snprintf(why, n_why, "out of memory");
                    return 0;
                }
                memcpy(st->s[k], b->in + b->at, len);
                st->s[k][len] = 0;
                b->at += len;
            }
            break;
        }
        }
        if (!ok) {
            snprintf(why, n_why, "the value of %s (%s) at byte %zu is cut off or not a valid value", v->name,
                     TYPE_NAMES[v->type], b->at);
            return 0;
        }
    }
    if (b->at != b->size) {
        snprintf(why, n_why, "%zu bytes are left over after the last variable", b->size - b->at);
        return 0;
    }
    return 1;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte bytes[], size_t size,
                                   fmi3FMUState *state) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    if (!state || (!bytes && size > 0)) {
        slave_error(c, "fmi3DeserializeFMUState: NULL pointer for the %s", state ? "bytes" : "state");
        return fail(c);
    }
    FmuState *st = new_state(c->model);
    if (!st) {
        slave_error(c, "fmi3DeserializeFMUState: out of memory");
        return fail(c);
    }
    char why[256];
    Bytes b = {.in = bytes, .size = size};
    if (!deserialise(c->model, &b, st, why, sizeof why)) {
        free_state(c->model, st);
        slave_error(c, "fmi3DeserializeFMUState: the %zu bytes are refused: %s", size, why);
        return fail(c);
    }
    if (!keep_state(c, st)) {
        free_state(c->model, st);
        slave_error(c, "fmi3DeserializeFMUState: out of memory");
        return fail(c);
    }
    *state = st;
    return fmi3OK;
}

/* ---- event mode (a model with a clock) ------------------------------------------------------ */
#define NO_EVENT_MODE "hasEventMode=\"false\""

static fmi3Status unsupported(fmi3Instance instance, const char *function, const char *flag);

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    Instance *c = instance;
    if (!c || !c->event_mode_used) return unsupported(instance, "fmi3EnterEventMode", NO_EVENT_MODE);
    if (!allowed(c, "fmi3EnterEventMode", S(STEP_MODE))) return fmi3Error;
    c->state = EVENT_MODE;
    c->clock_active = c->clock_done = 0;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    Instance *c = instance;
    if (!c || !c->event_mode_used) return unsupported(instance, "fmi3EnterStepMode (after event mode)", NO_EVENT_MODE);
    if (!allowed(c, "fmi3EnterStepMode", S(EVENT_MODE))) return fmi3Error;
    if (c->clock_active) {
        slave_error(c, "fmi3EnterStepMode: %s is still active: its tick ends with fmi3UpdateDiscreteStates",
                    c->model->variables[c->model->clock->vr].name);
        return fail(c);
    }
    if (c->iteration) {
        slave_error(c, "fmi3EnterStepMode: the last fmi3UpdateDiscreteStates said discreteStatesNeedUpdate: another "
                    "event iteration is needed first");
        return fail(c);
    }
    c->state = STEP_MODE;
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *need_update, fmi3Boolean *terminate,
                                    fmi3Boolean *nominals_changed, fmi3Boolean *values_changed,
                                    fmi3Boolean *next_defined, fmi3Float64 *next_time) {
    Instance *c = instance;
    if (!c || !c->event_mode_used) return unsupported(instance, "fmi3UpdateDiscreteStates", NO_EVENT_MODE);
    if (!allowed(c, "fmi3UpdateDiscreteStates", S(EVENT_MODE))) return fmi3Error;
    if (!need_update || !terminate || !nominals_changed || !values_changed || !next_defined || !next_time) {
        slave_error(c, "fmi3UpdateDiscreteStates: NULL pointer for one of its six results");
        return fail(c);
    }
    const ClockInfo *k = c->model->clock;
    if (c->clock_active) {                       /* the tick: its outputs, then the clock is deactivated */
        if (!c->outputs_current) k->outputs(c);
        slave_info(c, "tick %lld of %s at t = %.17g s", (long long)c->ticks, c->model->variables[k->vr].name, c->time);
        c->ticks++;
        c->clock_active = 0;
        c->clock_done = 1;
        c->outputs_current = 0;
        double after = k->event_after ? k->event_after(c) : 0.0;
        c->next_event = after > 0 ? c->time + after : INFINITY;
        if (k->ends && k->ends(c)) {
            slave_info(c, "the simulation ends at tick %lld (t = %.17g s)", (long long)c->ticks - 1, c->time);
            c->terminated = 1;
        }
    } else if (isfinite(c->next_event) && (c->next_event <= c->time || same_time(c->time, c->next_event))) {
        slave_info(c, "time event at t = %.17g s", c->time);
        c->next_event = INFINITY;
    }
    c->iteration++;
    *need_update = c->iteration < (k->iterations ? k->iterations(c) : 1) ? fmi3True : fmi3False;
    if (!*need_update) {                        /* the event mode is complete */
        c->iteration = 0;
        c->event_asked = 0;
        if (k->events_vr) c->i32[k->events_vr]++;
    }
    *terminate = c->terminated ? fmi3True : fmi3False;
    *nominals_changed = *values_changed = fmi3False;
    *next_defined = isfinite(c->next_event) ? fmi3True : fmi3False;
    *next_time = isfinite(c->next_event) ? c->next_event : 0.0;
    return fmi3OK;
}

/* The clock's interval or shift, in initialisation mode or event mode. */
static int clock_query(Instance *c, const char *function, const fmi3ValueReference vr[], size_t n,
                       const void *values) {
    if (!allowed(c, function, S(INITIALIZATION_MODE) | S(EVENT_MODE)) || !arrays_given(c, function, n, vr, values, n))
        return 0;
    for (size_t k = 0; k < n; k++)
        if (!of_type(c, function, CLOCK, "Clock", vr[k])) return 0;
    return 1;
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    Instance *c = instance;
    if (!c || !c->model->clock) return unsupported(instance, "fmi3GetIntervalDecimal", "no Clock variables");
    if (!clock_query(c, "fmi3GetIntervalDecimal", vr, n, intervals)) return fmi3Error;
    if (n > 0 && !qualifiers) {
        slave_error(c, "fmi3GetIntervalDecimal with %zu value references but a NULL qualifiers array", n);
        return fail(c);
    }
    for (size_t k = 0; k < n; k++) {
        intervals[k] = c->model->clock->interval(c);
        /* a fixed clock's interval is new to the host in initialisation mode, once */
        qualifiers[k] = c->model->clock->fixed && c->state == INITIALIZATION_MODE && !c->interval_told
                            ? fmi3IntervalChanged : fmi3IntervalUnchanged;
    }
    if (c->state == INITIALIZATION_MODE) c->interval_told = 1;
    return fmi3OK;
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Float64 shifts[]) {
    Instance *c = instance;
    if (!c || !c->model->clock) return unsupported(instance, "fmi3GetShiftDecimal", "no Clock variables");
    if (!clock_query(c, "fmi3GetShiftDecimal", vr, n, shifts)) return fmi3Error;
    for (size_t k = 0; k < n; k++) shifts[k] = c->model->clock->shift(c);
    return fmi3OK;
}

/* ---- stepping ----------------------------------------------------------------------------- */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h, fmi3Boolean no_prior,
                      fmi3Boolean *event_handling_needed, fmi3Boolean *terminate_simulation, fmi3Boolean *early_return,
                      fmi3Float64 *last_successful_time) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    if (!allowed(c, "fmi3DoStep", S(STEP_MODE))) return fmi3Error;
    if (!event_handling_needed || !terminate_simulation || !early_return || !last_successful_time) {
        slave_error(c, "fmi3DoStep: NULL pointer for eventHandlingNeeded, terminateSimulation, earlyReturn or "
                    "lastSuccessfulTime");
        return fail(c);
    }
    if (c->terminated) {
        slave_error(c, "fmi3DoStep at t = %.17g s: %s ended the simulation at t = %.17g s (terminateSimulation); "
                    "call fmi3Terminate", t, c->model->identifier, c->time);
        return fail(c);
    }
    if (!(isfinite(h) && h > 0)) {
        slave_error(c, "fmi3DoStep: communication step %g s: must be finite and > 0", h);
        return fail(c);
    }
    if (!(isfinite(t) && fabs(t - c->time) <= 1e-9 * fmax(1.0, fabs(c->time)))) {
        slave_error(c, "fmi3DoStep at t = %.17g s, but the FMU is at t = %.17g s (the end of its last step)", t,
                    c->time);
        return fail(c);
    }
    const ClockInfo *k = c->model->clock;
    if (k) {                                     /* a tick or time event inside the step needed event mode */
        double due = tick_time(c, c->ticks);
        if (due < t + h && !same_time(due, t + h)) {
            slave_error(c, "fmi3DoStep from t = %.17g s to %.17g s passes tick %lld of %s at t = %.17g s, which "
                        "was not set active in event mode", t, t + h, (long long)c->ticks,
                        c->model->variables[k->vr].name, due);
            return fail(c);
        }
        if (isfinite(c->next_event) && c->next_event < t + h && !same_time(c->next_event, t + h)) {
            slave_error(c, "fmi3DoStep from t = %.17g s to %.17g s passes the time event at t = %.17g s "
                        "(nextEventTime) without event mode", t, t + h, c->next_event);
            return fail(c);
        }
        if (c->event_asked) {
            slave_error(c, "fmi3DoStep at t = %.17g s: the last fmi3DoStep said eventHandlingNeeded, but there was "
                        "no event mode since", t);
            return fail(c);
        }
    }
    if (!c->model->step(c, t, h)) return fail(c);
    if (!c->terminated) c->time = t + h;
    c->event_asked = k && k->step_events && k->step_events(c);
    *event_handling_needed = c->event_asked ? fmi3True : fmi3False;
    *terminate_simulation = c->terminated ? fmi3True : fmi3False;
    *early_return = c->early_return_allowed && c->time < t + h - 1e-9 * fmax(1.0, fabs(t + h));
    *last_successful_time = c->time;
    return fmi3OK;
}

/* ---- what these FMUs do not support ----------------------------------------------------- */
static fmi3Status unsupported(fmi3Instance instance, const char *function, const char *flag) {
    Instance *c = instance;
    if (!c) return fmi3Error;
    slave_error(c, "%s is not supported by %s (its modelDescription.xml: %s)", function, c->model->identifier, flag);
    return fail(c);
}

#define NO_ME "no <ModelExchange>"

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    return unsupported(c, "fmi3EvaluateDiscreteStates", NO_EVENT_MODE);
}
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n) {
    return unsupported(c, "fmi3GetNumberOfVariableDependencies", "providesPerElementDependencies=\"false\"; "
                       "the dependencies are in its ModelStructure");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t a[], fmi3ValueReference b[],
                                       size_t d[], fmi3DependencyKind e[], size_t n) {
    return unsupported(c, "fmi3GetVariableDependencies", "providesPerElementDependencies=\"false\"; "
                       "the dependencies are in its ModelStructure");
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference a[], size_t na,
                                        const fmi3ValueReference b[], size_t nb, const fmi3Float64 d[], size_t nd,
                                        fmi3Float64 e[], size_t ne) {
    return unsupported(c, "fmi3GetDirectionalDerivative", "providesDirectionalDerivatives=\"false\"");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference a[], size_t na,
                                    const fmi3ValueReference b[], size_t nb, const fmi3Float64 d[], size_t nd,
                                    fmi3Float64 e[], size_t ne) {
    return unsupported(c, "fmi3GetAdjointDerivative", "providesAdjointDerivatives=\"false\"");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterConfigurationMode", "no structural parameters");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3ExitConfigurationMode", "no structural parameters");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 a[],
                                   fmi3UInt64 b[], fmi3IntervalQualifier q[]) {
    return unsupported(c, "fmi3GetIntervalFraction", "no Clock variables");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 a[],
                                fmi3UInt64 b[]) {
    return unsupported(c, "fmi3GetShiftFraction", "no Clock variables");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 a[]) {
    return unsupported(c, "fmi3SetIntervalDecimal", "no Clock variables");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 a[],
                                   const fmi3UInt64 b[]) {
    return unsupported(c, "fmi3SetIntervalFraction", "no Clock variables");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 a[]) {
    return unsupported(c, "fmi3SetShiftDecimal", "no Clock variables");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 a[],
                                const fmi3UInt64 b[]) {
    return unsupported(c, "fmi3SetShiftFraction", "no Clock variables");
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterContinuousTimeMode", NO_ME);
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean no_prior, fmi3Boolean *a, fmi3Boolean *b) {
    return unsupported(c, "fmi3CompletedIntegratorStep", NO_ME);
}
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t) { return unsupported(c, "fmi3SetTime", NO_ME); }
fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t n) {
    return unsupported(c, "fmi3SetContinuousStates", NO_ME);
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 x[], size_t n) {
    return unsupported(c, "fmi3GetContinuousStateDerivatives", NO_ME);
}
fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 x[], size_t n) {
    return unsupported(c, "fmi3GetEventIndicators", NO_ME);
}
fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n) {
    return unsupported(c, "fmi3GetContinuousStates", NO_ME);
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n) {
    return unsupported(c, "fmi3GetNominalsOfContinuousStates", NO_ME);
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    return unsupported(c, "fmi3GetNumberOfEventIndicators", NO_ME);
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    return unsupported(c, "fmi3GetNumberOfContinuousStates", NO_ME);
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Int32 o[],
                                    fmi3Float64 v[], size_t nv) {
    return unsupported(c, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder=\"0\"");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clock, fmi3Float64 t) {
    return unsupported(c, "fmi3ActivateModelPartition", "no <ScheduledExecution>");
}
