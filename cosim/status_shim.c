/* FMI 2.0 co-simulation shim in front of pythonfmu's export library.
 *
 * Forwards every call to the export library (pythonfmu-export.so beside this file); the
 * host's fmi2Component is the shim's record of the instance, which holds the export
 * library's. It adds what pythonfmu 0.7 lacks:
 *
 * 1. Statuses. pythonfmu cannot return an error from the value access, initialisation and
 *    FMU state calls: the FMUs log it (and never raise, which would be fmi2Fatal). The shim
 *    watches the statuses logged during such a call and returns fmi2Error if one was an
 *    error; fmi2DoStep keeps the export library's status (fmi2Discard when refused). Null
 *    pointer arguments are refused with fmi2Error and a message, and fmi2FreeInstance of a
 *    handle that is not (or no longer) an instance does nothing. fmi2Instantiate refuses
 *    model exchange, NULL arguments and a GUID that is not the one in modelDescription.xml.
 *
 * 2. Instance reuse. Every fmi2Instantiate of the export library keeps about 2 KB it never
 *    frees (it re-executes the FMU's entry module and keeps what it inspects; see
 *    cosim/pythonfmu_entry.py). So once an instance key (GUID, resource location, instance
 *    name, visible) has been instantiated before, fmi2FreeInstance parks its
 *    instance instead of freeing it, and the next fmi2Instantiate with that key takes it
 *    back after fmi2Reset, which makes a new Python instance: the host sees exactly a fresh
 *    instance, and a host that frees and re-instantiates FMUs in a loop keeps constant
 *    memory. A host that instantiates each key once (a new unzip folder per run) never
 *    gets an instance parked, so unloading the library loses nothing. At most MAX_PARKED
 *    instances are parked (the oldest is freed for real beyond that); one whose reset fails
 *    is freed for real.
 *
 * 3. One export library per process. The export library cannot be unloaded while Python
 *    objects it made live, so a host that unzips the FMU anew for every run (libcosim, for
 *    each execution; fmpy's simulate_fmu) would load and keep one more copy each time. The
 *    shim uses a loaded export library with the same GNU build ID when there is one, and
 *    loads the one beside it otherwise.
 *
 * 4. Errors logged whatever the debug logging. The export library drops every message,
 *    errors too, of an instance instantiated with loggingOn = fmi2False, and the shim
 *    could not see them. So the export library always logs, and the shim forwards to the
 *    host the warnings and errors, and the other messages only while debug logging is on
 *    (loggingOn, or fmi2SetDebugLogging, with its categories if it names any).
 *
 * Everything else is passed through unchanged. Built by cosim/build.py with the system C
 * compiler; binaries/linux64 only.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <elf.h>
#include <link.h>
#include <libgen.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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
#define fmi2True 1
#define fmi2False 0
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);
typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* One record per instance: the host's callbacks, ours, the worst status logged, and the
 * key under which a freed instance is parked for reuse. */
typedef struct Instance {
    fmi2CallbackFunctions host;
    fmi2CallbackFunctions mine;
    fmi2Component real;
    int worst;
    int reusable;        /* its key was instantiated before: park it when freed */
    int logging_on;      /* the host's debug logging: messages below fmi2Warning are forwarded */
    char **categories;   /* ... only in these categories, if the host named any */
    size_t n_categories;
    char *key;
    char name[256];      /* the instance name, for the shim's own messages */
    struct Instance *next;
} Instance;

#define MAX_PARKED 16
#define SEEN_KEYS 16

static Instance *instances = NULL;   /* in use by a host */
static Instance *parked = NULL;      /* freed by their host, newest first */
static char *seen[SEEN_KEYS];        /* keys of the last instantiations (a ring) */
static int seen_next = 0;
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static void *library = NULL;
static char load_error[PATH_MAX + 256] = "";

/* The GNU build ID in a block of ELF notes: its length, 0 if there is none. */
static size_t note_build_id(const unsigned char *notes, size_t size, unsigned char *id, size_t cap) {
    size_t at = 0;
    while (at + sizeof(Elf64_Nhdr) <= size) {
        Elf64_Nhdr nh;
        memcpy(&nh, notes + at, sizeof nh);
        size_t name_at = at + sizeof nh, desc_at = name_at + ((nh.n_namesz + 3u) & ~3u);
        size_t next = desc_at + ((nh.n_descsz + 3u) & ~3u);
        if (next > size) break;
        if (nh.n_type == NT_GNU_BUILD_ID && nh.n_namesz == 4 && memcmp(notes + name_at, "GNU", 4) == 0 &&
            nh.n_descsz <= cap) {
            memcpy(id, notes + desc_at, nh.n_descsz);
            return nh.n_descsz;
        }
        at = next;
    }
    return 0;
}

