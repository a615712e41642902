/* Carriage: an FMI 2.0 co-simulation FMU written in C, a plant the project does not ship.
 *
 * A DC motor with a current loop drives a carriage of mass m through a force constant Kf:
 *
 *     m dv/dt = Kf u - b v - F_c sign(v),   dx/dt = v,
 *
 * with Coulomb friction F_c that holds the carriage at rest while |Kf u| <= F_c (stiction) and
 * viscous friction b. Input u [A]; outputs y = x [m] (optionally quantised to `resolution`) and
 * the true speed v [m/s]. The input gain is GB = Kf / m [m/(A s^2)].
 *
 * Integration: semi-implicit (symplectic) Euler with `substeps` internal steps per communication
 * step; a step in which v would change sign ends at rest, and the next step decides whether the
 * drive breaks the carriage loose. Outputs are the state at the end of the step (no direct
 * feed-through). Parameters are checked at fmi2ExitInitializationMode; a bad one is logged by
 * name and the call returns fmi2Error.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define GUID "{5b1c6f0e-3d2a-4c8e-9a41-7f0c2e6d9b13}"

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef struct {
    void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))

/* value references: Real */
enum { VR_U, VR_Y, VR_V, VR_M, VR_KF, VR_FC, VR_B, VR_RES, N_REAL };
/* value references: Integer */
enum { VR_SUBSTEPS = 0, N_INT };

typedef struct {
    fmi2Real r[N_REAL];
    fmi2Integer substeps;
    fmi2Real x, v;                 /* state */
    fmi2Real time;
    int initialised;
    char name[128];
    fmi2CallbackFunctions cb;
} Carriage;

static void log_error(Carriage *c, const char *fmt, ...) {
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (c->cb.logger) c->cb.logger(c->cb.componentEnvironment, c->name, fmi2Error, "logStatusError", "%s", msg);
}

static void defaults(Carriage *c) {
    memset(c->r, 0, sizeof c->r);
    c->r[VR_M] = 2.0;        /* kg */
    c->r[VR_KF] = 20.0;      /* N/A */
    c->r[VR_FC] = 4.0;       /* N */
    c->r[VR_B] = 10.0;       /* N.s/m */
    c->r[VR_RES] = 0.0;      /* m, 0 = exact */
    c->substeps = 10;
    c->x = c->v = 0.0;
    c->time = 0.0;
    c->initialised = 0;
}

static void outputs(Carriage *c) {
    double res = c->r[VR_RES];
    c->r[VR_Y] = res > 0.0 ? res * floor(c->x / res + 0.5) : c->x;
    c->r[VR_V] = c->v;
}

static int check(Carriage *c) {
    const double m = c->r[VR_M], kf = c->r[VR_KF], fc = c->r[VR_FC], b = c->r[VR_B], res = c->r[VR_RES];
    if (!(isfinite(m) && m > 0)) { log_error(c, "m = %g kg is out of range: must be finite and > 0", m); return 0; }
    if (!(isfinite(kf) && kf > 0)) { log_error(c, "Kf = %g N/A is out of range: must be finite and > 0", kf); return 0; }
    if (!(isfinite(fc) && fc >= 0)) { log_error(c, "F_c = %g N is out of range: must be finite and >= 0", fc); return 0; }
    if (!(isfinite(b) && b >= 0)) { log_error(c, "b = %g N.s/m is out of range: must be finite and >= 0", b); return 0; }
    if (!(isfinite(res) && res >= 0)) { log_error(c, "resolution = %g m is out of range: must be finite and >= 0", res); return 0; }
    if (c->substeps < 1) { log_error(c, "substeps = %d is out of range: must be >= 1", c->substeps); return 0; }
    return 1;
}

static void integrate(Carriage *c, double h) {
    const double m = c->r[VR_M], fc = c->r[VR_FC], b = c->r[VR_B];
    const double drive = c->r[VR_KF] * c->r[VR_U];
    const double dt = h / c->substeps;
    for (int k = 0; k < c->substeps; k++) {
        double v = c->v, a;
        if (v == 0.0) {
            if (fabs(drive) <= fc) continue;                        /* stuck: static friction holds */
            a = (drive - copysign(fc, drive)) / m;                  /* breaks loose */
        } else {
            a = (drive - b * v - copysign(fc, v)) / m;
        }
        double v_new = v + a * dt;
        if (v != 0.0 && (v_new > 0.0) != (v > 0.0)) v_new = 0.0;   /* speed crosses zero: stops */
        c->v = v_new;
        c->x += v_new * dt;
    }
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat; return fmi2OK;
}

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                                     const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    (void)location; (void)visible; (void)logging;
    if (!cb) return NULL;
    Carriage tmp;
    memset(&tmp, 0, sizeof tmp);
    tmp.cb = *cb;
    snprintf(tmp.name, sizeof tmp.name, "%s", name ? name : "Carriage");
    if (type != fmi2CoSimulation) { log_error(&tmp, "Carriage is a co-simulation FMU only"); return NULL; }
    if (!guid || strcmp(guid, GUID) != 0) {
        log_error(&tmp, "GUID %s does not match this binary's %s", guid ? guid : "(null)", GUID);
        return NULL;
    }
    Carriage *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    *c = tmp;
    defaults(c);
    outputs(c);
    return c;
}

EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                                      fmi2Boolean stop_defined, fmi2Real stop) {
    (void)tol_defined; (void)tol; (void)stop_defined; (void)stop;
    ((Carriage *)c)->time = start;
    return fmi2OK;
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Carriage *p = c;
    if (!check(p)) return fmi2Error;
    p->x = p->v = 0.0;
    outputs(p);
    p->initialised = 1;
    return fmi2OK;
}

EXPORT fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    Carriage *p = c;
    fmi2CallbackFunctions cb = p->cb;
    char name[128];
    memcpy(name, p->name, sizeof name);
    defaults(p);
    p->cb = cb;
    memcpy(p->name, name, sizeof name);
    outputs(p);
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Carriage *p = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_REAL) { log_error(p, "no Real variable with value reference %u", vr[i]); return fmi2Error; }
        value[i] = p->r[vr[i]];
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Carriage *p = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_REAL || vr[i] == VR_Y || vr[i] == VR_V) {
            log_error(p, "value reference %u is not a settable Real (u or a parameter)", vr[i]);
            return fmi2Error;
        }
        if (p->initialised && vr[i] != VR_U) {
            log_error(p, "value reference %u is a fixed parameter: set it before initialisation", vr[i]);
            return fmi2Error;
        }
        p->r[vr[i]] = value[i];
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    Carriage *p = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_SUBSTEPS) { log_error(p, "no Integer variable with value reference %u", vr[i]); return fmi2Error; }
        value[i] = p->substeps;
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    Carriage *p = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_SUBSTEPS) { log_error(p, "no Integer variable with value reference %u", vr[i]); return fmi2Error; }
        if (p->initialised) { log_error(p, "substeps is a fixed parameter: set it before initialisation"); return fmi2Error; }
        p->substeps = value[i];
    }
    return fmi2OK;
}

static fmi2Status none(fmi2Component c, size_t n, const char *what) {
    if (n == 0) return fmi2OK;
    log_error(c, "Carriage has no %s variables", what);
    return fmi2Error;
}
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    (void)vr; (void)v; return none(c, n, "Boolean");
}
EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    (void)vr; (void)v; return none(c, n, "Boolean");
}
EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)vr; (void)v; return none(c, n, "String");
}
EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)vr; (void)v; return none(c, n, "String");
}

static fmi2Status unsupported(fmi2Component c, const char *what) {
    log_error(c, "%s is not supported by Carriage", what);
    return fmi2Error;
}
EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2GetFMUstate"); }
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; return unsupported(c, "fmi2SetFMUstate"); }
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2FreeFMUstate"); }
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s; (void)n; return unsupported(c, "fmi2SerializedFMUstateSize");
}
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s; (void)b; (void)n; return unsupported(c, "fmi2SerializeFMUstate");
}
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)s; (void)b; (void)n; return unsupported(c, "fmi2DeSerializeFMUstate");
}
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                               const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                               fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                              const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value; return unsupported(c, "fmi2SetRealInputDerivatives");
}
EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                               const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value; return unsupported(c, "fmi2GetRealOutputDerivatives");
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    Carriage *p = c;
    (void)no_prior;
    if (!p->initialised) { log_error(p, "fmi2DoStep before fmi2ExitInitializationMode"); return fmi2Error; }
    if (!(isfinite(h) && h > 0)) { log_error(p, "communication step %g s: must be finite and > 0", h); return fmi2Error; }
    if (!isfinite(p->r[VR_U])) { log_error(p, "input u = %g A is not finite", p->r[VR_U]); return fmi2Error; }
    integrate(p, h);
    outputs(p);
    p->time = t + h;
    return fmi2OK;
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    (void)s; (void)v; return unsupported(c, "fmi2GetStatus");
}
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    Carriage *p = c;
    if (s == fmi2LastSuccessfulTime) { *v = p->time; return fmi2OK; }
    return unsupported(c, "fmi2GetRealStatus of this kind");
}
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    (void)s; (void)v; return unsupported(c, "fmi2GetIntegerStatus");
}
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    (void)s; (void)v; return unsupported(c, "fmi2GetBooleanStatus");
}
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    (void)s; (void)v; return unsupported(c, "fmi2GetStringStatus");
}
