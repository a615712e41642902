/* FMI 3.0 co-simulation front of an FMU of this project.
 *
 * An FMI 3.0 build of a project FMU (cosim build --fmi 3, cosim/fmus/fmi3.py) carries the whole
 * FMI 2.0 build of the same model under resources/fmi2/ (its modelDescription.xml, its Python
 * code in resources/fmi2/resources/, the status shim and pythonfmu's export library in
 * resources/fmi2/binaries/linux64/). This library, binaries/x86_64-linux/<id>.so, implements
 * the FMI 3.0 API by calling that FMI 2.0 status shim: so every guarantee of the shim holds for
 * FMI 3.0 hosts too (a model exception is an error with its message, never a fatal; live
 * handles; the call-order state machine; which variable may be set in which state; FMU states
 * kept, checked and serialised with FmuShell's whole state; shared values served without Python).
 *
 * What the front does itself:
 *
 * - Instantiation: fmi3InstantiateCoSimulation loads resources/fmi2/binaries/linux64/<id>.so
 *   of the resources folder the host gives (RTLD_LOCAL: its fmi2 names stay inside this FMU;
 *   never found through this library's own file, which a host may share between FMUs with the
 *   same bytes, as cosim's FMU cache does with hard links), checks the instantiationToken against
 *   the FMI 3.0 modelDescription.xml beside the resources folder, refuses event mode (unless the
 *   FMU is a clocked build, below) and required intermediate variables (providesIntermediateUpdate
 *   is false) and calls fmi2Instantiate with the FMI 2.0 build's GUID and
 *   resources. earlyReturnAllowed is accepted: the FMU never returns early.
 *   fmi3InstantiateModelExchange and fmi3InstantiateScheduledExecution return NULL after a
 *   message.
 * - Live handles: the host's fmi3Instance is a number, new at every instantiation, looked up in
 *   the list of instances in use before every call and never dereferenced; NULL, freed and
 *   unknown instances get fmi3Error and a line on stderr (the library is linked with -z nodelete:
 *   unloaded and loaded again, it still gives new handles). As FMI 3.0 allows, calls on one
 *   instance are not guarded against each other: a host must not free an instance while
 *   another thread is in a call on it.
 * - Translation: fmi3EnterInitializationMode is fmi2SetupExperiment (its tolerance, start and
 *   stop time reach the model) and fmi2EnterInitializationMode; Float64 <-> Real, Int32 <->
 *   Integer, Boolean (C bool) <-> fmi2Boolean (int), String as it is (pythonfmu 0.7 has no
 *   Enumerations: Int64 is refused like the other types the FMU lacks); fmi3DoStep is
 *   fmi2DoStep and writes all four out-arguments (no event handling, no early return;
 *   terminateSimulation and lastSuccessfulTime from the shim's fmi2GetBooleanStatus and
 *   fmi2GetRealStatus after a discarded step); the FMU state functions are the shim's.
 * - Messages: the shim's messages reach the host's logMessage with the FMI 2.0 names of
 *   functions, types and states replaced by their FMI 3.0 names ("fmi2SetReal" reads
 *   "fmi3SetFloat64", "stepComplete" reads "stepMode").
 * - time, the independent variable that FMI 3.0 asks the model description to declare, is not
 *   served: fmi3GetFloat64 of its value reference is fmi3Error with a message.
 * - The sample clock (cosim build --fmi 3 --sample-clock). The same library runs a clocked build:
 *   the behaviour is switched on by what modelDescription.xml declares (a Clock element, its
 *   SamplePeriod annotation naming the FMI 2.0 parameter that is its interval, the variables whose
 *   clocks attribute names it), read at instantiation, so the FMU does what its description says
 *   and the two builds share one binary. For a clocked build the front keeps its own modes
 *   (instantiated, initialization, event, step, terminated) and times: eventModeUsed = false is
 *   refused (FMI 3.0 requires it for an FMU with clocks); fmi3ExitInitializationMode enters event
 *   mode and reads the interval Ts from the model; fmi3GetIntervalDecimal gives Ts (fmi3IntervalChanged
 *   in initialization mode, fmi3IntervalUnchanged after), fmi3GetShiftDecimal 0; fmi3SetClock
 *   activates the clock at t0 + k Ts only, once per event mode; the sample is taken by
 *   fmi3UpdateDiscreteStates, or by the first get of a clocked output while the clock is active, as
 *   one fmi2DoStep(t0 + k Ts, Ts) of the model with the inputs set in event mode; fmi3DoStep only
 *   advances the front's time and is refused when it would pass a tick that was not taken; clocked
 *   variables are set only while the clock is active (before its sample) or before initialisation
 *   ends. FMU states hold the front's bookkeeping with the shim's state, and serialise it first.
 * - Every other function of fmi3Functions.h answers fmi3Error with a message naming what the
 *   model description rules out (no Float32 variables, no clocks, no model exchange, ...);
 *   get and set calls of a type the FMU does not have with no value references answer fmi3OK.
 *   These refusals leave the instance's state as it was.
 *
 * Built by cosim/fmus/fmi3.py with the system C compiler against fmpy's copy of the FMI 3.0
 * headers; binaries/x86_64-linux only.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

/* --- the FMI 2.0 side (the shim's API, declared here as status_shim.c declares it) ---------- */
typedef void *fmi2Component;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef struct {
    void (*logger)(void *, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

typedef struct {
    fmi2Component (*Instantiate)(fmi2String, int, fmi2String, fmi2String, const fmi2CallbackFunctions *, fmi2Boolean,
                                 fmi2Boolean);
    void (*FreeInstance)(fmi2Component);
    fmi2Status (*SetDebugLogging)(fmi2Component, fmi2Boolean, size_t, const fmi2String[]);
    fmi2Status (*SetupExperiment)(fmi2Component, fmi2Boolean, double, double, fmi2Boolean, double);
    fmi2Status (*EnterInitializationMode)(fmi2Component);
    fmi2Status (*ExitInitializationMode)(fmi2Component);
    fmi2Status (*Terminate)(fmi2Component);
    fmi2Status (*Reset)(fmi2Component);
    fmi2Status (*GetReal)(fmi2Component, const fmi2ValueReference[], size_t, double[]);
    fmi2Status (*GetInteger)(fmi2Component, const fmi2ValueReference[], size_t, fmi2Integer[]);
    fmi2Status (*GetBoolean)(fmi2Component, const fmi2ValueReference[], size_t, fmi2Boolean[]);
    fmi2Status (*GetString)(fmi2Component, const fmi2ValueReference[], size_t, fmi2String[]);
    fmi2Status (*SetReal)(fmi2Component, const fmi2ValueReference[], size_t, const double[]);
    fmi2Status (*SetInteger)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Integer[]);
    fmi2Status (*SetBoolean)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Boolean[]);
    fmi2Status (*SetString)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2String[]);
    fmi2Status (*GetFMUstate)(fmi2Component, fmi2FMUstate *);
    fmi2Status (*SetFMUstate)(fmi2Component, fmi2FMUstate);
    fmi2Status (*FreeFMUstate)(fmi2Component, fmi2FMUstate *);
    fmi2Status (*SerializedFMUstateSize)(fmi2Component, fmi2FMUstate, size_t *);
    fmi2Status (*SerializeFMUstate)(fmi2Component, fmi2FMUstate, char[], size_t);
    fmi2Status (*DeSerializeFMUstate)(fmi2Component, const char[], size_t, fmi2FMUstate *);
    fmi2Status (*DoStep)(fmi2Component, double, double, fmi2Boolean);
    fmi2Status (*GetRealStatus)(fmi2Component, fmi2StatusKind, double *);
    fmi2Status (*GetBooleanStatus)(fmi2Component, fmi2StatusKind, fmi2Boolean *);
} Fmi2;

static const char *const FMI2_NAMES[] = {
    "fmi2Instantiate", "fmi2FreeInstance", "fmi2SetDebugLogging", "fmi2SetupExperiment",
    "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal",
    "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
    "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize",
    "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate", "fmi2DoStep", "fmi2GetRealStatus",
    "fmi2GetBooleanStatus",
};