/* The GNU build ID of an ELF64 file, read from its PT_NOTE segments; 0 if none. */
static size_t file_build_id(const char *path, unsigned char *id, size_t cap) {
    FILE *f = fopen(path, "rb");
    if (!f) return 0;
    Elf64_Ehdr eh;
    size_t n = 0;
    if (fread(&eh, sizeof eh, 1, f) == 1 && memcmp(eh.e_ident, ELFMAG, SELFMAG) == 0 &&
        eh.e_ident[EI_CLASS] == ELFCLASS64 && eh.e_phentsize == sizeof(Elf64_Phdr)) {
        for (int i = 0; i < eh.e_phnum && !n; i++) {
            Elf64_Phdr ph;
            if (fseek(f, (long)(eh.e_phoff + (Elf64_Off)i * sizeof ph), SEEK_SET) || fread(&ph, sizeof ph, 1, f) != 1)
                break;
            if (ph.p_type != PT_NOTE || ph.p_filesz > 65536) continue;
            unsigned char *notes = malloc(ph.p_filesz);
            if (notes && !fseek(f, (long)ph.p_offset, SEEK_SET) && fread(notes, 1, ph.p_filesz, f) == ph.p_filesz)
                n = note_build_id(notes, ph.p_filesz, id, cap);
            free(notes);
        }
    }
    fclose(f);
    return n;
}

typedef struct {
    unsigned char id[64];
    size_t n;
    char path[PATH_MAX];
} Wanted;

static int find_loaded(struct dl_phdr_info *info, size_t size, void *data) {
    Wanted *w = data;
    (void)size;
    if (!info->dlpi_name || !info->dlpi_name[0]) return 0;
    for (int i = 0; i < info->dlpi_phnum; i++) {
        const ElfW(Phdr) *ph = &info->dlpi_phdr[i];
        unsigned char id[64];
        if (ph->p_type == PT_NOTE &&
            note_build_id((const unsigned char *)(info->dlpi_addr + ph->p_vaddr), ph->p_memsz, id, sizeof id) == w->n &&
            memcmp(id, w->id, w->n) == 0) {
            snprintf(w->path, sizeof w->path, "%s", info->dlpi_name);
            return 1;
        }
    }
    return 0;
}

/* The export library beside this file, or an identical one (same build ID) that the process
 * has loaded already from another FMU's folder: hosts that unzip every FMU anew (libcosim
 * does, for each execution) then load it once, and the export library, which cannot be
 * unloaded, does not pile up a copy per run. */
static void *load_export_library(const char *path) {
    Wanted w = {.n = 0};
    w.n = file_build_id(path, w.id, sizeof w.id);
    if (w.n && dl_iterate_phdr(find_loaded, &w)) {
        void *loaded = dlopen(w.path, RTLD_NOW | RTLD_NOLOAD);
        if (loaded) return loaded;
    }
    return dlopen(path, RTLD_NOW | RTLD_LOCAL);
}

static void *symbol(const char *name) {
    if (!library) {
        Dl_info info;
        char path[PATH_MAX];
        if (!dladdr((void *)symbol, &info) || !info.dli_fname) return NULL;
        strncpy(path, info.dli_fname, sizeof path - 1);
        path[sizeof path - 1] = '\0';
        char joined[PATH_MAX];
        snprintf(joined, sizeof joined, "%s/pythonfmu-export.so", dirname(path));
        library = load_export_library(joined);
        if (!library) {
            const char *why = dlerror();
            snprintf(load_error, sizeof load_error, "cannot load %s: %s", joined, why ? why : "unknown error");
            return NULL;
        }
    }
    return dlsym(library, name);
}

/* Remove and return the record inst, or the first with key, from a list (caller holds the lock). */
static Instance *unlink_from(Instance **list, const Instance *inst, const char *key) {
    for (Instance **p = list; *p; p = &(*p)->next) {
        if ((inst && *p == inst) || (key && (*p)->key && strcmp((*p)->key, key) == 0)) {
            Instance *found = *p;
            *p = found->next;
            found->next = NULL;
            return found;
        }
    }
    return NULL;
}

