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
 *   the FMI 3.0 modelDescription.xml beside the resources folder, refuses event mode and
 *   required intermediate variables (the FMU declares neither hasEventMode nor
 *   providesIntermediateUpdate) and calls fmi2Instantiate with the FMI 2.0 build's GUID and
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

/* The record behind instance if it is in use; NULL after a line on stderr otherwise. */
static Front *live(fmi3Instance instance, const char *call) {
    Front *found = NULL;
    pthread_mutex_lock(&lock);
    for (Front *p = fronts; p; p = p->next)
        if (instance && p->handle == instance) found = p;
    pthread_mutex_unlock(&lock);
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

/* The value of attribute attr of the first element named element in the XML file at path, into out;
 * 0 if there is none. */
static int xml_attribute(const char *path, const char *element, const char *attr, char *out, size_t cap) {
    FILE *f = fopen(path, "rb");
    if (!f) return 0;
    long size = fseek(f, 0, SEEK_END) == 0 ? ftell(f) : -1;
    char *head = size >= 0 && size < (64L << 20) && fseek(f, 0, SEEK_SET) == 0 ? malloc((size_t)size + 1) : NULL;
    size_t n = head ? fread(head, 1, (size_t)size, f) : 0;
    fclose(f);
    if (!head) return 0;
    head[n] = '\0';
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
    if (eventModeUsed) {
        refuse_instance(logMessage, instanceEnvironment, "%s: eventModeUsed is true, but this FMU has no event mode "
                        "(modelDescription.xml: hasEventMode is false)", call);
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
    snprintf(path, sizeof path, "%s/fmi2/binaries/linux64/%s.so", resources, id);
    if (!load_fmi2(&fr->f, path, why, sizeof why)) {
        refuse_instance(logMessage, instanceEnvironment, "%s: %s", call, why);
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
    free(fr);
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
    return (fmi3Status)(t > s ? t : s);
}

EXPORT fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    FRONT("fmi3ExitInitializationMode");
    return (fmi3Status)fr->f.ExitInitializationMode(fr->c2);
}

EXPORT fmi3Status fmi3Terminate(fmi3Instance instance) {
    FRONT("fmi3Terminate");
    return (fmi3Status)fr->f.Terminate(fr->c2);
}

EXPORT fmi3Status fmi3Reset(fmi3Instance instance) {
    FRONT("fmi3Reset");
    return (fmi3Status)fr->f.Reset(fr->c2);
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
    return (fmi3Status)fr->f.SetReal(fr->c2, vr, nvr, values);
}

EXPORT fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                               size_t nValues) {
    FRONT("fmi3GetInt32");
    if (!scalars(fr, "fmi3GetInt32", nvr, vr, values, nValues)) return fmi3Error;
    return (fmi3Status)fr->f.GetInteger(fr->c2, vr, nvr, values);
}

EXPORT fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Int32 values[], size_t nValues) {
    FRONT("fmi3SetInt32");
    if (!scalars(fr, "fmi3SetInt32", nvr, vr, values, nValues)) return fmi3Error;
    return (fmi3Status)fr->f.SetInteger(fr->c2, vr, nvr, values);
}

EXPORT fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                 fmi3Boolean values[], size_t nValues) {
    FRONT("fmi3GetBoolean");
    if (!scalars(fr, "fmi3GetBoolean", nvr, vr, values, nValues)) return fmi3Error;
    if (!nvr) return fmi3OK;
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
    return (fmi3Status)fr->f.GetString(fr->c2, vr, nvr, values);
}

EXPORT fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3String values[], size_t nValues) {
    FRONT("fmi3SetString");
    if (!scalars(fr, "fmi3SetString", nvr, vr, values, nValues)) return fmi3Error;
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
    fmi2Status s = fr->f.DoStep(fr->c2, currentCommunicationPoint, communicationStepSize,
                                !noSetFMUStatePriorToCurrentPoint);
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

/* --- FMU states: the shim's (it keeps them, checks every pointer and restores the call-order state) */

EXPORT fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    FRONT("fmi3GetFMUState");
    return (fmi3Status)fr->f.GetFMUstate(fr->c2, FMUState);
}

EXPORT fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    FRONT("fmi3SetFMUState");
    return (fmi3Status)fr->f.SetFMUstate(fr->c2, FMUState);
}

EXPORT fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    FRONT("fmi3FreeFMUState");
    if (!FMUState || !*FMUState) return fmi3OK;       /* FMI 3.0: a NULL state is ignored */
    return (fmi3Status)fr->f.FreeFMUstate(fr->c2, FMUState);
}

EXPORT fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    FRONT("fmi3SerializedFMUStateSize");
    return (fmi3Status)fr->f.SerializedFMUstateSize(fr->c2, FMUState, size);
}

EXPORT fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                        size_t size) {
    FRONT("fmi3SerializeFMUState");
    return (fmi3Status)fr->f.SerializeFMUstate(fr->c2, FMUState, (char *)serializedState, size);
}

EXPORT fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                          fmi3FMUState *FMUState) {
    FRONT("fmi3DeserializeFMUState");
    return (fmi3Status)fr->f.DeSerializeFMUstate(fr->c2, (const char *)serializedState, size, FMUState);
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

EXPORT fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    (void)vr, (void)nvr, (void)values;
    REFUSE("fmi3GetClock", NO_CLOCKS);
}

EXPORT fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Clock values[]) {
    (void)vr, (void)nvr, (void)values;
    REFUSE("fmi3SetClock", NO_CLOCKS);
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

EXPORT fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                         fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr, (void)nvr, (void)intervals, (void)qualifiers;
    REFUSE("fmi3GetIntervalDecimal", NO_CLOCKS);
}

EXPORT fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                          fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                          fmi3IntervalQualifier qualifiers[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions, (void)qualifiers;
    REFUSE("fmi3GetIntervalFraction", NO_CLOCKS);
}

EXPORT fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                      fmi3Float64 shifts[]) {
    (void)vr, (void)nvr, (void)shifts;
    REFUSE("fmi3GetShiftDecimal", NO_CLOCKS);
}

EXPORT fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                       fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    REFUSE("fmi3GetShiftFraction", NO_CLOCKS);
}

EXPORT fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                         const fmi3Float64 intervals[]) {
    (void)vr, (void)nvr, (void)intervals;
    REFUSE("fmi3SetIntervalDecimal", NO_CLOCKS);
}

EXPORT fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                          const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    REFUSE("fmi3SetIntervalFraction", NO_CLOCKS);
}

EXPORT fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                      const fmi3Float64 shifts[]) {
    (void)vr, (void)nvr, (void)shifts;
    REFUSE("fmi3SetShiftDecimal", NO_CLOCKS);
}

EXPORT fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                       const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    REFUSE("fmi3SetShiftFraction", NO_CLOCKS);
}

EXPORT fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { REFUSE("fmi3EvaluateDiscreteStates", NO_EVENTS); }

EXPORT fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                           fmi3Boolean *terminateSimulation,
                                           fmi3Boolean *nominalsOfContinuousStatesChanged,
                                           fmi3Boolean *valuesOfContinuousStatesChanged,
                                           fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate, (void)terminateSimulation, (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged, (void)nextEventTimeDefined, (void)nextEventTime;
    REFUSE("fmi3UpdateDiscreteStates", NO_EVENTS);
}

EXPORT fmi3Status fmi3EnterEventMode(fmi3Instance instance) { REFUSE("fmi3EnterEventMode", NO_EVENTS); }
EXPORT fmi3Status fmi3EnterStepMode(fmi3Instance instance) { REFUSE("fmi3EnterStepMode", NO_EVENTS); }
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