/* FMI 2.0 words in the shim's messages and their FMI 3.0 names, longest first where one starts another. */
static const char *const RENAMED[][2] = {
    {"fmi2Instantiate", "fmi3InstantiateCoSimulation"},
    {"fmi2SetupExperiment", "fmi3EnterInitializationMode"},
    {"fmi2GetRealStatus", "fmi3DoStep"},         /* the front asks for them after a discarded step */
    {"fmi2GetBooleanStatus", "fmi3DoStep"},
    {"fmi2GetReal", "fmi3GetFloat64"},
    {"fmi2SetReal", "fmi3SetFloat64"},
    {"fmi2GetInteger", "fmi3GetInt32"},
    {"fmi2SetInteger", "fmi3SetInt32"},
    {"fmi2DeSerializeFMUstate", "fmi3DeserializeFMUState"},
    {"FMUstate", "FMUState"},
    {"fmi2", "fmi3"},
    {"fmuGUID", "instantiationToken"},
    {"stepComplete", "stepMode"},
    {"stepFailed", "stepMode after a discarded step"},
};

/* The modes of a clocked build's instance, which the front keeps itself (the shim has no event mode). */
enum { MODE_INSTANTIATED, MODE_INITIALIZATION, MODE_EVENT, MODE_STEP, MODE_TERMINATED };
static const char *const MODE_NAMES[] = {"instantiated", "initialization mode", "event mode", "step mode",
                                         "terminated"};

/* A clocked build's own bookkeeping: what an FMU state carries beside the shim's. */
typedef struct {
    int32_t mode;        /* MODE_* */
    int32_t active;      /* the sample clock is active (set in this event mode, not yet updated) */
    int32_t sampled;     /* the sample of the active tick was taken */
    int32_t ticked;      /* the clock was active in this event mode (a time-based clock ticks once in one) */
    double t0;           /* the start time [s] */
    double t;            /* the host's time: where the next fmi3DoStep starts [s] */
    double inner_t;      /* where the FMI 2.0 model's next step (one sample) starts [s] */
    double Ts;           /* the clock's interval [s], read at fmi3ExitInitializationMode */
    uint64_t k;          /* samples taken: the next tick is at t0 + k Ts */
} Book;

/* An FMU state of a clocked build: the shim's state and the front's bookkeeping. */
typedef struct State {
    fmi2FMUstate inner;
    Book book;
    struct State *next;
} State;

/* A clocked variable of the sample clock (from modelDescription.xml). */
typedef struct {
    fmi3ValueReference vr;
    int input;           /* 1 for an input, 0 for an output */
    char name[128];
} Clocked;

/* One instance: the host's callbacks, the FMI 2.0 instance inside, the loaded FMI 2.0 library. */
typedef struct Front {
    Fmi2 f;
    fmi2Component c2;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    fmi2CallbackFunctions callbacks;
    long time_vr;        /* the value reference of the independent variable time, -1 if unknown */
    fmi3Instance handle; /* what the host holds: never the same for two instantiations */
    char name[256];
    /* a clocked build (modelDescription.xml declares the sample Clock); all zero for a plain build */
    int clocked;
    fmi3ValueReference clock_vr, period_vr; /* the Clock, and the FMI 2.0 parameter that is its interval */
    char clock_name[128];
    Clocked *vars;       /* its clocked variables */
    size_t nvars;
    Book book;
    State *states;       /* the FMU states of this instance in use */
    struct Front *next;
} Front;

static Front *fronts = NULL;
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static uintptr_t handles_made = 0;   /* handles are numbers, never reused while the library is loaded */

#define EXPORT __attribute__((visibility("default")))

/* msg with every FMI 2.0 word of RENAMED replaced by its FMI 3.0 name, into out. */
static void rename_words(const char *msg, char *out, size_t cap) {
    size_t n = 0;
    while (*msg && n + 1 < cap) {
        size_t k, nk = sizeof RENAMED / sizeof RENAMED[0];
        for (k = 0; k < nk; k++) {
            size_t len = strlen(RENAMED[k][0]);
            if (strncmp(msg, RENAMED[k][0], len) == 0) {
                size_t add = strlen(RENAMED[k][1]);
                if (n + add + 1 >= cap) add = cap - n - 1;
                memcpy(out + n, RENAMED[k][1], add);
                n += add;
                msg += len;
                break;
            }
        }
        if (k == nk) out[n++] = *msg++;
    }
    out[n] = '\0';
}

/* The logger the FMI 2.0 shim calls: the message, in FMI 3.0 names, to the host's logMessage. */
static void fmi2_logger(void *env, fmi2String name, fmi2Status status, fmi2String category, fmi2String format, ...) {
    Front *fr = env;
    (void)name;
    if (!fr || !fr->log) return;
    char text[4096], renamed[6144];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format ? format : "", args);
    va_end(args);
    rename_words(text, renamed, sizeof renamed);
    fr->log(fr->env, status == fmi2Pending ? fmi3OK : (fmi3Status)status, category ? category : "logAll", renamed);
}

/* Log an error of the front itself to the host. */
static void say(Front *fr, const char *format, ...) __attribute__((format(printf, 2, 3)));
static void say(Front *fr, const char *format, ...) {
    char text[2048];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    if (fr && fr->log) fr->log(fr->env, fmi3Error, "logStatusError", text);
}

/* The record behind instance if it is in use, NULL otherwise. */
static Front *find(fmi3Instance instance) {
    Front *found = NULL;
    pthread_mutex_lock(&lock);
    for (Front *p = fronts; p; p = p->next)
        if (instance && p->handle == instance) found = p;
    pthread_mutex_unlock(&lock);
    return found;
}

/* The record behind instance if it is in use; NULL after a line on stderr otherwise. */
static Front *live(fmi3Instance instance, const char *call) {
    Front *found = find(instance);
    if (!found)
        fprintf(stderr, "%s: %s\n", call,
                instance ? "the instance is not one of this FMU's instances in use (freed, or never instantiated)"
                         : "the instance is NULL");
    return found;
}

#define FRONT(call)                                                                                            \
    Front *fr = live(instance, call);                                                                          \
    if (!fr) return fmi3Error

/* --- instantiation ---------------------------------------------------------------------------- */

/* The text of the file at path (to free), NULL if it cannot be read. */
static char *read_text(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    long size = fseek(f, 0, SEEK_END) == 0 ? ftell(f) : -1;
    char *text = size >= 0 && size < (64L << 20) && fseek(f, 0, SEEK_SET) == 0 ? malloc((size_t)size + 1) : NULL;
    size_t n = text ? fread(text, 1, (size_t)size, f) : 0;
    fclose(f);
    if (text) text[n] = '\0';
    return text;
}

/* The value of attribute attr of the first element named element in the XML file at path, into out;
 * 0 if there is none. */
static int xml_attribute(const char *path, const char *element, const char *attr, char *out, size_t cap) {
    char *head = read_text(path);
    if (!head) return 0;
    int found = 0;
    char pattern[128];
    snprintf(pattern, sizeof pattern, "<%s ", element);
    const char *start = strstr(head, pattern);
    const char *end = start ? strchr(start, '>') : NULL;
    snprintf(pattern, sizeof pattern, " %s=\"", attr);
    const char *at = start ? strstr(start, pattern) : NULL;
    if (at && end && at < end) {
        at += strlen(pattern);
        const char *quote = strchr(at, '"');
        if (quote && (size_t)(quote - at) < cap) {
            memcpy(out, at, (size_t)(quote - at));
            out[quote - at] = '\0';
            found = 1;
        }
    }
    free(head);
    return found;
}

/* The value of attribute attr in the tag [tag, end) into out; 0 if there is none. */
static int tag_attribute(const char *tag, const char *end, const char *attr, char *out, size_t cap) {
    char pattern[64];
    snprintf(pattern, sizeof pattern, " %s=\"", attr);
    size_t plen = strlen(pattern);
    for (const char *at = tag; at + plen < end; at++) {
        if (strncmp(at, pattern, plen) != 0) continue;
        at += plen;
        const char *quote = memchr(at, '"', (size_t)(end - at));
        if (!quote || (size_t)(quote - at) >= cap) return 0;
        memcpy(out, at, (size_t)(quote - at));
        out[quote - at] = '\0';
        return 1;
    }
    return 0;
}

/* The sample clock of a clocked build, from the FMI 3.0 modelDescription.xml at path: its Clock
 * element, the SamplePeriod annotation naming the FMI 2.0 parameter that is its interval, and every
 * variable whose clocks attribute names it. fr->clocked stays 0 when there is no Clock; 0 and why
 * when the description is not one this front can run. */