/* The file path of a file: URI (file:///p, file://localhost/p, file:/p; %XX decoded); 0 if not one. */
static int uri_path(const char *uri, char *path, size_t cap) {
    const char *p;
    if (strncmp(uri, "file://", 7) == 0) {
        p = strchr(uri + 7, '/');          /* skips an authority such as localhost */
        if (!p) return 0;
    } else if (strncmp(uri, "file:", 5) == 0) {
        p = uri + 5;
    } else {
        return 0;
    }
    size_t n = 0;
    for (; *p && n < cap - 1; p++) {
        unsigned int c;
        if (p[0] == '%' && p[1] && p[2] && sscanf(p + 1, "%2x", &c) == 1) {
            path[n++] = (char)c;
            p += 2;
        } else {
            path[n++] = *p;
        }
    }
    path[n] = '\0';
    return 1;
}

/* The guid attribute in the modelDescription.xml beside the resources folder into out; 0 if
 * that file cannot be read (the check is then left out). */
static int model_guid(const char *resources, char *out, size_t cap) {
    char path[PATH_MAX];
    if (!uri_path(resources, path, sizeof path - 32)) return 0;
    size_t len = strlen(path);
    while (len && path[len - 1] == '/') path[--len] = '\0';
    char *slash = strrchr(path, '/');
    if (!slash) return 0;
    strcpy(slash + 1, "modelDescription.xml");
    FILE *f = fopen(path, "rb");
    if (!f) return 0;
    char head[8192];
    size_t got = fread(head, 1, sizeof head - 1, f);
    fclose(f);
    head[got] = '\0';
    const char *root = strstr(head, "<fmiModelDescription");
    const char *g = root ? strstr(root, " guid=\"") : NULL;
    const char *end = g ? strchr(g + 7, '"') : NULL;
    if (!end || (size_t)(end - (g + 7)) >= cap) return 0;
    memcpy(out, g + 7, (size_t)(end - (g + 7)));
    out[end - (g + 7)] = '\0';
    return 1;
}

static char *make_key(fmi2String guid, fmi2String resources, fmi2String name, fmi2Boolean visible) {
    const char *g = guid ? guid : "", *r = resources ? resources : "", *n = name ? name : "";
    size_t size = strlen(g) + strlen(r) + strlen(n) + 8;
    char *key = malloc(size);
    if (key) snprintf(key, size, "%s\n%s\n%s\n%d", g, r, n, visible ? 1 : 0);
    return key;
}

/* True if key was instantiated recently; remembers it otherwise (caller holds the lock). */
static int seen_before(const char *key) {
    for (int i = 0; i < SEEN_KEYS; i++)
        if (seen[i] && strcmp(seen[i], key) == 0) return 1;
    free(seen[seen_next]);
    seen[seen_next] = strdup(key);
    seen_next = (seen_next + 1) % SEEN_KEYS;
    return 0;
}

/* Replace the debug logging categories of inst by a copy of cat[0..n); 0 if out of memory. */
static int set_categories(Instance *inst, size_t n, const fmi2String cat[]) {
    for (size_t i = 0; i < inst->n_categories; i++) free(inst->categories[i]);
    free(inst->categories);
    inst->categories = NULL;
    inst->n_categories = 0;
    if (!n) return 1;
    inst->categories = calloc(n, sizeof *inst->categories);
    if (!inst->categories) return 0;
    for (size_t i = 0; i < n; i++)
        if (cat[i] && (inst->categories[inst->n_categories] = strdup(cat[i]))) inst->n_categories++;
    return 1;
}

/* True if a message below fmi2Warning in this category goes to the host. */
static int debug_logged(const Instance *inst, fmi2String category) {
    if (!inst->logging_on) return 0;
    if (!inst->n_categories) return 1;
    for (size_t i = 0; i < inst->n_categories; i++)
        if (category && strcmp(inst->categories[i], category) == 0) return 1;
    return 0;
}

