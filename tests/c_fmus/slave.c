/* The FMI 2.0 co-simulation API of the test FMUs in tests/c_fmus (see slave.h).
 *
 * States and calls follow the FMI 2.0 standard (section 4.2.4): a call made in a state where the
 * standard does not allow it, a value reference the model does not have, a variable the host may
 * not set in the current state or a non-finite Real is refused with fmi2Error and a logged message
 * that names the variable, the value and what is accepted. After fmi2Error only the getters,
 * fmi2Terminate, fmi2Reset and fmi2FreeInstance are allowed. The FMU states (fmi2GetFMUstate...),
 * directional derivatives, input/output derivatives and asynchronous steps are not supported
 * (refused with fmi2Error and a message).
 *
 * Log categories: logEvents (fmi2OK: events inside a step, when debug logging is on),
 * logStatusDiscard (fmi2Discard) and logStatusError (fmi2Error); the last two are always logged.
 */
#include "slave.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *STATE_NAMES[] = {"instantiated", "initialization mode", "step mode",
                                     "step failed (after fmi2Discard)", "terminated", "error"};
static const char *CAUSALITY_NAMES[] = {"parameter", "input", "output", "local"};
static const char *VARIABILITY_NAMES[] = {"constant", "fixed", "tunable", "discrete", "continuous"};

#define IN(state, mask) (((mask) >> (state)) & 1u)
#define S(state) (1u << (state))
#define AFTER_INSTANTIATED (S(INITIALIZATION_MODE) | S(STEP_MODE) | S(STEP_FAILED) | S(TERMINATED) | S(ERROR_STATE))

static void vlog(Instance *c, fmi2Status status, const char *category, const char *fmt, va_list ap) {
    char msg[1024];
    vsnprintf(msg, sizeof msg, fmt, ap);
    if (c->cb.logger)
        c->cb.logger(c->cb.componentEnvironment, c->name ? c->name : c->model->identifier, status, category,
                     "%s", msg);
}

void slave_error(Instance *c, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(c, fmi2Error, "logStatusError", fmt, ap);
    va_end(ap);
}

void slave_info(Instance *c, const char *fmt, ...) {
    if (!c->logging) return;
    va_list ap;
    va_start(ap, fmt);
    vlog(c, fmi2OK, "logEvents", fmt, ap);
    va_end(ap);
}