static int load_clock(Front *fr, const char *path, char *why, size_t cap) {
    char *text = read_text(path);
    if (!text) return 1;                               /* the token check said what it could */
    int ok = 1;
    char value[128];
    const char *clock = strstr(text, "<Clock ");
    const char *clock_end = clock ? strchr(clock, '>') : NULL;
    if (clock && clock_end) {
        const char *period = strstr(clock_end, "<SamplePeriod ");
        const char *period_end = period ? strchr(period, '>') : NULL;
        if (!tag_attribute(clock, clock_end, "valueReference", value, sizeof value)) {
            snprintf(why, cap, "%s: its Clock has no valueReference", path);
            ok = 0;
        } else {
            fr->clock_vr = (fmi3ValueReference)strtoul(value, NULL, 10);
            if (!tag_attribute(clock, clock_end, "name", fr->clock_name, sizeof fr->clock_name))
                snprintf(fr->clock_name, sizeof fr->clock_name, "the clock");
            if (!period_end || !tag_attribute(period, period_end, "valueReference", value, sizeof value)) {
                snprintf(why, cap, "%s: its Clock %s has no SamplePeriod annotation naming the parameter that is "
                         "its interval", path, fr->clock_name);
                ok = 0;
            } else {
                fr->period_vr = (fmi3ValueReference)strtoul(value, NULL, 10);
                fr->clocked = 1;
            }
        }
    }
    char clocks[32];
    snprintf(clocks, sizeof clocks, "%u", fr->clock_vr);
    for (const char *at = text; ok && fr->clocked && (at = strstr(at, " clocks=\"")) != NULL; at++) {
        const char *tag = at, *end = strchr(at, '>');
        while (tag > text && *tag != '<') tag--;
        if (!end || !tag_attribute(tag, end, "clocks", value, sizeof value) || strcmp(value, clocks) != 0) continue;
        Clocked *grown = realloc(fr->vars, (fr->nvars + 1) * sizeof *grown);
        if (!grown) { snprintf(why, cap, "out of memory"); ok = 0; break; }
        fr->vars = grown;
        Clocked *v = &fr->vars[fr->nvars++];
        memset(v, 0, sizeof *v);
        tag_attribute(tag, end, "valueReference", value, sizeof value);
        v->vr = (fmi3ValueReference)strtoul(value, NULL, 10);
        v->input = tag_attribute(tag, end, "causality", value, sizeof value) && strcmp(value, "input") == 0;
        if (!tag_attribute(tag, end, "name", v->name, sizeof v->name)) snprintf(v->name, sizeof v->name, "?");
    }
    free(text);
    return ok;
}

static int load_fmi2(Fmi2 *f, const char *path, char *why, size_t cap) {
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        const char *e = dlerror();
        snprintf(why, cap, "cannot load the FMU's FMI 2.0 library %s: %s", path, e ? e : "unknown error");
        return 0;
    }
    void **slots = (void **)f;
    for (size_t k = 0; k < sizeof FMI2_NAMES / sizeof FMI2_NAMES[0]; k++) {
        slots[k] = dlsym(lib, FMI2_NAMES[k]);
        if (!slots[k]) {
            snprintf(why, cap, "the FMU's FMI 2.0 library %s has no %s", path, FMI2_NAMES[k]);
            return 0;
        }
    }
    return 1;
}

static void refuse_instance(fmi3LogMessageCallback log, fmi3InstanceEnvironment env, const char *format, ...)
    __attribute__((format(printf, 3, 4)));
static void refuse_instance(fmi3LogMessageCallback log, fmi3InstanceEnvironment env, const char *format, ...) {
    char text[4096];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    if (log)
        log(env, fmi3Error, "logStatusError", text);
    else
        fprintf(stderr, "%s\n", text);
}

EXPORT const char *fmi3GetVersion(void) { return fmi3Version; }

EXPORT fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                                fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                                fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                                const fmi3ValueReference requiredIntermediateVariables[],
                                                size_t nRequiredIntermediateVariables,
                                                fmi3InstanceEnvironment instanceEnvironment,
                                                fmi3LogMessageCallback logMessage,
                                                fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)earlyReturnAllowed, (void)requiredIntermediateVariables, (void)intermediateUpdate;
    const char *call = "fmi3InstantiateCoSimulation";
    if (!instanceName || !instantiationToken) {
        refuse_instance(logMessage, instanceEnvironment, "%s: %s is NULL", call,
                        !instanceName ? "instanceName" : "instantiationToken");
        return NULL;
    }
    if (nRequiredIntermediateVariables) {
        refuse_instance(logMessage, instanceEnvironment, "%s: %zu required intermediate variables, but this FMU "
                        "gives none (modelDescription.xml: providesIntermediateUpdate is false)", call,
                        nRequiredIntermediateVariables);
        return NULL;
    }
    if (!resourcePath || !resourcePath[0]) {
        refuse_instance(logMessage, instanceEnvironment, "%s: resourcePath is %s: this FMU runs from its "
                        "resources folder (give the path of the unzipped FMU's resources/)", call,
                        resourcePath ? "empty" : "NULL");
        return NULL;
    }
    char resources[PATH_MAX + 32], path[PATH_MAX + 128], why[PATH_MAX + 512], id[256];
    snprintf(resources, sizeof resources, "%s", resourcePath);
    size_t len = strlen(resources);
    while (len > 1 && resources[len - 1] == '/') resources[--len] = '\0';
    char token[256];
    snprintf(path, sizeof path, "%s/../modelDescription.xml", resources);
    if (xml_attribute(path, "fmiModelDescription", "instantiationToken", token, sizeof token) &&
        strcmp(token, instantiationToken) != 0) {
        refuse_instance(logMessage, instanceEnvironment, "%s: instantiationToken %.200s is not the token of this "
                        "FMU, %s", call, instantiationToken, token);
        return NULL;
    }
    char time_vr[32] = "";
    xml_attribute(path, "Float64 name=\"time\"", "valueReference", time_vr, sizeof time_vr);
    char guid[256];
    snprintf(path, sizeof path, "%s/fmi2/modelDescription.xml", resources);
    if (!xml_attribute(path, "fmiModelDescription", "guid", guid, sizeof guid) ||
        !xml_attribute(path, "CoSimulation", "modelIdentifier", id, sizeof id)) {
        refuse_instance(logMessage, instanceEnvironment, "%s: %s does not exist or names no guid or "
                        "modelIdentifier: the resources folder '%.600s' is not this FMU's (is the FMU complete?)",
                        call, path, resources);
        return NULL;
    }
    Front *fr = calloc(1, sizeof *fr);
    if (!fr) {
        refuse_instance(logMessage, instanceEnvironment, "%s: out of memory", call);
        return NULL;
    }
    snprintf(path, sizeof path, "%s/../modelDescription.xml", resources);
    if (!load_clock(fr, path, why, sizeof why)) {
        refuse_instance(logMessage, instanceEnvironment, "%s: %s", call, why);
        free(fr->vars);
        free(fr);
        return NULL;
    }
    if (eventModeUsed && !fr->clocked) {
        refuse_instance(logMessage, instanceEnvironment, "%s: eventModeUsed is true, but this FMU has no event mode "
                        "(modelDescription.xml: hasEventMode is false)", call);
        free(fr->vars);
        free(fr);
        return NULL;
    }
    if (!eventModeUsed && fr->clocked) {
        refuse_instance(logMessage, instanceEnvironment, "%s: eventModeUsed is false, but this FMU has the clock %s "
                        "(its sample instants): FMI 3.0 (2.3.1, fmi3InstantiateCoSimulation) says \"For FMUs that "
                        "have clocks, eventModeUsed == fmi3True is required\"; instantiate with eventModeUsed = true "
                        "and tick the clock in event mode, or use the FMU's plain FMI 3.0 build (cosim build --fmi 3, "
                        "no clock)", call, fr->clock_name);
        free(fr->vars);
        free(fr);
        return NULL;
    }
    snprintf(path, sizeof path, "%s/fmi2/binaries/linux64/%s.so", resources, id);
    if (!load_fmi2(&fr->f, path, why, sizeof why)) {
        refuse_instance(logMessage, instanceEnvironment, "%s: %s", call, why);
        free(fr->vars);
        free(fr);
        return NULL;
    }
    fr->env = instanceEnvironment;
    fr->log = logMessage;
    fr->time_vr = time_vr[0] ? strtol(time_vr, NULL, 10) : -1;
    snprintf(fr->name, sizeof fr->name, "%s", instanceName);
    fr->callbacks.logger = fmi2_logger;
    fr->callbacks.allocateMemory = calloc;
    fr->callbacks.freeMemory = free;
    fr->callbacks.componentEnvironment = fr;
    snprintf(path, sizeof path, "%s/fmi2/resources", resources);
    fr->c2 = fr->f.Instantiate(instanceName, 1 /* fmi2CoSimulation */, guid, path, &fr->callbacks, visible,
                               loggingOn);
    if (!fr->c2) {
        free(fr->vars);
        free(fr);
        return NULL;                                   /* the shim said why */
    }
    pthread_mutex_lock(&lock);
    fr->handle = (fmi3Instance)(16 * ++handles_made);
    fr->next = fronts;
    fronts = fr;
    pthread_mutex_unlock(&lock);
    return fr->handle;
}

EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                 fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                                 fmi3InstanceEnvironment instanceEnvironment,
                                                 fmi3LogMessageCallback logMessage) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    refuse_instance(logMessage, instanceEnvironment, "fmi3InstantiateModelExchange: this FMU has only the "
                    "co-simulation interface (modelDescription.xml has no ModelExchange element)");
    return NULL;
}

EXPORT fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                                      fmi3String resourcePath, fmi3Boolean visible,
                                                      fmi3Boolean loggingOn,
                                                      fmi3InstanceEnvironment instanceEnvironment,
                                                      fmi3LogMessageCallback logMessage,
                                                      fmi3ClockUpdateCallback clockUpdate,
                                                      fmi3LockPreemptionCallback lockPreemption,
                                                      fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    refuse_instance(logMessage, instanceEnvironment, "fmi3InstantiateScheduledExecution: this FMU has only the "
                    "co-simulation interface (modelDescription.xml has no ScheduledExecution element)");
    return NULL;
}

EXPORT void fmi3FreeInstance(fmi3Instance instance) {
    if (!instance) return;                             /* nothing to free, as free(NULL) */
    Front *fr = NULL;
    pthread_mutex_lock(&lock);
    for (Front **p = &fronts; *p; p = &(*p)->next) {
        if ((*p)->handle == instance) {
            fr = *p;
            *p = fr->next;
            break;
        }
    }
    pthread_mutex_unlock(&lock);
    if (!fr) {
        live(instance, "fmi3FreeInstance");            /* says so on stderr */
        return;
    }
    fr->f.FreeInstance(fr->c2);
    for (State *st = fr->states, *next; st; st = next) {   /* the shim freed their inner states */
        next = st->next;
        free(st);
    }
    free(fr->vars);
    free(fr);
}

/* --- the sample clock of a clocked build ---------------------------------------------------------- */

/* The clocked variable vr, NULL if it is not one. */
static const Clocked *clocked_var(const Front *fr, fmi3ValueReference vr) {
    for (size_t k = 0; k < fr->nvars; k++)
        if (fr->vars[k].vr == vr) return &fr->vars[k];
    return NULL;
}

/* The time of the next tick, t0 + k Ts [s]. */
static double next_tick(const Front *fr) { return fr->book.t0 + (double)fr->book.k * fr->book.Ts; }

static double absolute(double x) { return x < 0 ? -x : x; }

/* One controller sample: the FMI 2.0 model stepped over one sample period from where it is, with the
 * inputs set in this event mode. The front keeps the host's time apart, so fmi3DoStep within a sample
 * period never enters the model. */
static fmi3Status take_sample(Front *fr, const char *call) {
    fmi2Status s = fr->f.DoStep(fr->c2, fr->book.inner_t, fr->book.Ts, 0);
    if (s <= fmi2Warning) {
        fr->book.inner_t = fr->book.inner_t + fr->book.Ts;   /* as the model adds it */
        fr->book.k++;
        fr->book.sampled = 1;
        return (fmi3Status)s;
    }
    fr->book.mode = MODE_TERMINATED;
    if (s == fmi2Discard)
        say(fr, "%s: the sample at t = %.17g s was not taken (the message before says why)", call, fr->book.t);
    return s == fmi2Fatal ? fmi3Fatal : fmi3Error;
}

/* Before a get: the sample of an active tick is taken at the first get of a clocked output. */
static fmi3Status before_get(Front *fr, const char *call, const fmi3ValueReference vr[], size_t nvr) {
    if (!fr->clocked || fr->book.mode != MODE_EVENT || !fr->book.active || fr->book.sampled) return fmi3OK;
    for (size_t k = 0; k < nvr; k++) {
        const Clocked *v = clocked_var(fr, vr[k]);
        if (v && !v->input) return take_sample(fr, call);
    }
    return fmi3OK;
}

/* A set of clocked variables: only while the clock is active and its sample not yet taken, or before
 * initialisation ends (FMI 3.0, 2.2.8: clocked variables "can acquire new values and can be queried
 * only when their Clock is active, except during Initialization Mode"). */
static int may_set(Front *fr, const char *call, const fmi3ValueReference vr[], size_t nvr) {
    if (!fr->clocked) return 1;
    const Book *b = &fr->book;
    if (b->mode == MODE_INSTANTIATED || b->mode == MODE_INITIALIZATION) return 1;
    for (size_t k = 0; k < nvr; k++) {
        const Clocked *v = clocked_var(fr, vr[k]);
        if (!v || (b->mode == MODE_EVENT && b->active && !b->sampled)) continue;
        if (b->mode == MODE_EVENT && b->active)
            say(fr, "%s: %s (value reference %u) is a clocked variable of %s, whose sample at t = %.17g s was "
                "already taken by a get of a clocked output: set the clocked inputs before getting the clocked "
                "outputs (one sample per tick)", call, v->name, v->vr, fr->clock_name, b->t);
        else
            say(fr, "%s: %s (value reference %u) is a clocked variable of %s: FMI 3.0 lets a clocked variable be "
                "set only while its clock is active (in event mode, after fmi3SetClock and before "
                "fmi3UpdateDiscreteStates) or in initialization mode, and the instance is in %s%s", call, v->name,
                v->vr, fr->clock_name, MODE_NAMES[b->mode], b->mode == MODE_EVENT ? " with the clock inactive" : "");
        return 0;
    }
    return 1;
}

/* fmi3Error and a message unless the instance is in mode. */
static int in_mode(Front *fr, const char *call, int mode, const char *allowed) {
    if (fr->book.mode == mode) return 1;
    say(fr, "%s is not allowed in %s (allowed %s)", call, MODE_NAMES[fr->book.mode], allowed);
    return 0;
}

/* --- the calls that map onto FMI 2.0 ------------------------------------------------------------ */

EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                                      const fmi3String categories[]) {
    FRONT("fmi3SetDebugLogging");
    return (fmi3Status)fr->f.SetDebugLogging(fr->c2, loggingOn, nCategories, categories);
}

EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                              fmi3Float64 tolerance, fmi3Float64 startTime,
                                              fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    FRONT("fmi3EnterInitializationMode");
    fmi2Status s = fr->f.SetupExperiment(fr->c2, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
    if (s > fmi2Warning) return (fmi3Status)s;
    fmi2Status t = fr->f.EnterInitializationMode(fr->c2);
    if (fr->clocked && t <= fmi2Warning) {
        memset(&fr->book, 0, sizeof fr->book);
        fr->book.mode = MODE_INITIALIZATION;
        fr->book.t0 = fr->book.t = fr->book.inner_t = startTime;
    }
    return (fmi3Status)(t > s ? t : s);
}

EXPORT fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    FRONT("fmi3ExitInitializationMode");
    fmi2Status s = fr->f.ExitInitializationMode(fr->c2);
    if (!fr->clocked) return (fmi3Status)s;
    if (s > fmi2Warning) {
        fr->book.mode = MODE_TERMINATED;
        return (fmi3Status)s;
    }
    double Ts = 0.0;
    if (fr->f.GetReal(fr->c2, &fr->period_vr, 1, &Ts) > fmi2Warning || !(Ts > 0.0 && Ts < 1e300)) {
        say(fr, "fmi3ExitInitializationMode: the interval of %s, the parameter of value reference %u, is %.17g s: "
            "give a finite sample period > 0", fr->clock_name, fr->period_vr, Ts);
        fr->book.mode = MODE_TERMINATED;
        return fmi3Error;
    }
    fr->book.Ts = Ts;
    fr->book.mode = MODE_EVENT;                        /* eventModeUsed: FMI 3.0 goes to event mode */
    return (fmi3Status)s;
}