/* The export library passes each message, already formatted, as the format string with no
 * arguments; the FMUs write '%' as "%%" there. So the message is text with "%%" for '%':
 * nothing else in it is a conversion, and the host gets it as the argument of "%s". */
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    Instance *inst = (Instance *)env;
    char text[8192];
    size_t n = 0;
    for (const char *m = message ? message : ""; *m && n < sizeof text - 1; m++) {
        text[n++] = *m;
        if (m[0] == '%' && m[1] == '%') m++;
    }
    text[n] = '\0';
    if ((int)status > inst->worst) inst->worst = (int)status;
    if (inst->host.logger && (status >= fmi2Warning || debug_logged(inst, category)))
        inst->host.logger(inst->host.componentEnvironment, name, status, category, "%s", text);
}

#define REAL(ret, fn, params) typedef ret(*fn##_t) params; static fn##_t fn##_real(void) { \
    static fn##_t f = NULL; if (!f) f = (fn##_t)symbol(#fn); return f; }

REAL(const char *, fmi2GetTypesPlatform, (void))
REAL(const char *, fmi2GetVersion, (void))
REAL(fmi2Component, fmi2Instantiate, (fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                                      fmi2Boolean, fmi2Boolean))
REAL(void, fmi2FreeInstance, (fmi2Component))
REAL(fmi2Status, fmi2SetupExperiment, (fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real))
REAL(fmi2Status, fmi2EnterInitializationMode, (fmi2Component))
REAL(fmi2Status, fmi2ExitInitializationMode, (fmi2Component))
REAL(fmi2Status, fmi2Terminate, (fmi2Component))
REAL(fmi2Status, fmi2Reset, (fmi2Component))
REAL(fmi2Status, fmi2GetReal, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]))
REAL(fmi2Status, fmi2GetInteger, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Integer[]))
REAL(fmi2Status, fmi2GetBoolean, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Boolean[]))
REAL(fmi2Status, fmi2GetString, (fmi2Component, const fmi2ValueReference[], size_t, fmi2String[]))
REAL(fmi2Status, fmi2SetReal, (fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]))
REAL(fmi2Status, fmi2SetInteger, (fmi2Component, const fmi2ValueReference[], size_t, const fmi2Integer[]))
REAL(fmi2Status, fmi2SetBoolean, (fmi2Component, const fmi2ValueReference[], size_t, const fmi2Boolean[]))
REAL(fmi2Status, fmi2SetString, (fmi2Component, const fmi2ValueReference[], size_t, const fmi2String[]))
REAL(fmi2Status, fmi2GetFMUstate, (fmi2Component, fmi2FMUstate *))
REAL(fmi2Status, fmi2SetFMUstate, (fmi2Component, fmi2FMUstate))
REAL(fmi2Status, fmi2FreeFMUstate, (fmi2Component, fmi2FMUstate *))
REAL(fmi2Status, fmi2SerializedFMUstateSize, (fmi2Component, fmi2FMUstate, size_t *))
REAL(fmi2Status, fmi2SerializeFMUstate, (fmi2Component, fmi2FMUstate, fmi2Byte[], size_t))
REAL(fmi2Status, fmi2DeSerializeFMUstate, (fmi2Component, const fmi2Byte[], size_t, fmi2FMUstate *))
REAL(fmi2Status, fmi2GetDirectionalDerivative, (fmi2Component, const fmi2ValueReference[], size_t,
                                                const fmi2ValueReference[], size_t, const fmi2Real[], fmi2Real[]))
REAL(fmi2Status, fmi2SetRealInputDerivatives, (fmi2Component, const fmi2ValueReference[], size_t,
                                               const fmi2Integer[], const fmi2Real[]))
REAL(fmi2Status, fmi2GetRealOutputDerivatives, (fmi2Component, const fmi2ValueReference[], size_t,
                                                const fmi2Integer[], fmi2Real[]))
REAL(fmi2Status, fmi2DoStep, (fmi2Component, fmi2Real, fmi2Real, fmi2Boolean))
REAL(fmi2Status, fmi2CancelStep, (fmi2Component))
REAL(fmi2Status, fmi2GetStatus, (fmi2Component, const fmi2StatusKind, fmi2Status *))
REAL(fmi2Status, fmi2GetRealStatus, (fmi2Component, const fmi2StatusKind, fmi2Real *))
REAL(fmi2Status, fmi2GetIntegerStatus, (fmi2Component, const fmi2StatusKind, fmi2Integer *))
REAL(fmi2Status, fmi2GetBooleanStatus, (fmi2Component, const fmi2StatusKind, fmi2Boolean *))
REAL(fmi2Status, fmi2GetStringStatus, (fmi2Component, const fmi2StatusKind, fmi2String *))