static void slave_discard(Instance *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void slave_discard(Instance *c, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(c, fmi2Discard, "logStatusDiscard", fmt, ap);
    va_end(ap);
}

/* fmi2Error: the instance cannot go on (FMI 2.0: only getters, terminate, reset and free). */
static fmi2Status fail(Instance *c) {
    c->state = ERROR_STATE;
    return fmi2Error;
}

int slave_set_string(Instance *c, size_t vr, const char *value) {
    size_t n = strlen(value);
    char *copy = malloc(n + 1);
    if (!copy) {
        slave_error(c, "out of memory for String %s (%zu bytes)", c->model->strings[vr].name, n + 1);
        return 0;
    }
    memcpy(copy, value, n + 1);
    free(c->s[vr]);
    c->s[vr] = copy;
    return 1;
}

/* The call is allowed in this state; otherwise logged and the instance goes to the error state. */
static int allowed(Instance *c, const char *function, unsigned states) {
    if (IN(c->state, states)) return 1;
    slave_error(c, "%s is not allowed in state %s (FMI 2.0, section 4.2.4)", function, STATE_NAMES[c->state]);
    fail(c);
    return 0;
}

static int arrays_given(Instance *c, const char *function, size_t n, const void *vr, const void *value) {
    if (n == 0 || (vr && value)) return 1;
    slave_error(c, "%s with %zu values but a NULL array", function, n);
    fail(c);
    return 0;
}

/* FMI 2.0, section 4.2.4: which variables a host may set in which state. */
static int settable(const Instance *c, const Variable *v) {
    switch (c->state) {
    case INSTANTIATED:
        return v->variability != CONSTANT && (v->initial == EXACT || v->initial == APPROX);
    case INITIALIZATION_MODE:
        return v->variability != CONSTANT && (v->initial == EXACT || v->causality == INPUT);
    case STEP_MODE:
        return v->causality == INPUT || (v->causality == PARAMETER && v->variability == TUNABLE);
    default:
        return 0;
    }
}

static const char *WHAT_IS_SETTABLE[] = {
    "before initialisation a host may set variables with initial exact or approx",
    "in initialisation mode a host may set inputs and variables with initial exact",
    "between steps a host may set inputs and tunable parameters",
    "after fmi2Discard nothing may be set", "after fmi2Terminate nothing may be set",
    "after fmi2Error nothing may be set"};

/* The variable of this type and value reference that the host may set now, or NULL (logged). */
static const Variable *to_set(Instance *c, const char *function, const Variable *table, size_t n, const char *type,
                              fmi2ValueReference vr) {
    if (vr >= n) {
        slave_error(c, "%s: %s has no %s variable with value reference %u", function, c->model->identifier, type, vr);
        return NULL;
    }
    const Variable *v = &table[vr];
    if (!settable(c, v)) {
        slave_error(c, "%s: %s (causality %s, variability %s) cannot be set in state %s: %s", function, v->name,
                    CAUSALITY_NAMES[v->causality], VARIABILITY_NAMES[v->variability], STATE_NAMES[c->state],
                    WHAT_IS_SETTABLE[c->state]);
        return NULL;
    }
    return v;
}

/* Outputs are current before a get: in initialisation mode they follow the inputs set so far. */
static int ready_to_get(Instance *c, const char *function, size_t n, const void *vr, const void *value) {
    if (!allowed(c, function, AFTER_INSTANTIATED) || !arrays_given(c, function, n, vr, value)) return 0;
    if (c->state == INITIALIZATION_MODE && !c->model->initial_outputs(c)) {
        fail(c);
        return 0;
    }
    return 1;
}

static int has_vr(Instance *c, const char *function, size_t n, const char *type, fmi2ValueReference vr) {
    if (vr < n) return 1;
    slave_error(c, "%s: %s has no %s variable with value reference %u", function, c->model->identifier, type, vr);
    fail(c);
    return 0;
}

#define SETTABLE_STATES (S(INSTANTIATED) | S(INITIALIZATION_MODE) | S(STEP_MODE))

static void free_values(Instance *c) {
    if (c->s)
        for (size_t k = 0; k < c->model->n_string; k++) free(c->s[k]);
    free(c->r);
    free(c->i);
    free(c->b);
    free(c->s);
    c->r = NULL;
    c->i = c->b = NULL;
    c->s = NULL;
}

/* Values at their start values; 0 (logged) when out of memory. */
static int start_values(Instance *c) {
    const Model *m = c->model;
    free_values(c);
    c->r = calloc(m->n_real + 1, sizeof *c->r);
    c->i = calloc(m->n_integer + 1, sizeof *c->i);
    c->b = calloc(m->n_boolean + 1, sizeof *c->b);
    c->s = calloc(m->n_string + 1, sizeof *c->s);
    if (!c->r || !c->i || !c->b || !c->s) {
        slave_error(c, "out of memory for the variables of %s", m->identifier);
        return 0;
    }
    if (m->defaults) m->defaults(c);
    for (size_t k = 0; k < m->n_string; k++)
        if (!c->s[k] && !slave_set_string(c, k, "")) return 0;
    c->state = INSTANTIATED;
    c->start_time = c->time = 0.0;
    c->terminated = 0;
    c->last_step = fmi2OK;
    return 1;
}

/* ---- common functions ------------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    for (size_t k = 0; k < n; k++) {
        const char *cat = categories ? categories[k] : NULL;
        if (!cat || (strcmp(cat, "logEvents") && strcmp(cat, "logStatusDiscard") && strcmp(cat, "logStatusError"))) {
            slave_error(c, "fmi2SetDebugLogging: unknown log category '%s' (known: logEvents, logStatusDiscard, "
                        "logStatusError)", cat ? cat : "(null)");
            return fail(c);
        }
        if (!strcmp(cat, "logEvents")) c->logging = on != fmi2False;
    }
    if (n == 0) c->logging = on != fmi2False;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    (void)location;
    (void)visible;
    if (!cb) return NULL;
    Instance tmp = {.model = &MODEL, .cb = *cb, .name = NULL};
    if (!name || !*name) {
        slave_error(&tmp, "fmi2Instantiate: the instance name is empty");
        return NULL;
    }
    if (type != fmi2CoSimulation) {
        slave_error(&tmp, "fmi2Instantiate: %s is a co-simulation FMU only (fmi2CoSimulation)", MODEL.identifier);
        return NULL;
    }
    if (!guid || strcmp(guid, MODEL.guid) != 0) {
        slave_error(&tmp, "fmi2Instantiate: GUID %s does not match this binary's %s", guid ? guid : "(null)",
                    MODEL.guid);
        return NULL;
    }
    Instance *c = calloc(1, sizeof *c);
    char *copy = malloc(strlen(name) + 1);
    if (!c || !copy) {
        slave_error(&tmp, "fmi2Instantiate: out of memory");
        free(c);
        free(copy);
        return NULL;
    }
    *c = tmp;
    c->name = strcpy(copy, name);
    c->logging = logging != fmi2False;
    if (!start_values(c)) {
        free_values(c);
        free(c->name);
        free(c);
        return NULL;
    }
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    Instance *c = comp;
    if (!c) return;
    free_values(c);
    free(c->name);
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    Instance *c = comp;
    (void)tol_defined;
    (void)tol;
    if (!c) return fmi2Error;
    if (!allowed(c, "fmi2SetupExperiment", S(INSTANTIATED))) return fmi2Error;
    if (!isfinite(start) || (stop_defined && !(isfinite(stop) && stop >= start))) {
        slave_error(c, "fmi2SetupExperiment: start time %g s, stop time %g s: both must be finite, stop >= start",
                    start, stop);
        return fail(c);
    }
    c->start_time = c->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (!allowed(c, "fmi2EnterInitializationMode", S(INSTANTIATED))) return fmi2Error;
    c->state = INITIALIZATION_MODE;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (!allowed(c, "fmi2ExitInitializationMode", S(INITIALIZATION_MODE))) return fmi2Error;
    if ((c->model->check && !c->model->check(c)) || !c->model->initial_outputs(c)) return fail(c);
    c->state = STEP_MODE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (c->state == ERROR_STATE) return fmi2OK;
    if (!allowed(c, "fmi2Terminate", S(STEP_MODE) | S(STEP_FAILED))) return fmi2Error;
    c->state = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    return start_values(c) ? fmi2OK : fail(c);
}

/* ---- getters and setters ---------------------------------------------------------------- */
fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (!ready_to_get(c, "fmi2GetReal", n, vr, value)) return fmi2Error;
    for (size_t k = 0; k < n; k++) {
        if (!has_vr(c, "fmi2GetReal", c->model->n_real, "Real", vr[k])) return fmi2Error;
        value[k] = c->r[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (!ready_to_get(c, "fmi2GetInteger", n, vr, value)) return fmi2Error;
    for (size_t k = 0; k < n; k++) {
        if (!has_vr(c, "fmi2GetInteger", c->model->n_integer, "Integer or Enumeration", vr[k])) return fmi2Error;
        value[k] = c->i[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (!ready_to_get(c, "fmi2GetBoolean", n, vr, value)) return fmi2Error;
    for (size_t k = 0; k < n; k++) {
        if (!has_vr(c, "fmi2GetBoolean", c->model->n_boolean, "Boolean", vr[k])) return fmi2Error;
        value[k] = c->b[vr[k]] ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (!ready_to_get(c, "fmi2GetString", n, vr, value)) return fmi2Error;
    for (size_t k = 0; k < n; k++) {
        if (!has_vr(c, "fmi2GetString", c->model->n_string, "String", vr[k])) return fmi2Error;
        value[k] = c->s[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (!allowed(c, "fmi2SetReal", SETTABLE_STATES) || !arrays_given(c, "fmi2SetReal", n, vr, value))
        return fmi2Error;
    for (size_t k = 0; k < n; k++) {
        const Variable *v = to_set(c, "fmi2SetReal", c->model->reals, c->model->n_real, "Real", vr[k]);
        if (!v) return fail(c);
        if (!isfinite(value[k])) {
            slave_error(c, "fmi2SetReal: %s = %g is not a finite number", v->name, value[k]);
            return fail(c);
        }
        c->r[vr[k]] = value[k];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (!allowed(c, "fmi2SetInteger", SETTABLE_STATES) || !arrays_given(c, "fmi2SetInteger", n, vr, value))
        return fmi2Error;
    for (size_t k = 0; k < n; k++) {
        if (!to_set(c, "fmi2SetInteger", c->model->integers, c->model->n_integer, "Integer or Enumeration", vr[k]))
            return fail(c);
        c->i[vr[k]] = value[k];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (!allowed(c, "fmi2SetBoolean", SETTABLE_STATES) || !arrays_given(c, "fmi2SetBoolean", n, vr, value))
        return fmi2Error;
    for (size_t k = 0; k < n; k++) {
        if (!to_set(c, "fmi2SetBoolean", c->model->booleans, c->model->n_boolean, "Boolean", vr[k])) return fail(c);
        c->b[vr[k]] = value[k] != fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (!allowed(c, "fmi2SetString", SETTABLE_STATES) || !arrays_given(c, "fmi2SetString", n, vr, value))
        return fmi2Error;
    for (size_t k = 0; k < n; k++) {
        const Variable *v = to_set(c, "fmi2SetString", c->model->strings, c->model->n_string, "String", vr[k]);
        if (!v) return fail(c);
        if (!value[k]) {
            slave_error(c, "fmi2SetString: %s = NULL: give a string (\"\" for empty)", v->name);
            return fail(c);
        }
        if (!slave_set_string(c, vr[k], value[k])) return fail(c);
    }
    return fmi2OK;
}

/* ---- what these FMUs do not support ----------------------------------------------------- */
static fmi2Status unsupported(fmi2Component comp, const char *function, const char *flag) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    slave_error(c, "%s is not supported by %s (its modelDescription.xml: %s)", function, c->model->identifier, flag);
    return fail(c);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return unsupported(c, "fmi2GetFMUstate", "canGetAndSetFMUstate=\"false\"");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    return unsupported(c, "fmi2SetFMUstate", "canGetAndSetFMUstate=\"false\"");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return unsupported(c, "fmi2FreeFMUstate", "canGetAndSetFMUstate=\"false\"");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s;
    (void)n;
    return unsupported(c, "fmi2SerializedFMUstateSize", "canSerializeFMUstate=\"false\"");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s;
    (void)b;
    (void)n;
    return unsupported(c, "fmi2SerializeFMUstate", "canSerializeFMUstate=\"false\"");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)b;
    (void)n;
    (void)s;
    return unsupported(c, "fmi2DeSerializeFMUstate", "canSerializeFMUstate=\"false\"");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u;
    (void)nu;
    (void)z;
    (void)nz;
    (void)dv;
    (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative=\"false\"");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)n;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs=\"false\"");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)n;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder=\"0\"");
}
fmi2Status fmi2CancelStep(fmi2Component c) {
    return unsupported(c, "fmi2CancelStep", "canRunAsynchronuously=\"false\"");
}

/* ---- stepping and status ------------------------------------------------------------------ */
fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    Instance *c = comp;
    (void)no_prior;
    if (!c) return fmi2Error;
    if (c->state == STEP_FAILED && c->terminated) {
        slave_error(c, "fmi2DoStep at t = %.17g s: %s ended the simulation at t = %.17g s (fmi2Terminated)", t,
                    c->model->identifier, c->time);
        return fail(c);
    }
    if (!allowed(c, "fmi2DoStep", S(STEP_MODE))) return fmi2Error;
    if (!(isfinite(h) && h > 0)) {
        slave_error(c, "fmi2DoStep: communication step %g s: must be finite and > 0", h);
        return fail(c);
    }
    if (!(isfinite(t) && fabs(t - c->time) <= 1e-9 * fmax(1.0, fabs(c->time)))) {
        slave_error(c, "fmi2DoStep at t = %.17g s, but the FMU is at t = %.17g s (the end of its last step)", t,
                    c->time);
        return fail(c);
    }
    fmi2Status status = c->model->step(c, t, h);
    c->last_step = status;
    switch (status) {
    case fmi2OK:
    case fmi2Warning:
        c->time = t + h;
        return status;
    case fmi2Discard:
        c->state = STEP_FAILED;
        if (c->terminated)
            slave_discard(c, "terminated at t = %.17g s: the simulation ends here (fmi2Terminated)", c->time);
        return status;
    default:
        return fail(c);
    }
}

#define STATUS_STATES (S(STEP_MODE) | S(STEP_FAILED) | S(TERMINATED) | S(ERROR_STATE))

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind kind, fmi2Status *value) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (!allowed(c, "fmi2GetStatus", STATUS_STATES) || !arrays_given(c, "fmi2GetStatus", 1, &kind, value))
        return fmi2Error;
    if (kind == fmi2DoStepStatus) {
        *value = c->last_step;
        return fmi2OK;
    }
    slave_error(c, "fmi2GetStatus: status kind %d: only fmi2DoStepStatus (%s never returns fmi2Pending)", kind,
                c->model->identifier);
    return fail(c);
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind kind, fmi2Real *value) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (!allowed(c, "fmi2GetRealStatus", STATUS_STATES) || !arrays_given(c, "fmi2GetRealStatus", 1, &kind, value))
        return fmi2Error;
    if (kind == fmi2LastSuccessfulTime) {
        *value = c->time;
        return fmi2OK;
    }
    slave_error(c, "fmi2GetRealStatus: status kind %d: only fmi2LastSuccessfulTime", kind);
    return fail(c);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind kind, fmi2Integer *value) {
    Instance *c = comp;
    (void)value;
    if (!c) return fmi2Error;
    slave_error(c, "fmi2GetIntegerStatus: status kind %d: FMI 2.0 defines no Integer status", kind);
    return fail(c);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind kind, fmi2Boolean *value) {
    Instance *c = comp;
    if (!c) return fmi2Error;
    if (!allowed(c, "fmi2GetBooleanStatus", STATUS_STATES) ||
        !arrays_given(c, "fmi2GetBooleanStatus", 1, &kind, value))
        return fmi2Error;
    if (kind == fmi2Terminated) {
        *value = c->terminated ? fmi2True : fmi2False;
        return fmi2OK;
    }
    slave_error(c, "fmi2GetBooleanStatus: status kind %d: only fmi2Terminated", kind);
    return fail(c);
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind kind, fmi2String *value) {
    Instance *c = comp;
    (void)value;
    if (!c) return fmi2Error;
    slave_error(c, "fmi2GetStringStatus: status kind %d: only for fmi2PendingStatus, and %s never returns "
                "fmi2Pending", kind, c->model->identifier);
    return fail(c);
}