EXPORT fmi3Status fmi3Terminate(fmi3Instance instance) {
    FRONT("fmi3Terminate");
    fmi2Status s = fr->f.Terminate(fr->c2);
    if (fr->clocked && s <= fmi2Warning) fr->book.mode = MODE_TERMINATED;
    return (fmi3Status)s;
}

EXPORT fmi3Status fmi3Reset(fmi3Instance instance) {
    FRONT("fmi3Reset");
    fmi2Status s = fr->f.Reset(fr->c2);
    if (fr->clocked && s <= fmi2Warning) memset(&fr->book, 0, sizeof fr->book);   /* instantiated */
    return (fmi3Status)s;
}

/* Scalar variables only: as many values as value references. */
static int scalars(Front *fr, const char *call, size_t nvr, const void *vr, const void *values, size_t nValues) {
    if (nvr && (!vr || !values)) {
        say(fr, "%s: %s is NULL for %zu value references", call, !vr ? "valueReferences" : "values", nvr);
        return 0;
    }
    if (nValues != nvr) {
        say(fr, "%s: %zu values for %zu value references: this FMU has scalar variables only (one value each)",
            call, nValues, nvr);
        return 0;
    }
    return 1;
}

EXPORT fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                 fmi3Float64 values[], size_t nValues) {
    FRONT("fmi3GetFloat64");
    if (!scalars(fr, "fmi3GetFloat64", nvr, vr, values, nValues)) return fmi3Error;
    fmi3Status sampled = before_get(fr, "fmi3GetFloat64", vr, nvr);
    if (sampled > fmi3Warning) return sampled;
    for (size_t k = 0; k < nvr; k++) {
        if ((long)vr[k] == fr->time_vr) {
            say(fr, "fmi3GetFloat64: value reference %u is time, the independent variable, which the FMU does "
                "not serve: the host knows it (the end of the last step)", vr[k]);
            return fmi3Error;
        }
    }
    return (fmi3Status)fr->f.GetReal(fr->c2, vr, nvr, values);
}

EXPORT fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                 const fmi3Float64 values[], size_t nValues) {
    FRONT("fmi3SetFloat64");
    if (!scalars(fr, "fmi3SetFloat64", nvr, vr, values, nValues)) return fmi3Error;
    if (!may_set(fr, "fmi3SetFloat64", vr, nvr)) return fmi3Error;
    return (fmi3Status)fr->f.SetReal(fr->c2, vr, nvr, values);
}

EXPORT fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                               size_t nValues) {
    FRONT("fmi3GetInt32");
    if (!scalars(fr, "fmi3GetInt32", nvr, vr, values, nValues)) return fmi3Error;
    fmi3Status sampled = before_get(fr, "fmi3GetInt32", vr, nvr);
    if (sampled > fmi3Warning) return sampled;
    return (fmi3Status)fr->f.GetInteger(fr->c2, vr, nvr, values);
}

EXPORT fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Int32 values[], size_t nValues) {
    FRONT("fmi3SetInt32");
    if (!scalars(fr, "fmi3SetInt32", nvr, vr, values, nValues)) return fmi3Error;
    if (!may_set(fr, "fmi3SetInt32", vr, nvr)) return fmi3Error;
    return (fmi3Status)fr->f.SetInteger(fr->c2, vr, nvr, values);
}

EXPORT fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                 fmi3Boolean values[], size_t nValues) {
    FRONT("fmi3GetBoolean");
    if (!scalars(fr, "fmi3GetBoolean", nvr, vr, values, nValues)) return fmi3Error;
    if (!nvr) return fmi3OK;
    fmi3Status sampled = before_get(fr, "fmi3GetBoolean", vr, nvr);
    if (sampled > fmi3Warning) return sampled;
    fmi2Boolean *v = calloc(nvr, sizeof *v);
    if (!v) return fmi3Error;
    fmi2Status s = fr->f.GetBoolean(fr->c2, vr, nvr, v);
    for (size_t k = 0; k < nvr && s <= fmi2Warning; k++) values[k] = v[k] != 0;
    free(v);
    return (fmi3Status)s;
}

EXPORT fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                 const fmi3Boolean values[], size_t nValues) {
    FRONT("fmi3SetBoolean");
    if (!scalars(fr, "fmi3SetBoolean", nvr, vr, values, nValues)) return fmi3Error;
    if (!may_set(fr, "fmi3SetBoolean", vr, nvr)) return fmi3Error;
    if (!nvr) return fmi3OK;
    fmi2Boolean *v = calloc(nvr, sizeof *v);
    if (!v) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) v[k] = values[k] ? 1 : 0;
    fmi2Status s = fr->f.SetBoolean(fr->c2, vr, nvr, v);
    free(v);
    return (fmi3Status)s;
}

EXPORT fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3String values[], size_t nValues) {
    FRONT("fmi3GetString");
    if (!scalars(fr, "fmi3GetString", nvr, vr, values, nValues)) return fmi3Error;
    fmi3Status sampled = before_get(fr, "fmi3GetString", vr, nvr);
    if (sampled > fmi3Warning) return sampled;
    return (fmi3Status)fr->f.GetString(fr->c2, vr, nvr, values);
}

EXPORT fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3String values[], size_t nValues) {
    FRONT("fmi3SetString");
    if (!scalars(fr, "fmi3SetString", nvr, vr, values, nValues)) return fmi3Error;
    if (!may_set(fr, "fmi3SetString", vr, nvr)) return fmi3Error;
    return (fmi3Status)fr->f.SetString(fr->c2, vr, nvr, values);
}

EXPORT fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                             fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                             fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                             fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    FRONT("fmi3DoStep");
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        say(fr, "fmi3DoStep: %s is NULL", !eventHandlingNeeded ? "eventHandlingNeeded"
            : !terminateSimulation ? "terminateSimulation" : !earlyReturn ? "earlyReturn" : "lastSuccessfulTime");
        return fmi3Error;
    }
    *eventHandlingNeeded = fmi3False;
    *earlyReturn = fmi3False;
    *terminateSimulation = fmi3False;
    *lastSuccessfulTime = currentCommunicationPoint;
    if (fr->clocked) {                                 /* the model moves at the clock's ticks only */
        Book *b = &fr->book;
        double t = currentCommunicationPoint, h = communicationStepSize;
        if (!in_mode(fr, "fmi3DoStep", MODE_STEP, "in step mode: after fmi3EnterStepMode")) return fmi3Error;
        if (!(h > 0.0 && h < 1e300)) {
            say(fr, "fmi3DoStep: communication step %.17g s must be finite and > 0", h);
            return fmi3Error;
        }
        if (!(absolute(t - b->t) <= 1e-9 * (absolute(b->t) > 1.0 ? absolute(b->t) : 1.0))) {
            say(fr, "fmi3DoStep at t = %.17g s, but the instance is at t = %.17g s: a step starts where the last one "
                "ended (fmi3SetFMUState moves it)", t, b->t);
            return fmi3Error;
        }
        double tick = next_tick(fr), eps = 1e-6 * (h < b->Ts ? h : b->Ts);
        if (tick < t + h - eps) {
            say(fr, "fmi3DoStep from t = %.17g s to %.17g s: %s ticks at t = %.17g s (t0 + k Ts, Ts = %.17g s) and "
                "did not tick there: the host skipped an event (at each tick: fmi3EnterEventMode, fmi3SetClock, "
                "set the inputs, fmi3UpdateDiscreteStates, fmi3EnterStepMode)", t, t + h, fr->clock_name, tick, b->Ts);
            return fmi3Error;
        }
        b->t = t + h;
        *lastSuccessfulTime = b->t;
        return fmi3OK;
    }
    fmi2Status s = fr->f.DoStep(fr->c2, currentCommunicationPoint, communicationStepSize,
                                noSetFMUStatePriorToCurrentPoint ? 1 : 0);
    if (s <= fmi2Warning) {
        *lastSuccessfulTime = currentCommunicationPoint + communicationStepSize;
    } else if (s == fmi2Discard) {
        fmi2Boolean ended = 0;
        double t = currentCommunicationPoint;
        if (fr->f.GetBooleanStatus(fr->c2, fmi2Terminated, &ended) <= fmi2Warning) *terminateSimulation = ended != 0;
        if (fr->f.GetRealStatus(fr->c2, fmi2LastSuccessfulTime, &t) <= fmi2Warning) *lastSuccessfulTime = t;
    }
    return s == fmi2Pending ? fmi3Error : (fmi3Status)s;
}