#define EXPORT __attribute__((visibility("default")))
#define MISSING fmi2Error

EXPORT const char *fmi2GetTypesPlatform(void) { return fmi2GetTypesPlatform_real() ? fmi2GetTypesPlatform_real()() : "default"; }
EXPORT const char *fmi2GetVersion(void) { return fmi2GetVersion_real() ? fmi2GetVersion_real()() : "2.0"; }

static void free_for_real(Instance *inst) {
    if (fmi2FreeInstance_real()) fmi2FreeInstance_real()(inst->real);
    set_categories(inst, 0, NULL);
    free(inst->key);
    free(inst);
}

/* A parked instance for this key, reset to a fresh state for the new host; NULL if none. */
static Instance *reuse(const char *key, const fmi2CallbackFunctions *callbacks, fmi2Boolean loggingOn) {
    pthread_mutex_lock(&lock);
    Instance *inst = key ? unlink_from(&parked, NULL, key) : NULL;
    pthread_mutex_unlock(&lock);
    if (!inst) return NULL;
    inst->host = *callbacks;
    set_categories(inst, 0, NULL);
    inst->logging_on = loggingOn != fmi2False;
    inst->mine.allocateMemory = callbacks->allocateMemory;
    inst->mine.freeMemory = callbacks->freeMemory;
    inst->mine.stepFinished = callbacks->stepFinished;
    inst->worst = fmi2OK;
    fmi2Reset_t reset = fmi2Reset_real();
    if (!reset || reset(inst->real) > fmi2Warning) {
        free_for_real(inst);
        return NULL;
    }
    return inst;
}

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const fmi2CallbackFunctions *callbacks, fmi2Boolean visible,
                                     fmi2Boolean loggingOn) {
    fmi2Instantiate_t f = fmi2Instantiate_real();
    if (!callbacks) return NULL;
    if (!f) {
        if (callbacks->logger)
            callbacks->logger(callbacks->componentEnvironment, name, fmi2Error, "logStatusError", "%s",
                              load_error[0] ? load_error : "pythonfmu-export.so has no fmi2Instantiate");
        return NULL;
    }
    const char *wrong = type != fmi2CoSimulation ? "this FMU has only the co-simulation interface (fmuType 1)"
                        : !name ? "instanceName is NULL" : !guid ? "fmuGUID is NULL"
                        : !resources ? "fmuResourceLocation is NULL" : NULL;
    char guid_here[128], mismatch[400];
    if (!wrong && model_guid(resources, guid_here, sizeof guid_here) && strcmp(guid_here, guid) != 0) {
        snprintf(mismatch, sizeof mismatch, "fmuGUID %.100s is not the GUID of this FMU, %s", guid, guid_here);
        wrong = mismatch;
    }
    if (wrong) {
        if (callbacks->logger)
            callbacks->logger(callbacks->componentEnvironment, name ? name : "", fmi2Error, "logStatusError",
                              "fmi2Instantiate: %s", wrong);
        return NULL;
    }
    char *key = make_key(guid, resources, name, visible);
    Instance *inst = reuse(key, callbacks, loggingOn);
    if (inst) {
        free(key);
    } else {
        inst = calloc(1, sizeof *inst);
        if (!inst) {
            free(key);
            return NULL;
        }
        inst->key = key;
        snprintf(inst->name, sizeof inst->name, "%s", name ? name : "");
        inst->logging_on = loggingOn != fmi2False;
        inst->host = *callbacks;
        inst->mine = *callbacks;
        inst->mine.logger = logger;
        inst->mine.componentEnvironment = inst;
        inst->real = f(name, type, guid, resources, &inst->mine, visible, fmi2True);   /* see 4. above */
        if (!inst->real) {
            free(inst->key);
            free(inst);
            return NULL;
        }
    }
    pthread_mutex_lock(&lock);
    if (!inst->reusable && inst->key) inst->reusable = seen_before(inst->key);
    inst->next = instances;
    instances = inst;
    pthread_mutex_unlock(&lock);
    return inst;   /* the host's handle is our record; every call below finds the real one in it */
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Instance *evicted = NULL;
    pthread_mutex_lock(&lock);
    Instance *inst = unlink_from(&instances, c, NULL);   /* NULL: not ours, or freed already */
    int park = inst && inst->reusable;
    if (park) {
        memset(&inst->host, 0, sizeof inst->host);   /* nothing reaches the old host from here on */
        inst->next = parked;
        parked = inst;
        int n = 0;
        for (Instance **p = &parked; *p; p = &(*p)->next) {
            if (++n > MAX_PARKED) {   /* the oldest ones */
                evicted = *p;
                *p = NULL;
                break;
            }
        }
    }
    pthread_mutex_unlock(&lock);
    if (inst && !park) free_for_real(inst);
    while (evicted) {
        Instance *next = evicted->next;
        free_for_real(evicted);
        evicted = next;
    }
}