/* --- FMU states: the shim's (it keeps them, checks every pointer and restores the call-order state);
 * a clocked build's carry the front's bookkeeping too (State), serialised before the shim's bytes. */

static const char STATE_MAGIC[16] = "smnfmi3 clock 1";    /* the first bytes of a clocked build's state */
#define STATE_HEADER (sizeof STATE_MAGIC + 4 * sizeof(int32_t) + 4 * sizeof(double) + sizeof(uint64_t))

/* The record of a clocked build's FMU state, NULL after a message if it is not one of fr's. */
static State *own_state(Front *fr, const char *call, fmi3FMUState state) {
    for (State *st = fr->states; st; st = st->next)
        if ((void *)st == state) return st;
    say(fr, "%s: the FMU state is not one of this instance's FMU states in use (freed, or of another instance)",
        call);
    return NULL;
}

/* A new record for an inner state (NULL when out of memory), added to fr's. */
static State *new_state(Front *fr, fmi2FMUstate inner, const Book *book) {
    State *st = calloc(1, sizeof *st);
    if (!st) return NULL;
    st->inner = inner;
    st->book = *book;
    st->next = fr->states;
    fr->states = st;
    return st;
}

EXPORT fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    FRONT("fmi3GetFMUState");
    if (!fr->clocked) return (fmi3Status)fr->f.GetFMUstate(fr->c2, FMUState);
    if (!FMUState) {
        say(fr, "fmi3GetFMUState: FMUState is NULL");
        return fmi3Error;
    }
    State *st = *FMUState ? own_state(fr, "fmi3GetFMUState", *FMUState) : NULL;
    if (*FMUState && !st) return fmi3Error;
    fmi2FMUstate inner = st ? st->inner : NULL;          /* a state given is overwritten, as FMI 3.0 says */
    fmi2Status s = fr->f.GetFMUstate(fr->c2, &inner);
    if (s > fmi2Warning) return (fmi3Status)s;
    if (st) {
        st->inner = inner;
        st->book = fr->book;
    } else if (!(st = new_state(fr, inner, &fr->book))) {
        fr->f.FreeFMUstate(fr->c2, &inner);
        say(fr, "fmi3GetFMUState: out of memory");
        return fmi3Error;
    }
    *FMUState = st;
    return (fmi3Status)s;
}

EXPORT fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    FRONT("fmi3SetFMUState");
    if (!fr->clocked) return (fmi3Status)fr->f.SetFMUstate(fr->c2, FMUState);
    State *st = own_state(fr, "fmi3SetFMUState", FMUState);
    if (!st) return fmi3Error;
    fmi2Status s = fr->f.SetFMUstate(fr->c2, st->inner);
    if (s <= fmi2Warning) fr->book = st->book;
    return (fmi3Status)s;
}

EXPORT fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    FRONT("fmi3FreeFMUState");
    if (!FMUState || !*FMUState) return fmi3OK;       /* FMI 3.0: a NULL state is ignored */
    if (!fr->clocked) return (fmi3Status)fr->f.FreeFMUstate(fr->c2, FMUState);
    State *st = own_state(fr, "fmi3FreeFMUState", *FMUState);
    if (!st) return fmi3Error;
    fmi2Status s = fr->f.FreeFMUstate(fr->c2, &st->inner);
    if (s > fmi2Warning) return (fmi3Status)s;
    for (State **p = &fr->states; *p; p = &(*p)->next) {
        if (*p == st) {
            *p = st->next;
            break;
        }
    }
    free(st);
    *FMUState = NULL;
    return (fmi3Status)s;
}

EXPORT fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    FRONT("fmi3SerializedFMUStateSize");
    if (!fr->clocked) return (fmi3Status)fr->f.SerializedFMUstateSize(fr->c2, FMUState, size);
    State *st = own_state(fr, "fmi3SerializedFMUStateSize", FMUState);
    if (!st) return fmi3Error;
    if (!size) {
        say(fr, "fmi3SerializedFMUStateSize: size is NULL");
        return fmi3Error;
    }
    size_t n = 0;
    fmi2Status s = fr->f.SerializedFMUstateSize(fr->c2, st->inner, &n);
    if (s <= fmi2Warning) *size = STATE_HEADER + n;
    return (fmi3Status)s;
}

EXPORT fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                        size_t size) {
    FRONT("fmi3SerializeFMUState");
    if (!fr->clocked) return (fmi3Status)fr->f.SerializeFMUstate(fr->c2, FMUState, (char *)serializedState, size);
    State *st = own_state(fr, "fmi3SerializeFMUState", FMUState);
    if (!st) return fmi3Error;
    if (!serializedState || size < STATE_HEADER) {
        say(fr, "fmi3SerializeFMUState: %s (give the size fmi3SerializedFMUStateSize gives)",
            !serializedState ? "serializedState is NULL" : "the buffer is shorter than the state");
        return fmi3Error;
    }
    const Book *b = &st->book;
    int32_t flags[4] = {b->mode, b->active, b->sampled, b->ticked};
    double times[4] = {b->t0, b->t, b->inner_t, b->Ts};
    fmi3Byte *at = serializedState;
    memcpy(at, STATE_MAGIC, sizeof STATE_MAGIC);
    memcpy(at += sizeof STATE_MAGIC, flags, sizeof flags);
    memcpy(at += sizeof flags, times, sizeof times);
    memcpy(at += sizeof times, &b->k, sizeof b->k);
    return (fmi3Status)fr->f.SerializeFMUstate(fr->c2, st->inner, (char *)serializedState + STATE_HEADER,
                                               size - STATE_HEADER);
}

EXPORT fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                          fmi3FMUState *FMUState) {
    FRONT("fmi3DeserializeFMUState");
    if (!fr->clocked)
        return (fmi3Status)fr->f.DeSerializeFMUstate(fr->c2, (const char *)serializedState, size, FMUState);
    if (!serializedState || !FMUState || size < STATE_HEADER ||
        memcmp(serializedState, STATE_MAGIC, sizeof STATE_MAGIC) != 0) {
        say(fr, "fmi3DeserializeFMUState: %s", !serializedState || !FMUState ? "serializedState or FMUState is NULL"
            : "the bytes are not an FMU state of a clocked build (fmi3SerializeFMUState of this FMU writes them)");
        return fmi3Error;
    }
    Book b;
    int32_t flags[4];
    double times[4];
    const fmi3Byte *at = serializedState + sizeof STATE_MAGIC;
    memcpy(flags, at, sizeof flags);
    memcpy(times, at += sizeof flags, sizeof times);
    memcpy(&b.k, at += sizeof times, sizeof b.k);
    b.mode = flags[0], b.active = flags[1], b.sampled = flags[2], b.ticked = flags[3];
    b.t0 = times[0], b.t = times[1], b.inner_t = times[2], b.Ts = times[3];
    if (b.mode < MODE_INSTANTIATED || b.mode > MODE_TERMINATED || (unsigned)b.active > 1 || (unsigned)b.sampled > 1 ||
        (unsigned)b.ticked > 1 || !(absolute(b.t) < 1e300 && absolute(b.t0) < 1e300 && absolute(b.inner_t) < 1e300)
        || !(b.Ts >= 0.0 && b.Ts < 1e300)) {
        say(fr, "fmi3DeserializeFMUState: the bytes hold no valid clock bookkeeping (mode, flags, times)");
        return fmi3Error;
    }
    State *st = *FMUState ? own_state(fr, "fmi3DeserializeFMUState", *FMUState) : NULL;
    if (*FMUState && !st) return fmi3Error;
    fmi2FMUstate inner = st ? st->inner : NULL;
    fmi2Status s = fr->f.DeSerializeFMUstate(fr->c2, (const char *)serializedState + STATE_HEADER,
                                             size - STATE_HEADER, &inner);
    if (s > fmi2Warning) return (fmi3Status)s;
    if (st) {
        st->inner = inner;
        st->book = b;
    } else if (!(st = new_state(fr, inner, &b))) {
        fr->f.FreeFMUstate(fr->c2, &inner);
        say(fr, "fmi3DeserializeFMUState: out of memory");
        return fmi3Error;
    }
    *FMUState = st;
    return (fmi3Status)s;
}

/* --- what this FMU does not have ---------------------------------------------------------------- */

/* fmi3Error and a message: call needs what the model description rules out. */
#define REFUSE(call, why)                                                                                      \
    do {                                                                                                       \
        FRONT(call);                                                                                           \
        say(fr, "%s: %s", call, why);                                                                          \
        return fmi3Error;                                                                                      \
    } while (0)

/* Get or set of a type the FMU has no variable of: fmi3OK for no value references, else refused. */
#define NO_TYPE(NAME, TYPE, CONST)                                                                             \
    EXPORT fmi3Status fmi3##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,             \
                                 CONST TYPE values[], size_t nValues) {                                        \
        FRONT("fmi3" #NAME);                                                                                   \
        (void)values, (void)nValues;                                                                           \
        if (!nvr) return fmi3OK;                                                                               \
        say(fr, "fmi3" #NAME ": this FMU has no variable of that type (value reference %u; its variables are " \
            "Float64, Int32, Boolean and String)", vr ? vr[0] : 0u);                              \
        return fmi3Error;                                                                                      \
    }

NO_TYPE(GetFloat32, fmi3Float32, )
NO_TYPE(SetFloat32, fmi3Float32, const)
NO_TYPE(GetInt8, fmi3Int8, )
NO_TYPE(SetInt8, fmi3Int8, const)
NO_TYPE(GetUInt8, fmi3UInt8, )
NO_TYPE(SetUInt8, fmi3UInt8, const)
NO_TYPE(GetInt16, fmi3Int16, )
NO_TYPE(SetInt16, fmi3Int16, const)
NO_TYPE(GetUInt16, fmi3UInt16, )
NO_TYPE(SetUInt16, fmi3UInt16, const)
NO_TYPE(GetUInt32, fmi3UInt32, )
NO_TYPE(SetUInt32, fmi3UInt32, const)
NO_TYPE(GetInt64, fmi3Int64, )
NO_TYPE(SetInt64, fmi3Int64, const)
NO_TYPE(GetUInt64, fmi3UInt64, )
NO_TYPE(SetUInt64, fmi3UInt64, const)

static const char NO_BINARY[] = "this FMU has no Binary variables";
static const char NO_CLOCKS[] = "this FMU has no clocks (modelDescription.xml declares no Clock variables)";
static const char NO_EVENTS[] = "this FMU has no event mode (modelDescription.xml: hasEventMode is false)";
static const char NO_ME[] = "this FMU has only the co-simulation interface (no ModelExchange element)";
static const char NO_CONFIG[] = "this FMU has no structural parameters (no configuration mode)";

EXPORT fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t sizes[],
                                fmi3Binary values[], size_t nValues) {
    (void)vr, (void)sizes, (void)values, (void)nValues;
    if (!nvr) { FRONT("fmi3GetBinary"); return fmi3OK; }
    REFUSE("fmi3GetBinary", NO_BINARY);
}

EXPORT fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const size_t sizes[], const fmi3Binary values[], size_t nValues) {
    (void)vr, (void)sizes, (void)values, (void)nValues;
    if (!nvr) { FRONT("fmi3SetBinary"); return fmi3OK; }
    REFUSE("fmi3SetBinary", NO_BINARY);
}

/* The live record of a clocked build's instance; NULL otherwise (the caller's refusal says why). */
static Front *clocked_front(fmi3Instance instance) {
    Front *fr = find(instance);
    return fr && fr->clocked ? fr : NULL;
}

/* The value references are the sample clock's (and not NULL); fmi3Error and a message otherwise. */
static int clock_refs(Front *fr, const char *call, const fmi3ValueReference vr[], size_t nvr, const void *values) {
    if (nvr && (!vr || !values)) {
        say(fr, "%s: %s is NULL for %zu value references", call, !vr ? "valueReferences" : "values", nvr);
        return 0;
    }
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] != fr->clock_vr) {
            say(fr, "%s: value reference %u is not a clock (this FMU's clock is %s, value reference %u)", call, vr[k],
                fr->clock_name, fr->clock_vr);
            return 0;
        }
    }
    return 1;
}

EXPORT fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    Front *fr = clocked_front(instance);
    if (!fr) REFUSE("fmi3GetClock", NO_CLOCKS);
    if (!clock_refs(fr, "fmi3GetClock", vr, nvr, values)) return fmi3Error;
    if (!in_mode(fr, "fmi3GetClock", MODE_EVENT, "in event mode")) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) values[k] = fr->book.active ? fmi3ClockActive : fmi3ClockInactive;
    return fmi3OK;
}

EXPORT fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Clock values[]) {
    Front *fr = clocked_front(instance);
    if (!fr) REFUSE("fmi3SetClock", NO_CLOCKS);
    Book *b = &fr->book;
    if (!clock_refs(fr, "fmi3SetClock", vr, nvr, values)) return fmi3Error;
    if (!in_mode(fr, "fmi3SetClock", MODE_EVENT, "in event mode: after fmi3ExitInitializationMode or "
                 "fmi3EnterEventMode")) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        if (values[k] && !b->active) {
            double tick = next_tick(fr);
            if (b->ticked) {
                say(fr, "fmi3SetClock: %s already ticked in this event mode at t = %.17g s: a time-based clock "
                    "must not be active for more than one call of fmi3UpdateDiscreteStates per event mode (FMI 3.0, "
                    "State: Event Mode)", fr->clock_name, b->t);
                return fmi3Error;
            }
            if (!(absolute(b->t - tick) <= 1e-6 * b->Ts)) {
                say(fr, "fmi3SetClock: %s ticks at t0 + k Ts (Ts = %.17g s; its next tick is at t = %.17g s), but the "
                    "instance is at t = %.17g s", fr->clock_name, b->Ts, tick, b->t);
                return fmi3Error;
            }
            b->active = b->ticked = 1;
            b->sampled = 0;
        } else if (!values[k] && b->active) {
            if (b->sampled) {
                say(fr, "fmi3SetClock: the sample of %s at t = %.17g s was already taken by a get of a clocked "
                    "output; it cannot be taken back (deactivate the clock before getting its outputs)",
                    fr->clock_name, b->t);
                return fmi3Error;
            }
            b->active = b->ticked = 0;
        }
    }
    return fmi3OK;
}

EXPORT fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                                      size_t *nDependencies) {
    (void)valueReference, (void)nDependencies;
    REFUSE("fmi3GetNumberOfVariableDependencies", "this FMU declares its dependencies in modelDescription.xml "
           "(ModelStructure) only (providesPerElementDependencies is false)");
}

EXPORT fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                              size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                              size_t elementIndicesOfIndependents[],
                                              fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    REFUSE("fmi3GetVariableDependencies", "this FMU declares its dependencies in modelDescription.xml "
           "(ModelStructure) only (providesPerElementDependencies is false)");
}

#define NO_DERIVATIVE(NAME, FLAG)                                                                              \
    EXPORT fmi3Status fmi3##NAME(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, \
                                 const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],  \
                                 size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {               \
        (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed;                 \
        (void)sensitivity, (void)nSensitivity;                                                                 \
        REFUSE("fmi3" #NAME, "this FMU gives no derivatives (modelDescription.xml: " FLAG " is false)");       \
    }

NO_DERIVATIVE(GetDirectionalDerivative, "providesDirectionalDerivatives")
NO_DERIVATIVE(GetAdjointDerivative, "providesAdjointDerivatives")

EXPORT fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) { REFUSE("fmi3EnterConfigurationMode", NO_CONFIG); }
EXPORT fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) { REFUSE("fmi3ExitConfigurationMode", NO_CONFIG); }


/* The interval functions: the sample clock's interval is the parameter Ts, got (not set) in
 * initialization mode and event mode; its shift is 0 (the first tick is at the start time). */
static int interval_call(Front *fr, const char *call, const fmi3ValueReference vr[], size_t nvr, const void *out) {
    if (!clock_refs(fr, call, vr, nvr, out)) return 0;
    if (fr->book.mode == MODE_INITIALIZATION || fr->book.mode == MODE_EVENT) return 1;
    say(fr, "%s is not allowed in %s (allowed in initialization mode and event mode)", call, MODE_NAMES[fr->book.mode]);
    return 0;
}