/* Log an error of the shim itself to the instance's host. */
static fmi2Status refuse(Instance *inst, const char *call, const char *what) {
    char text[512];
    snprintf(text, sizeof text, "%s: %s", call, what);
    if (inst && inst->host.logger)
        inst->host.logger(inst->host.componentEnvironment, inst->name, fmi2Error, "logStatusError", "%s", text);
    return fmi2Error;
}

/* One FMI call on the export library's instance. Null arguments the standard requires are
 * refused before the call. A checked call is one whose errors the export library cannot return
 * as a status (the value access, the initialisation and the FMU state calls): an error the FMU
 * logged during it makes it return fmi2Error. The others keep the export library's status. */
#define CALL(fn, params, args, nulls, checked) EXPORT fmi2Status fn params { \
    Instance *inst = (Instance *)c; \
    fn##_t f = fn##_real(); \
    if (!inst) return fmi2Error; \
    if (!f) return MISSING; \
    if (nulls) return refuse(inst, #fn, "a required pointer argument is NULL"); \
    inst->worst = fmi2OK; \
    fmi2Status status = f args; \
    return (checked) && status < fmi2Error && inst->worst >= fmi2Error ? fmi2Error : status; }
#define CHECKED(fn, params, args, nulls) CALL(fn, params, args, nulls, 1)
#define FORWARD(fn, params, args, nulls) CALL(fn, params, args, nulls, 0)

/* Debug logging is the shim's filter (4. above): the export library always logs. */
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    Instance *inst = (Instance *)c;
    if (!inst) return fmi2Error;
    if (n && !cat) return refuse(inst, "fmi2SetDebugLogging", "a required pointer argument is NULL");
    inst->logging_on = on != fmi2False;
    return set_categories(inst, n, cat) ? fmi2OK : refuse(inst, "fmi2SetDebugLogging", "out of memory");
}

#define R inst->real
CHECKED(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                              fmi2Real t1), (R, td, tol, t0, sd, t1), 0)
CHECKED(fmi2EnterInitializationMode, (fmi2Component c), (R), 0)
CHECKED(fmi2ExitInitializationMode, (fmi2Component c), (R), 0)
CHECKED(fmi2Terminate, (fmi2Component c), (R), 0)
CHECKED(fmi2Reset, (fmi2Component c), (R), 0)
CHECKED(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (R, vr, n, v),
        n && (!vr || !v))
CHECKED(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (R, vr, n, v),
        n && (!vr || !v))
CHECKED(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (R, vr, n, v),
        n && (!vr || !v))
CHECKED(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (R, vr, n, v),
        n && (!vr || !v))
CHECKED(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (R, vr, n, v),
        n && (!vr || !v))
CHECKED(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
        (R, vr, n, v), n && (!vr || !v))
CHECKED(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
        (R, vr, n, v), n && (!vr || !v))
CHECKED(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
        (R, vr, n, v), n && (!vr || !v))
CHECKED(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (R, s), !s)
CHECKED(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (R, s), !s)
FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (R, s), !s)
CHECKED(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *n), (R, s, n), !s || !n)
CHECKED(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n), (R, s, b, n),
        !s || (n && !b))
CHECKED(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s), (R, b, n, s),
        !s || (n && !b))
FORWARD(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                       const fmi2ValueReference z[], size_t nz, const fmi2Real dz[], fmi2Real dv[]),
        (R, u, nu, z, nz, dz, dv), 0)
FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer order[], const fmi2Real v[]), (R, vr, n, order, v), 0)
FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], fmi2Real v[]), (R, vr, n, order, v), 0)
FORWARD(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior), (R, t, h, noSetPrior), 0)
FORWARD(fmi2CancelStep, (fmi2Component c), (R), 0)
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (R, k, v), !v)
FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (R, k, v), !v)
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (R, k, v), !v)
FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (R, k, v), !v)
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (R, k, v), !v)