EXPORT fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                         fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    Front *fr = clocked_front(instance);
    if (!fr) {
        (void)vr, (void)nvr, (void)intervals, (void)qualifiers;
        REFUSE("fmi3GetIntervalDecimal", NO_CLOCKS);
    }
    if (!interval_call(fr, "fmi3GetIntervalDecimal", vr, nvr, intervals)) return fmi3Error;
    if (nvr && !qualifiers) {
        say(fr, "fmi3GetIntervalDecimal: qualifiers is NULL for %zu value references", nvr);
        return fmi3Error;
    }
    double Ts = fr->book.Ts;
    if (fr->book.mode == MODE_INITIALIZATION) {        /* the parameter as set so far */
        fmi2Status s = fr->f.GetReal(fr->c2, &fr->period_vr, 1, &Ts);
        if (s > fmi2Warning) return (fmi3Status)s;
    }
    for (size_t k = 0; k < nvr; k++) {
        intervals[k] = Ts;
        /* FMI 3.0 2.2.8, a fixed clock without intervalDecimal: changed in initialization mode, unchanged after */
        qualifiers[k] = fr->book.mode == MODE_INITIALIZATION ? fmi3IntervalChanged : fmi3IntervalUnchanged;
    }
    return fmi3OK;
}

EXPORT fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                      fmi3Float64 shifts[]) {
    Front *fr = clocked_front(instance);
    if (!fr) {
        (void)vr, (void)nvr, (void)shifts;
        REFUSE("fmi3GetShiftDecimal", NO_CLOCKS);
    }
    if (!interval_call(fr, "fmi3GetShiftDecimal", vr, nvr, shifts)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) shifts[k] = 0.0;
    return fmi3OK;
}

/* An interval or shift function the sample clock does not have: why, for a clocked build. */
#define CLOCK_REFUSAL(call, why)                                                                             \
    do {                                                                                                     \
        Front *cf = clocked_front(instance);                                                                 \
        if (cf) {                                                                                            \
            say(cf, "%s: %s", call, why);                                                                    \
            return fmi3Error;                                                                                \
        }                                                                                                    \
        REFUSE(call, NO_CLOCKS);                                                                             \
    } while (0)

static const char NO_FRACTION[] = "the sample clock gives its interval and shift as decimals only "
                                  "(modelDescription.xml: supportsFraction is false)";
static const char NO_SET_INTERVAL[] = "the sample clock's interval is the FMU's sample period parameter (Ts) and its "
                                      "shift 0: set that parameter before fmi3ExitInitializationMode, and get the "
                                      "interval with fmi3GetIntervalDecimal (intervalVariability is fixed, no "
                                      "intervalDecimal)";

EXPORT fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                          fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                          fmi3IntervalQualifier qualifiers[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions, (void)qualifiers;
    CLOCK_REFUSAL("fmi3GetIntervalFraction", NO_FRACTION);
}

EXPORT fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                       fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    CLOCK_REFUSAL("fmi3GetShiftFraction", NO_FRACTION);
}

EXPORT fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                         const fmi3Float64 intervals[]) {
    (void)vr, (void)nvr, (void)intervals;
    CLOCK_REFUSAL("fmi3SetIntervalDecimal", NO_SET_INTERVAL);
}

EXPORT fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                          const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    CLOCK_REFUSAL("fmi3SetIntervalFraction", NO_SET_INTERVAL);
}

EXPORT fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                      const fmi3Float64 shifts[]) {
    (void)vr, (void)nvr, (void)shifts;
    CLOCK_REFUSAL("fmi3SetShiftDecimal", NO_SET_INTERVAL);
}

EXPORT fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                       const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    CLOCK_REFUSAL("fmi3SetShiftFraction", NO_SET_INTERVAL);
}

EXPORT fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    CLOCK_REFUSAL("fmi3EvaluateDiscreteStates", "the sample is taken by fmi3UpdateDiscreteStates (or the first get "
                  "of a clocked output) only (modelDescription.xml: providesEvaluateDiscreteStates is false)");
}

EXPORT fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                           fmi3Boolean *terminateSimulation,
                                           fmi3Boolean *nominalsOfContinuousStatesChanged,
                                           fmi3Boolean *valuesOfContinuousStatesChanged,
                                           fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    Front *fr = clocked_front(instance);
    if (!fr) REFUSE("fmi3UpdateDiscreteStates", NO_EVENTS);
    if (!discreteStatesNeedUpdate || !terminateSimulation || !nominalsOfContinuousStatesChanged ||
        !valuesOfContinuousStatesChanged || !nextEventTimeDefined || !nextEventTime) {
        say(fr, "fmi3UpdateDiscreteStates: an out-argument is NULL");
        return fmi3Error;
    }
    if (!in_mode(fr, "fmi3UpdateDiscreteStates", MODE_EVENT, "in event mode")) return fmi3Error;
    fmi3Status s = fmi3OK;
    if (fr->book.active && !fr->book.sampled) s = take_sample(fr, "fmi3UpdateDiscreteStates");
    if (s > fmi3Warning) return s;
    fr->book.active = 0;                               /* FMI 3.0: the update deactivates the clocks */
    *discreteStatesNeedUpdate = fmi3False;
    *terminateSimulation = fmi3False;
    *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = fmi3False;
    *nextEventTimeDefined = fmi3False;                 /* the ticks are the host's: t0 + k Ts */
    *nextEventTime = 0.0;
    return s;
}

EXPORT fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    Front *fr = clocked_front(instance);
    if (!fr) REFUSE("fmi3EnterEventMode", NO_EVENTS);
    if (!in_mode(fr, "fmi3EnterEventMode", MODE_STEP, "in step mode")) return fmi3Error;
    fr->book.mode = MODE_EVENT;
    fr->book.active = fr->book.sampled = fr->book.ticked = 0;
    return fmi3OK;
}

EXPORT fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    Front *fr = clocked_front(instance);
    if (!fr) REFUSE("fmi3EnterStepMode", NO_EVENTS);
    if (!in_mode(fr, "fmi3EnterStepMode", MODE_EVENT, "in event mode")) return fmi3Error;
    if (fr->book.active) {
        say(fr, "fmi3EnterStepMode: %s is active at t = %.17g s: call fmi3UpdateDiscreteStates first (it takes the "
            "sample and deactivates the clock)", fr->clock_name, fr->book.t);
        return fmi3Error;
    }
    fr->book.mode = MODE_STEP;
    return fmi3OK;
}
EXPORT fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { REFUSE("fmi3EnterContinuousTimeMode", NO_ME); }

EXPORT fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                              fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    REFUSE("fmi3CompletedIntegratorStep", NO_ME);
}

EXPORT fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    REFUSE("fmi3SetTime", NO_ME);
}

EXPORT fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    (void)x, (void)nx;
    REFUSE("fmi3SetContinuousStates", NO_ME);
}

#define NO_ME_ARRAY(NAME)                                                                                      \
    EXPORT fmi3Status fmi3##NAME(fmi3Instance instance, fmi3Float64 values[], size_t n) {                      \
        (void)values, (void)n;                                                                                 \
        REFUSE("fmi3" #NAME, NO_ME);                                                                           \
    }

NO_ME_ARRAY(GetContinuousStateDerivatives)
NO_ME_ARRAY(GetEventIndicators)
NO_ME_ARRAY(GetContinuousStates)
NO_ME_ARRAY(GetNominalsOfContinuousStates)

EXPORT fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n) {
    (void)n;
    REFUSE("fmi3GetNumberOfEventIndicators", NO_ME);
}

EXPORT fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n) {
    (void)n;
    REFUSE("fmi3GetNumberOfContinuousStates", NO_ME);
}

EXPORT fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                           const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr, (void)nvr, (void)orders, (void)values, (void)nValues;
    REFUSE("fmi3GetOutputDerivatives", "this FMU gives no output derivatives (modelDescription.xml: "
           "maxOutputDerivativeOrder is 0)");
}

EXPORT fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                             fmi3Float64 activationTime) {
    (void)clockReference, (void)activationTime;
    REFUSE("fmi3ActivateModelPartition", "this FMU has no scheduled execution interface");
}
