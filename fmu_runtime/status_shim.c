/* FMI 2.0 co-simulation shim in front of pythonfmu's export library.
 *
 * Forwards every call to the export library (pythonfmu-export.so beside this file); the
 * host's fmi2Component is the shim's record of the instance, which holds the export
 * library's. It adds what pythonfmu 0.7 lacks:
 *
 * 1. Statuses. pythonfmu cannot return an error from the value access, initialisation and
 *    FMU state calls: the FMUs log it (and never raise, which would be fmi2Fatal). The shim
 *    watches the statuses logged during such a call and returns fmi2Error if one was an
 *    error. fmi2DoStep keeps the export library's status (fmi2Discard when the FMU refused the step,
 *    logging why with status discard), but a discarded step that logged an error is fmi2Error: an
 *    exception in the model's code (FmuShell logs it with status error and returns False). Null
 *    pointer arguments are refused with fmi2Error and a message. fmi2Instantiate reads the
 *    resource location itself (a file URI of any spelling the standard allows, or a plain
 *    path: resource_folder()) and hands the export library the folder's absolute path, the one
 *    form it reads right; it refuses any other location, model exchange, NULL arguments, a GUID
 *    that is not the one in the modelDescription.xml beside the folder (if the host unzipped
 *    it), and a folder without slavemodule.txt or whose slavemodule.txt names a module file
 *    (resources/<its first line>.py) that does not exist: the export library would crash the
 *    host there (it reads all of them without checking). fmi2SetString refuses a NULL value and
 *    bytes that are not UTF-8 (the export library raised into itself: fmi2Fatal).
 *
 * 2. Live handles. The host's fmi2Component is a new address at every fmi2Instantiate, never
 *    given out twice while the library is loaded (new_handle()). Every call looks it up in the
 *    list of instances in use, under the lock, comparing handles: a handle is never
 *    dereferenced. A handle that is not there (after fmi2FreeInstance, or one fmi2Instantiate
 *    never returned) gets fmi2Error and a message on stderr that names the call, even when its
 *    instance is in use again under a new handle (a parked one taken back, 5. below); the
 *    logger of the host that freed the instance is not called, and fmi2FreeInstance of such a
 *    handle does nothing but say so.
 *
 * 3. Call order. Each instance is in one state of the FMI 2.0 co-simulation state machine
 *    (section 4.2.4): instantiated, initializationMode, stepComplete, stepInProgress,
 *    stepFailed, stepCanceled, terminated, error or fatal. A call that the standard's table
 *    does not allow in the current state returns fmi2Error with a message ("fmi2DoStep is
 *    not allowed in state terminated (allowed after fmi2ExitInitializationMode)") and
 *    leaves the state as it was. Every other call that returns fmi2Error puts the instance
 *    into state error, fmi2Fatal into fatal (only fmi2FreeInstance is allowed then);
 *    fmi2DoStep returning fmi2Discard puts it into stepFailed, where the host goes on with
 *    fmi2SetFMUstate, fmi2Reset or fmi2Terminate. A refusal in state error, fatal or
 *    stepFailed repeats the call and message that led there. fmi2Set{Real,Integer,Boolean,
 *    String} refuse the variables the standard does not let the host set in the current
 *    state; the causality, variability and initial of every value reference are read from
 *    modelDescription.xml at fmi2Instantiate (as its GUID is): outputs never (the FMU
 *    computes them), parameters of variability fixed up to fmi2ExitInitializationMode,
 *    tunable ones and inputs in every state where fmi2Set is allowed. A value reference
 *    the model description does not have is left to the FMU, which logs an error.
 *
 * 4. FMU states. The shim keeps the live FMU states of every instance (made by its
 *    fmi2GetFMUstate or fmi2DeSerializeFMUstate, not yet freed), each with the call-order
 *    state it was taken in. fmi2SetFMUstate, fmi2SerializedFMUstateSize,
 *    fmi2SerializeFMUstate and fmi2FreeFMUstate refuse any other pointer (a freed state,
 *    one of another instance, one never made) with fmi2Error and a message: the export
 *    library would use freed memory. fmi2SetFMUstate restores the call-order state too
 *    (a state taken before initialisation puts the instance back to instantiated); a
 *    deserialised state is stepComplete if it says it was initialised, instantiated
 *    otherwise. Bytes that FmuShell does not take for a state of its FMU (other keys, or values
 *    of other types than the FMU's) are refused at fmi2DeSerializeFMUstate with its reason.
 *    fmi2FreeFMUstate sets the host's pointer to NULL; fmi2SerializeFMUstate into a buffer
 *    smaller than the serialised state is fmi2Error with both sizes. The live states of an
 *    instance are freed with it.
 *
 * 5. Instance reuse. Every fmi2Instantiate of the export library keeps about 2 KB it never
 *    frees (it re-executes the FMU's entry module and keeps what it inspects; see
 *    fmu_runtime/pythonfmu_entry.py). So once an instance key (GUID, resources folder, instance
 *    name, visible) has been instantiated before, fmi2FreeInstance parks its instance instead
 *    of freeing it, and the next fmi2Instantiate with that key takes it back after fmi2Reset,
 *    which makes a new Python instance: the host sees exactly a fresh instance, in state
 *    instantiated, under a new handle, and a host that frees and re-instantiates FMUs in a
 *    loop keeps constant memory. A host that instantiates each key once (a new unzip folder
 *    per run) never gets an instance parked, so unloading the library loses nothing. The
 *    last SEEN_KEYS (1024) keys instantiated are remembered and at most MAX_PARKED (256)
 *    instances are parked, the oldest freed for real beyond that: a system of up to 256
 *    instances re-made in a loop keeps constant memory; that holds up to 256 parked
 *    instances, about 37 KB each for the belt loop's FMUs (9.5 MB at most), and about
 *    150 KB of keys. One whose reset fails is freed for real. An instance in state fatal
 *    is never parked nor given to the export library's fmi2FreeInstance: after a Python
 *    exception pythonfmu has released the instance's Python objects but keeps the pointers,
 *    and its fmi2FreeInstance or fmi2Reset would release them again (a use after free). It
 *    is only forgotten.
 *
 * 6. One export library per process. The export library cannot be unloaded while Python
 *    objects it made live, so a host that unzips the FMU anew for every run (libcosim, for
 *    each execution; fmpy's simulate_fmu) would load and keep one more copy each time. The
 *    shim uses a loaded export library with the same GNU build ID when there is one, and
 *    loads the one beside it otherwise.
 *
 * 7. Messages. The export library drops every message, errors too, of an instance
 *    instantiated with loggingOn = fmi2False, and the shim could not see them. So the
 *    export library always logs, and the shim forwards to the host the warnings and errors,
 *    and the other messages only while debug logging is on (loggingOn, or
 *    fmi2SetDebugLogging, with its categories if it names any). No NULL reaches the host's
 *    logger: pythonfmu logs its fatal messages with category NULL, which becomes the FMI
 *    standard category of the status (logStatusFatal, ...; logAll for fmi2OK), and a NULL
 *    instance name becomes the instance's.
 *
 * 8. Thread states. The shim keeps one Python thread state per host thread and releases it
 *    when the thread exits, without Python's own lookup of the thread's state, which may be gone
 *    by then: a host whose threads exit while the FMU stays loaded (a thread pool, a thread per
 *    run, libcosim freeing an execution) ends normally (described where it does, before begin()
 *    below).
 *
 * 9. Shared values. fmi2GetReal, fmi2GetInteger and fmi2GetBoolean of every variable of those
 *    types, and fmi2SetReal of Real inputs, do not enter Python: the shim serves them from an
 *    array of doubles per instance that it owns and the FMU's Python slave (fmu_runtime/fmu_base.py,
 *    FmuShell) shares, one slot per variable: the Real inputs first, then the values a doStep
 *    changes (outputs, locals), then the others (parameters, constants, Integer and Boolean inputs),
 *    each group by type and value reference (make_slots()). Python pulls the inputs from it at the
 *    start of every call that reads them (fmi2DoStep, fmi2ExitInitializationMode, fmi2GetFMUstate,
 *    fmi2SetFMUstate, a set that enters Python) and pushes into it at the end of every call that
 *    may change a value: after fmi2DoStep the inputs, outputs and locals; after
 *    fmi2ExitInitializationMode, fmi2SetFMUstate and every set that entered Python every slot; a
 *    new slave (fmi2Instantiate, fmi2Reset) its start values. In initialisation mode the outputs and
 *    locals are the values at the start time, which Python computes from the parameters and inputs
 *    set so far: at fmi2EnterInitializationMode, and at a get of an output or local after any set
 *    since then (the shim marks the instance at every set in initialisation mode and sends such a
 *    get to Python, which computes and pushes every value, once per mark). So no value served is
 *    ever older than the last call that could change it. A call with any other value reference (a
 *    String, one the model description does not have), and every set but of Real inputs (a parameter, an Integer:
 *    the FMU checks them), goes to Python as before; the call-order rules and the refusals of 3.
 *    above come first either way. An Integer or Boolean slot that holds no whole number within
 *    int32 (a value Python could not push) sends the get to Python. With COSIM_SHIM_VALUES=io in the
 *    environment at fmi2Instantiate only Real inputs and outputs get slots, as before the others
 *    did (to measure the difference: benchmarks/bench.py, row (p0)). The handshake: every new
 *    FmuShell puts a weak reference to itself into the dict sys.fmu_shell_new_slaves under the
 *    id of the thread it is made on; the shim removes this thread's entry before the export
 *    library's fmi2Instantiate or fmi2Reset (each makes a new Python slave) and, after the call,
 *    hands the slave found there the array, the value reference and the type of each slot
 *    (slave._share_values(values, vrs, kinds)). The slave takes them only if they are laid out as
 *    above over its own variables; then it pushes its start values, and the shim serves the slots
 *    from then on. Otherwise (an FMU class that is no FmuShell, no Python C API in the process, a
 *    model description that does not match) everything goes to Python. FMUs without the shim run
 *    as before. The array lives as long as the shim's record of the instance (parked instances
 *    keep it).
 *
 * 10. Calls in progress. fmi2FreeInstance takes the instance out of use at once, and frees it
 *    once no call on it is in progress: it waits for the calls of other threads; from inside a
 *    call of this shim on the same thread (the host's logger, say) it is done at the end of that
 *    thread's outermost call. Each call costs one atomic increment and decrement for this.
 *
 * 11. Status calls. The shim answers fmi2Get*Status itself (the export library answers fmi2Error
 *    to each, which would put the instance into state error), in the states the standard allows.
 *
 * 12. The shim's own doStep. For an FmuShell that shares its values the shim calls the slave's
 *    do_step itself and moves the shared values to and from its attributes in C, instead of
 *    pythonfmu's fmi2DoStep and FmuShell's Python doing so (described where it does, before
 *    before_new_slave() below).
 *
 * Everything else is passed through unchanged. Built by cosim/fmus/build.py with the system C
 * compiler; binaries/linux64 only.
 */
#define _GNU_SOURCE
#include <ctype.h>
#include <dlfcn.h>
#include <elf.h>
#include <link.h>
#include <libgen.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <time.h>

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

static const char *const STATUS[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"};

/* The states of FMI 2.0 co-simulation (section 4.2.4), one bit each so that a set of them is a mask. */
enum {
    INSTANTIATED = 1 << 0,
    INITIALIZATION_MODE = 1 << 1,
    STEP_COMPLETE = 1 << 2,
    STEP_IN_PROGRESS = 1 << 3,   /* never entered: fmi2DoStep of the export library never returns fmi2Pending */
    STEP_FAILED = 1 << 4,
    STEP_CANCELED = 1 << 5,      /* never entered: fmi2CancelStep is allowed in stepInProgress only */
    TERMINATED = 1 << 6,
    ERROR_STATE = 1 << 7,
    FATAL_STATE = 1 << 8,
};

static const char *state_name(int state) {
    switch (state) {
    case INSTANTIATED: return "instantiated";
    case INITIALIZATION_MODE: return "initializationMode";
    case STEP_COMPLETE: return "stepComplete";
    case STEP_IN_PROGRESS: return "stepInProgress";
    case STEP_FAILED: return "stepFailed";
    case STEP_CANCELED: return "stepCanceled";
    case TERMINATED: return "terminated";
    case ERROR_STATE: return "error";
    default: return "fatal";
    }
}

/* One ScalarVariable of modelDescription.xml: what decides whether the host may set it. */
typedef enum { PARAMETER, CALCULATED_PARAMETER, INPUT, OUTPUT, LOCAL, INDEPENDENT } Causality;
typedef enum { CONSTANT, FIXED, TUNABLE, DISCRETE, CONTINUOUS } Variability;
typedef enum { NO_INITIAL, EXACT, APPROX, CALCULATED } Initial;
typedef struct {
    char type;                   /* its fmi2Set call: 'R'eal, 'I'nteger (Enumeration too), 'B'oolean, 'S'tring */
    fmi2ValueReference vr;
    Causality causality;
    Variability variability;
    Initial initial;
    char *name;
} Variable;

/* A live FMU state of an instance and the call-order state it was taken in. */
typedef struct Saved {
    fmi2FMUstate state;
    int taken_in;
    struct Saved *next;
} Saved;

/* One record per instance: the host's callbacks, ours, the call-order state, the worst status
 * logged during the current call, the variables, the live FMU states, and the key under which
 * a freed instance is parked for reuse. */
typedef struct Instance {
    fmi2CallbackFunctions host;
    fmi2CallbackFunctions mine;
    fmi2Component real;
    int state;           /* one of the states above */
    int worst;           /* the worst status logged during the current call */
    char worst_text[512]; /* ... its first message */
    char why[768];       /* the call that put the instance into state error, fatal or stepFailed, and why */
    Variable *vars;      /* sorted by type and value reference; none if modelDescription.xml was unreadable */
    size_t n_vars;
    Saved *saved;        /* live FMU states */
    int reusable;        /* its key was instantiated before: park it when freed */
    int logging_on;      /* the host's debug logging: messages below fmi2Warning are forwarded */
    char **categories;   /* ... only in these categories, if the host named any */
    size_t n_categories;
    char *key;
    char name[256];      /* the instance name, for the shim's own messages */
    double *values;      /* 9. the shared values: Real inputs, outputs and locals, then the others */
    fmi2ValueReference *value_vrs;   /* ... the value reference of each slot */
    char *value_kinds;   /* ... and its type: 'R'eal, 'I'nteger, 'B'oolean */
    size_t n_values, n_inputs;
    size_t n_stepped;    /* ... the first n_stepped slots are those a doStep may change (Real inputs, outputs, locals) */
    int *slot_of[3];     /* by type (Real, Integer, Boolean): the slot of a value reference below n_slot_of, or -1 */
    size_t n_slot_of[3];
    int shared;          /* the Python slave shares the values: the shim serves them */
    int stale;           /* 9. a set in initialisation mode since Python last computed the outputs and locals */
    void *step_self;     /* 12. the Python slave, if the shim steps it itself (else NULL), */
    void *step_fn;       /* ... its do_step, */
    void **step_names;   /* ... the attribute name of each of the first n_stepped slots, */
    void *step_log;      /* ... and its queue of log messages */
    fmi2Component handle; /* 2. what the host holds: never the same for two instantiations (new_handle) */
    int busy;            /* 10. calls in progress on it (atomic; raised under the lock while it is in use) */
    int time_known;      /* 11. last_time is the end of the last step that succeeded (or the start time) */
    double last_time;
    struct Instance *next;
} Instance;

#define MAX_PARKED 256
#define SEEN_KEYS 1024

static Instance *instances = NULL;   /* in use by a host */
static Instance *parked = NULL;      /* freed by their host, newest first */
static Instance *forgotten = NULL;   /* freed by their host in state fatal: never given back to the export library */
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

/* Remove and return the first record with key from a list (caller holds the lock). */
static Instance *unlink_from(Instance **list, const char *key) {
    for (Instance **p = list; *p; p = &(*p)->next) {
        if ((*p)->key && strcmp((*p)->key, key) == 0) {
            Instance *found = *p;
            *p = found->next;
            found->next = NULL;
            return found;
        }
    }
    return NULL;
}

/* The hex value of a character, -1 if it is no hex digit. */
static int hex_digit(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* The resources folder that fmuResourceLocation names, as an absolute path without symbolic
 * links, into dir; 0 after writing why it is refused into why. Accepted: a file URI (file:///p,
 * file://localhost/p, file:/p; the scheme and host in any case; %XX decoded) or a plain path.
 * Any other scheme, another host, a '%' that is no %XX, a %00, an empty location and a path
 * that is no folder are refused: pythonfmu's export library only cuts "file://" out and reads
 * what is left, and crashed the host on anything else. */
static int resource_folder(const char *location, char *dir, size_t cap, char *why, size_t why_cap) {
    const char *p = location, *colon = location;
    int uri = 0;
    while (isalnum((unsigned char)*colon) || *colon == '+' || *colon == '-' || *colon == '.') colon++;
    if (!location[0]) {
        snprintf(why, why_cap, "fmuResourceLocation is empty: give the URI of the FMU's resources folder "
                 "(file:///...) or its path");
        return 0;
    }
    if (*colon == ':' && colon > location && isalpha((unsigned char)location[0])) {     /* a URI scheme */
        if ((size_t)(colon - location) != 4 || strncasecmp(location, "file", 4) != 0) {
            snprintf(why, why_cap, "fmuResourceLocation '%.600s' is not a file URI: give file:///path/to/resources "
                     "or the folder's path", location);
            return 0;
        }
        p = colon + 1;
        uri = 1;
        if (p[0] == '/' && p[1] == '/') {                /* an authority: empty or localhost */
            const char *host = p + 2, *slash = strchr(host, '/');
            size_t n = slash ? (size_t)(slash - host) : strlen(host);
            if (!slash || (n && !(n == 9 && strncasecmp(host, "localhost", 9) == 0))) {
                snprintf(why, why_cap, "fmuResourceLocation '%.600s' names the host '%.*s': only a folder on this "
                         "machine can be read (file:///path or file://localhost/path)", location,
                         (int)(n > 200 ? 200 : n), host);
                return 0;
            }
            p = slash;
        } else if (p[0] != '/') {
            snprintf(why, why_cap, "fmuResourceLocation '%.600s' is not an absolute file URI: give file:///path",
                     location);
            return 0;
        }
    }
    char path[PATH_MAX];
    size_t n = 0;
    for (; *p; p++) {
        char c = *p;
        if (c == '%' && uri) {
            int hi = hex_digit(p[1]), lo = hi < 0 ? -1 : hex_digit(p[2]);
            if (hi < 0 || lo < 0 || (hi == 0 && lo == 0)) {
                snprintf(why, why_cap, "fmuResourceLocation '%.600s' has '%%%.2s', which is no percent-encoded "
                         "character (%%XX, XX two hex digits, not 00)", location, p + 1);
                return 0;
            }
            c = (char)(hi * 16 + lo);
            p += 2;
        }
        if (n + 1 >= sizeof path) {
            snprintf(why, why_cap, "fmuResourceLocation '%.200s...' is longer than a path can be", location);
            return 0;
        }
        path[n++] = c;
    }
    path[n] = '\0';
    char real[PATH_MAX];
    struct stat st;
    if (!realpath(path, real) || stat(real, &st) != 0 || !S_ISDIR(st.st_mode)) {
        snprintf(why, why_cap, "fmuResourceLocation '%.600s': the folder %.600s %s", location, path,
                 realpath(path, real) ? "is not a folder" : "does not exist");
        return 0;
    }
    if (strstr(real, "%20")) {                         /* the export library would read a space there */
        snprintf(why, why_cap, "fmuResourceLocation '%.600s': the folder %.600s has \"%%20\" in its path, which "
                 "pythonfmu's export library reads as a space: unzip the FMU elsewhere", location, real);
        return 0;
    }
    if (strlen(real) >= cap) {
        snprintf(why, why_cap, "fmuResourceLocation '%.200s...' is longer than a path can be", location);
        return 0;
    }
    strcpy(dir, real);
    return 1;
}

/* --- modelDescription.xml ------------------------------------------------------------------ */

/* The text of the modelDescription.xml beside the resources folder dir (an absolute path without
 * symbolic links; malloc'ed, NUL-terminated); NULL if it cannot be read (fmpy's simulate_fmu, for
 * one, unzips only binaries/ and resources/): the checks that need it (GUID, variables) are then
 * left out, and the FMU itself refuses to set its outputs. */
static char *read_model_description(const char *dir) {
    char path[PATH_MAX + 32];
    snprintf(path, sizeof path, "%s", dir);
    char *slash = strrchr(path, '/');
    if (!slash) return NULL;
    strcpy(slash + 1, "modelDescription.xml");
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    char *text = NULL;
    long size = fseek(f, 0, SEEK_END) == 0 ? ftell(f) : -1;
    if (size >= 0 && size < (64L << 20) && fseek(f, 0, SEEK_SET) == 0 && (text = malloc((size_t)size + 1))) {
        size_t got = fread(text, 1, (size_t)size, f);
        text[got] = '\0';
    }
    fclose(f);
    return text;
}

/* Why the export library could not load the FMU's Python module from the resources folder dir, into
 * why; 0 if it can. pythonfmu 0.7 reads the module's name from the first line of
 * resources/slavemodule.txt and then resources/<name>.py, checking neither: a missing one crashes
 * the host in fmi2Instantiate. */
static int entry_module_missing(const char *dir, char *why, size_t cap) {
    char path[PATH_MAX + 300], name[256];
    snprintf(path, sizeof path, "%s/slavemodule.txt", dir);
    FILE *f = fopen(path, "rb");
    if (!f) {
        snprintf(why, cap, "%.600s does not exist: it names the FMU's Python module (is the FMU complete?)", path);
        return 1;
    }
    size_t n = fread(name, 1, sizeof name - 1, f);
    fclose(f);
    name[n] = '\0';
    name[strcspn(name, "\n")] = '\0';                  /* its first line, as the export library reads it */
    if (!name[0]) {
        snprintf(why, cap, "%.600s is empty: its first line must name the FMU's Python module", path);
        return 1;
    }
    snprintf(path, sizeof path, "%s/%s.py", dir, name);
    struct stat st;
    if (stat(path, &st) != 0 || !S_ISREG(st.st_mode)) {
        snprintf(why, cap, "%.600s does not exist: resources/slavemodule.txt names the module %.200s", path, name);
        return 1;
    }
    return 0;
}

/* The end ('>') of the tag that starts at p, past quoted attribute values; NULL if there is none. */
static const char *tag_end(const char *p) {
    char quote = 0;
    for (; *p; p++) {
        if (quote) {
            if (*p == quote) quote = 0;
        } else if (*p == '"' || *p == '\'') {
            quote = *p;
        } else if (*p == '>') {
            return p;
        }
    }
    return NULL;
}

/* True if the tag at p is a start tag of the element name. */
static int is_element(const char *p, const char *name) {
    size_t n = strlen(name);
    return p[0] == '<' && strncmp(p + 1, name, n) == 0 &&
           (isspace((unsigned char)p[n + 1]) || p[n + 1] == '>' || p[n + 1] == '/');
}

/* The value of the attribute name in the tag [p, end), as written (entities not decoded), its
 * length in *len; NULL if the tag has none. */
static const char *attribute(const char *p, const char *end, const char *name, size_t *len) {
    size_t want = strlen(name);
    while (p < end && !isspace((unsigned char)*p)) p++;     /* the element's name */
    while (p < end) {
        while (p < end && isspace((unsigned char)*p)) p++;
        const char *key = p;
        while (p < end && *p != '=' && *p != '/' && !isspace((unsigned char)*p)) p++;
        size_t key_len = (size_t)(p - key);
        while (p < end && isspace((unsigned char)*p)) p++;
        if (p >= end || *p != '=') {                          /* the closing '/', or not XML */
            p++;
            continue;
        }
        for (p++; p < end && isspace((unsigned char)*p); p++) {}
        if (p >= end || (*p != '"' && *p != '\'')) return NULL;
        const char *value = p + 1, *close = memchr(value, *p, (size_t)(end - value));
        if (!close) return NULL;
        if (key_len == want && memcmp(key, name, want) == 0) {
            *len = (size_t)(close - value);
            return value;
        }
        p = close + 1;
    }
    return NULL;
}

/* A copy of an attribute value with the XML entities of names (&lt; &gt; &amp; &quot; &apos;) decoded. */
static char *decoded(const char *value, size_t len) {
    static const char *const entity[] = {"&lt;", "<", "&gt;", ">", "&amp;", "&", "&quot;", "\"", "&apos;", "'"};
    char *out = malloc(len + 1), *o = out;
    if (!out) return NULL;
    for (const char *v = value; v < value + len;) {
        size_t k = 0;
        while (k < 10 && strncmp(v, entity[k], strlen(entity[k])) != 0) k += 2;
        if (k < 10) {
            *o++ = entity[k + 1][0];
            v += strlen(entity[k]);
        } else {
            *o++ = *v++;
        }
    }
    *o = '\0';
    return out;
}

/* The index of the attribute value among words, or fallback if it is not there (or absent). */
static int one_of(const char *tag, const char *end, const char *name, const char *const words[], int n, int fallback) {
    size_t len;
    const char *value = attribute(tag, end, name, &len);
    for (int i = 0; value && i < n; i++)
        if (strlen(words[i]) == len && strncmp(value, words[i], len) == 0) return i;
    return fallback;
}

/* The guid attribute of the fmiModelDescription element into out; 0 if there is none. */
static int model_guid(const char *xml, char *out, size_t cap) {
    const char *root = strstr(xml, "<fmiModelDescription"), *end = root ? tag_end(root) : NULL;
    size_t len;
    const char *guid = end ? attribute(root, end, "guid", &len) : NULL;
    if (!guid || len >= cap) return 0;
    memcpy(out, guid, len);
    out[len] = '\0';
    return 1;
}

static int by_type_and_vr(const void *a, const void *b) {
    const Variable *x = a, *y = b;
    if (x->type != y->type) return x->type < y->type ? -1 : 1;
    return x->vr < y->vr ? -1 : x->vr > y->vr;
}

static void free_variables(Instance *inst) {
    for (size_t i = 0; i < inst->n_vars; i++) free(inst->vars[i].name);
    free(inst->vars);
    inst->vars = NULL;
    inst->n_vars = 0;
}

/* The fmi2Set call of a variable whose type element starts at p ('R', 'I', 'B', 'S'); 0 if none. */
static char type_of(const char *p) {
    if (is_element(p, "Real")) return 'R';
    if (is_element(p, "Integer") || is_element(p, "Enumeration")) return 'I';
    if (is_element(p, "Boolean")) return 'B';
    return is_element(p, "String") ? 'S' : 0;
}

/* The ScalarVariable elements of the model description into inst->vars (a small parser: start
 * tags and their attributes, comments skipped; the first child element gives the type). What
 * cannot be read is left out: the FMU itself refuses a value reference it does not have. */
static void read_variables(Instance *inst, const char *xml) {
    static const char *const causality[] = {"parameter", "calculatedParameter", "input", "output", "local",
                                            "independent"};
    static const char *const variability[] = {"constant", "fixed", "tunable", "discrete", "continuous"};
    static const char *const initial[] = {"", "exact", "approx", "calculated"};
    size_t cap = 0;
    free_variables(inst);
    for (const char *p = strchr(xml, '<'); p; p = strchr(p, '<')) {
        if (strncmp(p, "<!--", 4) == 0) {
            const char *close = strstr(p + 4, "-->");
            if (!close) break;
            p = close + 3;
            continue;
        }
        const char *end = tag_end(p);
        if (!end) break;
        if (!is_element(p, "ScalarVariable") || end[-1] == '/') {
            p = end + 1;
            continue;
        }
        size_t vr_len, name_len;
        const char *vr = attribute(p, end, "valueReference", &vr_len), *name = attribute(p, end, "name", &name_len);
        Variable v = {
            .causality = (Causality)one_of(p, end, "causality", causality, 6, LOCAL),
            .variability = (Variability)one_of(p, end, "variability", variability, 5, CONTINUOUS),
            .initial = (Initial)one_of(p, end, "initial", initial, 4, NO_INITIAL),
        };
        const char *child = end + 1;                   /* the type element: <Real .../> and so on */
        for (;;) {
            while (isspace((unsigned char)*child)) child++;
            const char *close = strncmp(child, "<!--", 4) == 0 ? strstr(child + 4, "-->") : NULL;
            if (!close) break;
            child = close + 3;
        }
        v.type = type_of(child);
        p = end + 1;
        if (!vr || !name || !v.type) continue;
        v.vr = (fmi2ValueReference)strtoul(vr, NULL, 10);
        if (inst->n_vars == cap) {
            Variable *more = realloc(inst->vars, (cap = cap ? 2 * cap : 64) * sizeof *more);
            if (!more) break;
            inst->vars = more;
        }
        if (!(v.name = decoded(name, name_len))) break;
        inst->vars[inst->n_vars++] = v;
    }
    if (inst->n_vars) qsort(inst->vars, inst->n_vars, sizeof *inst->vars, by_type_and_vr);
}

/* The variable of this type and value reference; NULL if the model description has none (an
 * alias shares its value reference: any one of them is found). */
static const Variable *variable(const Instance *inst, char type, fmi2ValueReference vr) {
    Variable key = {.type = type, .vr = vr};
    return inst->n_vars ? bsearch(&key, inst->vars, inst->n_vars, sizeof key, by_type_and_vr) : NULL;
}

/* --- instance keys and debug logging ------------------------------------------------------- */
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
        if (strcmp(inst->categories[i], category) == 0) return 1;
    return 0;
}

/* The FMI 2.0 standard log category of a status (the one a message without a category gets). */
static const char *standard_category(fmi2Status status) {
    static const char *const category[] = {"logAll", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                           "logStatusFatal", "logStatusPending"};
    return (unsigned)status < 6 ? category[status] : "logAll";
}

/* Copy text into out[cap], cut after cap - 1 characters. */
static void copy_text(char *out, size_t cap, const char *text) {
    size_t n = strnlen(text, cap - 1);
    memcpy(out, text, n);
    out[n] = '\0';
}

/* The export library passes each message, already formatted, as the format string with no
 * arguments; the FMUs write '%' as "%%" there. So the message is text with "%%" for '%':
 * nothing else in it is a conversion, and the host gets it as the argument of "%s". A NULL
 * category (pythonfmu's fatal messages) or instance name never reaches the host. */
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
    if (!category || !category[0]) category = standard_category(status);
    if (!name) name = inst->name;
    if ((int)status > inst->worst) {
        inst->worst = (int)status;
        if (status >= fmi2Discard) copy_text(inst->worst_text, sizeof inst->worst_text, text);
    }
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

/* --- the call-order table ---------------------------------------------------------------- */

/* The calls on an instance, and the states in which FMI 2.0 allows each (the table of section
 * 4.2.4; fmi2FreeInstance in state fatal too, the only way out of it). The hint says when. */
enum {
    K_fmi2SetDebugLogging, K_fmi2SetupExperiment, K_fmi2EnterInitializationMode, K_fmi2ExitInitializationMode,
    K_fmi2Terminate, K_fmi2Reset, K_fmi2GetReal, K_fmi2GetInteger, K_fmi2GetBoolean, K_fmi2GetString,
    K_fmi2SetReal, K_fmi2SetInteger, K_fmi2SetBoolean, K_fmi2SetString, K_fmi2GetFMUstate, K_fmi2SetFMUstate,
    K_fmi2FreeFMUstate, K_fmi2SerializedFMUstateSize, K_fmi2SerializeFMUstate, K_fmi2DeSerializeFMUstate,
    K_fmi2GetDirectionalDerivative, K_fmi2SetRealInputDerivatives, K_fmi2GetRealOutputDerivatives, K_fmi2DoStep,
    K_fmi2CancelStep, K_fmi2GetStatus, K_fmi2GetRealStatus, K_fmi2GetIntegerStatus, K_fmi2GetBooleanStatus,
    K_fmi2GetStringStatus, K_fmi2FreeInstance, N_CALLS
};

#define ANY_BUT_FATAL (INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE | STEP_FAILED | STEP_CANCELED | \
                       TERMINATED | ERROR_STATE)
#define FROM_INITIALIZATION_MODE (INITIALIZATION_MODE | STEP_COMPLETE | STEP_FAILED | STEP_CANCELED | TERMINATED | \
                                  ERROR_STATE)
#define SETTABLE (INSTANTIATED | INITIALIZATION_MODE | STEP_COMPLETE)
#define AFTER_INITIALIZATION (STEP_COMPLETE | STEP_FAILED | STEP_CANCELED | TERMINATED | ERROR_STATE)
#define BEFORE_INITIALIZATION "allowed after fmi2Instantiate or fmi2Reset, before fmi2EnterInitializationMode"
#define GET_ALLOWED "allowed from fmi2EnterInitializationMode on, not in state fatal"
#define SET_ALLOWED "allowed in state instantiated, initializationMode or stepComplete"
#define STATE_ALLOWED "allowed in every state but fatal"
#define STATUS_ALLOWED "allowed after fmi2ExitInitializationMode, not in state error or fatal"
#define STATUS_STATES (STEP_COMPLETE | STEP_IN_PROGRESS | STEP_FAILED | STEP_CANCELED | TERMINATED)

static const struct {
    const char *name;
    int allowed;
    const char *hint;
} rules[N_CALLS] = {
    [K_fmi2SetDebugLogging] = {"fmi2SetDebugLogging", ANY_BUT_FATAL | STEP_IN_PROGRESS, STATE_ALLOWED},
    [K_fmi2SetupExperiment] = {"fmi2SetupExperiment", INSTANTIATED, BEFORE_INITIALIZATION},
    [K_fmi2EnterInitializationMode] = {"fmi2EnterInitializationMode", INSTANTIATED, BEFORE_INITIALIZATION},
    [K_fmi2ExitInitializationMode] = {"fmi2ExitInitializationMode", INITIALIZATION_MODE,
                                      "allowed after fmi2EnterInitializationMode"},
    [K_fmi2Terminate] = {"fmi2Terminate", STEP_COMPLETE | STEP_FAILED,
                         "allowed after fmi2ExitInitializationMode, in state stepComplete or stepFailed"},
    [K_fmi2Reset] = {"fmi2Reset", ANY_BUT_FATAL, STATE_ALLOWED},
    [K_fmi2GetReal] = {"fmi2GetReal", FROM_INITIALIZATION_MODE, GET_ALLOWED},
    [K_fmi2GetInteger] = {"fmi2GetInteger", FROM_INITIALIZATION_MODE, GET_ALLOWED},
    [K_fmi2GetBoolean] = {"fmi2GetBoolean", FROM_INITIALIZATION_MODE, GET_ALLOWED},
    [K_fmi2GetString] = {"fmi2GetString", FROM_INITIALIZATION_MODE, GET_ALLOWED},
    [K_fmi2SetReal] = {"fmi2SetReal", SETTABLE, SET_ALLOWED},
    [K_fmi2SetInteger] = {"fmi2SetInteger", SETTABLE, SET_ALLOWED},
    [K_fmi2SetBoolean] = {"fmi2SetBoolean", SETTABLE, SET_ALLOWED},
    [K_fmi2SetString] = {"fmi2SetString", SETTABLE, SET_ALLOWED},
    [K_fmi2GetFMUstate] = {"fmi2GetFMUstate", ANY_BUT_FATAL, STATE_ALLOWED},
    [K_fmi2SetFMUstate] = {"fmi2SetFMUstate", ANY_BUT_FATAL, STATE_ALLOWED},
    [K_fmi2FreeFMUstate] = {"fmi2FreeFMUstate", ANY_BUT_FATAL, STATE_ALLOWED},
    [K_fmi2SerializedFMUstateSize] = {"fmi2SerializedFMUstateSize", ANY_BUT_FATAL, STATE_ALLOWED},
    [K_fmi2SerializeFMUstate] = {"fmi2SerializeFMUstate", ANY_BUT_FATAL, STATE_ALLOWED},
    [K_fmi2DeSerializeFMUstate] = {"fmi2DeSerializeFMUstate", ANY_BUT_FATAL, STATE_ALLOWED},
    [K_fmi2GetDirectionalDerivative] = {"fmi2GetDirectionalDerivative", FROM_INITIALIZATION_MODE, GET_ALLOWED},
    [K_fmi2SetRealInputDerivatives] = {"fmi2SetRealInputDerivatives", SETTABLE, SET_ALLOWED},
    [K_fmi2GetRealOutputDerivatives] = {"fmi2GetRealOutputDerivatives", AFTER_INITIALIZATION,
                                        "allowed after fmi2ExitInitializationMode, not in state fatal"},
    [K_fmi2DoStep] = {"fmi2DoStep", STEP_COMPLETE, "allowed after fmi2ExitInitializationMode"},
    [K_fmi2CancelStep] = {"fmi2CancelStep", STEP_IN_PROGRESS,
                          "allowed while fmi2DoStep is pending, which it never is in this FMU"},
    [K_fmi2GetStatus] = {"fmi2GetStatus", STATUS_STATES, STATUS_ALLOWED},
    [K_fmi2GetRealStatus] = {"fmi2GetRealStatus", STATUS_STATES, STATUS_ALLOWED},
    [K_fmi2GetIntegerStatus] = {"fmi2GetIntegerStatus", STATUS_STATES, STATUS_ALLOWED},
    [K_fmi2GetBooleanStatus] = {"fmi2GetBooleanStatus", STATUS_STATES, STATUS_ALLOWED},
    [K_fmi2GetStringStatus] = {"fmi2GetStringStatus", STATUS_STATES, STATUS_ALLOWED},
    [K_fmi2FreeInstance] = {"fmi2FreeInstance", ANY_BUT_FATAL | FATAL_STATE, "always allowed"},
};

/* --- instances ------------------------------------------------------------------------------ */

/* 2. Handles. The host's fmi2Component is an address in a range of address space the shim reserves
 * (no access: nothing can be read there), a new one at every fmi2Instantiate, so a handle is never
 * given out twice while the library is loaded: a stale handle stays stale when its instance (a
 * parked one taken back) or its memory is reused, and no other allocation of the process can
 * have its address. Caller holds the lock; NULL if no address space is left. */
static char *handle_range = NULL;
static size_t handle_next = 0, handle_count = 0;
#define HANDLE_SPACING 16

static fmi2Component new_handle(void) {
    if (handle_next == handle_count) {
        for (size_t size = (size_t)1 << 30; size >= ((size_t)1 << 16); size >>= 2) {
            void *range = mmap(NULL, size, PROT_NONE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
            if (range != MAP_FAILED) {
                handle_range = range;       /* an exhausted range stays reserved: its handles stay stale */
                handle_next = 0;
                handle_count = size / HANDLE_SPACING;
                break;
            }
        }
        if (handle_next == handle_count) return NULL;
    }
    return handle_range + HANDLE_SPACING * handle_next++;
}

/* 10. Calls in progress. Each call on an instance counts itself in inst->busy from begin() to its
 * end (leave(), through the cleanup attribute of BEGIN below); depth counts the calls this thread
 * is in. fmi2FreeInstance takes the instance out of use at once (later calls on its handle are
 * refused), then frees it once no call is in progress: from a thread in no call of this shim it
 * waits for the others' calls to end; from inside a call (the host's logger, say, during a doStep
 * of this or another instance) it is deferred to the end of this thread's outermost call. */
static __thread int depth = 0;
static __thread struct Instance *deferred = NULL;   /* freed from inside a call, to be disposed */
static void free_later(void);

/* The instance whose handle is c, if it is one in use, counted busy; NULL after a message on
 * stderr if not. The handle is only compared, never dereferenced. */
static Instance *live(fmi2Component c, int call) {
    Instance *found = NULL;
    pthread_mutex_lock(&lock);
    for (Instance *i = instances; i && !found; i = i->next)
        if (i->handle == c) found = i;
    if (found) __atomic_add_fetch(&found->busy, 1, __ATOMIC_SEQ_CST);
    pthread_mutex_unlock(&lock);
    if (found) {
        depth++;
    } else {
        fprintf(stderr, "%s: the fmi2Component %p is not an instance of this FMU in use (freed by fmi2FreeInstance, "
                "or never returned by fmi2Instantiate): refused%s\n", rules[call].name, c,
                call == K_fmi2FreeInstance ? "" : " with fmi2Error");
    }
    return found;
}

/* The end of a call that live() counted: inst is not touched after it (another thread may free it). */
static void leave(Instance *inst) {
    __atomic_sub_fetch(&inst->busy, 1, __ATOMIC_SEQ_CST);
    if (--depth == 0 && deferred) free_later();
}

static void end_call(Instance **inst) {
    if (*inst) leave(*inst);
}

/* The start of every call on an instance: inst, or return fmi2Error (see begin()). */
#define BEGIN(call) Instance *inst __attribute__((cleanup(end_call))) = begin(c, call); \
    if (!inst) return fmi2Error

/* Log an error of the shim itself to the instance's host. */
static void log_error(Instance *inst, const char *text) {
    if (inst->host.logger)
        inst->host.logger(inst->host.componentEnvironment, inst->name, fmi2Error, "logStatusError", "%s", text);
}

/* Move inst into state error, fatal or stepFailed after call returned status, remembering why. */
static void fall(Instance *inst, int state, int call, fmi2Status status) {
    inst->state = state;
    snprintf(inst->why, sizeof inst->why, "%s returned %s%s%s", rules[call].name, STATUS[status],
             inst->worst_text[0] ? ": " : "", inst->worst_text);
}

/* 8. Thread states. pythonfmu enters Python with PyGILState_Ensure/Release around every call; on
 *    a host thread Python does not know (every thread of a C host: the export library
 *    initialises Python on a thread of its own), that makes and destroys a PyThreadState per
 *    call (and maps and unmaps its frame stack). So the first call on such a thread makes one
 *    with PyGILState_Ensure and keeps it (counter above zero), releasing the GIL at once with
 *    PyEval_SaveThread: pythonfmu's own Ensure then only takes the GIL. A thread that has a
 *    thread state already (a Python host's, or one another shim keeps) is left alone. The
 *    kept state is released when the thread exits, by a pthread key destructor: it takes the
 *    GIL with that state (PyEval_RestoreThread), clears it and deletes it, which releases the
 *    GIL (PyThreadState_Clear, PyThreadState_DeleteCurrent; Python 3.9 and later). None of these
 *    looks the state up in Python's own thread-specific key, which glibc may have emptied
 *    already at that point (it empties the keys in the order they were made, and Python's comes
 *    first whenever Python started before the shim's first call: a Python program hosting a
 *    C library, a second FMU loaded later); PyGILState_Release would abort the process there.
 *    Nothing is released once Python is finalising or finalised (Py_IsFinalizing(), or
 *    _Py_IsFinalizing() before 3.13, is 1 or Py_IsInitialized() is 0): Py_FinalizeEx frees the
 *    thread states itself, and a thread that took the GIL then would be ended by Python. The
 *    main thread's state lives until Py_FinalizeEx at exit. A thread still running when its
 *    shim is unloaded (dlclose) keeps its state until Python is finalised: the key is gone. */
typedef int (*gil_ensure_t)(void);
typedef void (*gil_release_t)(int);
typedef void *(*ts_void_t)(void);
typedef void (*ts_restore_t)(void *);
typedef int (*py_int_t)(void);
typedef void (*py_void_t)(void);
static struct { gil_ensure_t ensure; gil_release_t release; ts_void_t this_state, save; ts_restore_t restore, clear;
                py_void_t delete_current; py_int_t initialized, finalizing, check; } py;
static pthread_once_t py_once = PTHREAD_ONCE_INIT;
static pthread_key_t kept_key;
static int kept_key_ok = 0;
static __thread void *kept = NULL;   /* the thread state this shim keeps on this thread */

static void drop_kept(void *ts) {    /* at thread exit */
    if (!ts || ts != kept || !py.initialized() || (py.finalizing && py.finalizing())) return;
    kept = NULL;
    py.restore(ts);                  /* the GIL, with ts this thread's current state */
    py.clear(ts);
    py.delete_current();             /* unlinks and frees ts, releases the GIL */
}

static void py_lookup(void) {
    py.ensure = (gil_ensure_t)dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    py.release = (gil_release_t)dlsym(RTLD_DEFAULT, "PyGILState_Release");
    py.this_state = (ts_void_t)dlsym(RTLD_DEFAULT, "PyGILState_GetThisThreadState");
    py.save = (ts_void_t)dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
    py.restore = (ts_restore_t)dlsym(RTLD_DEFAULT, "PyEval_RestoreThread");
    py.clear = (ts_restore_t)dlsym(RTLD_DEFAULT, "PyThreadState_Clear");
    py.delete_current = (py_void_t)dlsym(RTLD_DEFAULT, "PyThreadState_DeleteCurrent");
    py.initialized = (py_int_t)dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    py.finalizing = (py_int_t)dlsym(RTLD_DEFAULT, "Py_IsFinalizing");
    if (!py.finalizing) py.finalizing = (py_int_t)dlsym(RTLD_DEFAULT, "_Py_IsFinalizing");
    py.check = (py_int_t)dlsym(RTLD_DEFAULT, "PyGILState_Check");
    if (!(py.ensure && py.release && py.this_state && py.save && py.restore && py.initialized)) py.ensure = NULL;
    else if (py.clear && py.delete_current) kept_key_ok = pthread_key_create(&kept_key, drop_kept) == 0;
}

static void keep_thread_state(void) {
    if (kept) return;
    pthread_once(&py_once, py_lookup);
    if (!py.ensure || !kept_key_ok || !py.initialized() || py.this_state()) return;
    py.ensure();
    kept = py.save();
    pthread_setspecific(kept_key, kept);
}

__attribute__((destructor)) static void forget_key(void) {   /* dlclose: no destructor may point here */
    if (kept_key_ok) pthread_key_delete(kept_key);
}

/* --- 9. shared values ------------------------------------------------------------------------ */

/* The index of a type in inst->slot_of: 0 Real, 1 Integer, 2 Boolean; -1 for a String. */
static int kind_index(char type) {
    return type == 'R' ? 0 : type == 'I' ? 1 : type == 'B' ? 2 : -1;
}

/* The group of a variable's slot: 0 a Real input (not constant), which the host sets and Python
 * pulls; 1 a value a doStep may change (an output, a local, the independent variable), pushed
 * after every step; 2 any other (parameters, constants, Integer and Boolean inputs), pushed when
 * initialisation ends and after every set and FMU state that entered Python; -1 none (a String). */
static int slot_group(const Variable *v, int real_io_only) {
    if (kind_index(v->type) < 0) return -1;
    if (v->type == 'R' && v->causality == INPUT && v->variability != CONSTANT) return 0;
    if (real_io_only) return v->type == 'R' && v->causality == OUTPUT ? 1 : -1;
    if (v->causality == OUTPUT || v->causality == LOCAL || v->causality == INDEPENDENT) return 1;
    return 2;
}

static void free_slots(Instance *inst) {
    free(inst->values);
    free(inst->value_vrs);
    free(inst->value_kinds);
    inst->values = NULL;
    inst->value_vrs = NULL;
    inst->value_kinds = NULL;
    for (int k = 0; k < 3; k++) {
        free(inst->slot_of[k]);
        inst->slot_of[k] = NULL;
        inst->n_slot_of[k] = 0;
    }
    inst->n_values = inst->n_inputs = inst->n_stepped = 0;
}

/* The slots of inst's shared values from its variables: each Real input (not constant), then each
 * output, local and independent variable, then every other Real, Integer and Boolean variable,
 * each group by type and value reference. With COSIM_SHIM_VALUES=io in the environment only Real
 * inputs and outputs get slots (what the shim served before parameters, locals, Integers and
 * Booleans were shared too; benchmarks/bench.py measures both side by side). None (everything
 * goes to Python) if the model description has none, gives two variables of one type one value
 * reference (an alias: the shim could not tell when the other one changes it) or one too large
 * for the table, or memory is short. */
static void make_slots(Instance *inst) {
    const char *mode = getenv("COSIM_SHIM_VALUES");
    int real_io_only = mode && strcmp(mode, "io") == 0;
    size_t n = 0, n_in = 0, n_out = 0, top[3] = {0, 0, 0};
    for (size_t i = 0; i < inst->n_vars; i++) {          /* sorted by type and value reference */
        const Variable *v = &inst->vars[i];
        int k = kind_index(v->type), group = slot_group(v, real_io_only);
        if (k < 0) continue;
        if (v->vr >= 1u << 20 || (i && inst->vars[i - 1].type == v->type && inst->vars[i - 1].vr == v->vr)) return;
        if (v->vr + 1 > top[k]) top[k] = v->vr + 1;
        if (group < 0) continue;
        n_in += group == 0;
        n_out += group == 1;
        n++;
    }
    if (!n) return;
    inst->values = calloc(n, sizeof *inst->values);
    inst->value_vrs = calloc(n, sizeof *inst->value_vrs);
    inst->value_kinds = calloc(n, 1);
    int short_of_memory = !inst->values || !inst->value_vrs || !inst->value_kinds;
    for (int k = 0; k < 3; k++) {
        inst->slot_of[k] = malloc((top[k] ? top[k] : 1) * sizeof *inst->slot_of[k]);
        short_of_memory |= !inst->slot_of[k];
        for (size_t j = 0; inst->slot_of[k] && j < top[k]; j++) inst->slot_of[k][j] = -1;
        inst->n_slot_of[k] = top[k];
    }
    if (short_of_memory) {
        free_slots(inst);
        return;
    }
    size_t slot = 0;
    for (int group = 0; group < 3; group++) {
        for (size_t i = 0; i < inst->n_vars; i++) {
            const Variable *v = &inst->vars[i];
            if (slot_group(v, real_io_only) != group) continue;
            inst->slot_of[kind_index(v->type)][v->vr] = (int)slot;
            inst->value_vrs[slot] = v->vr;
            inst->value_kinds[slot] = v->type;
            slot++;
        }
    }
    inst->n_values = n;
    inst->n_inputs = n_in;
    inst->n_stepped = n_in + n_out;
}

/* The slot of the variable of this type and value reference, -1 if it has none. */
static int slot_at(const Instance *inst, int kind, fmi2ValueReference vr) {
    return vr < inst->n_slot_of[kind] ? inst->slot_of[kind][vr] : -1;
}

/* True if inst's values are shared and every one of vr[0..n) of this type has a slot (a Real
 * input's, for inputs_only): the shim serves the call. False: it goes to Python. */
static int served(const Instance *inst, char type, const fmi2ValueReference vr[], size_t n, int inputs_only) {
    int kind = kind_index(type);
    if (!inst->shared || kind < 0 || (inputs_only && kind != 0)) return 0;
    size_t limit = inputs_only ? inst->n_inputs : inst->n_values;
    for (size_t i = 0; i < n; i++) {
        int k = slot_at(inst, kind, vr[i]);
        if (k < 0 || (size_t)k >= limit) return 0;
    }
    return 1;
}

/* The Python C API calls of the handshake, looked up once as those of 8. */
#define NEW_SLAVES "fmu_shell_new_slaves"      /* fmu_runtime/fmu_base.py, FmuShell.__init__ */
#define PY_BUF_READ 0x100
#define PY_BUF_WRITE 0x200
typedef void *PyRef;
static struct {
    PyRef (*sys_get)(const char *);                /* PySys_GetObject: borrowed */
    PyRef (*dict_get)(PyRef, PyRef);               /* PyDict_GetItem: borrowed, no exception */
    int (*dict_del)(PyRef, PyRef);
    PyRef (*from_ulong)(unsigned long);
    unsigned long (*thread_id)(void);              /* PyThread_get_thread_ident: threading.get_ident() */
    PyRef (*call)(PyRef, PyRef);                   /* PyObject_CallObject */
    PyRef (*call_method)(PyRef, const char *, const char *, ...);
    PyRef (*memory)(char *, ssize_t, int);         /* PyMemoryView_FromMemory */
    int (*is_true)(PyRef);
    void (*decref)(PyRef);                         /* Py_DecRef: NULL is ignored */
    void (*clear)(void);                           /* PyErr_Clear */
    PyRef (*dict_get_string)(PyRef, const char *); /* PyDict_GetItemString: borrowed; NULL for no dict */
    const char *(*utf8)(PyRef);                    /* PyUnicode_AsUTF8: NULL (an exception) for no str */
    double (*as_double)(PyRef);                    /* PyFloat_AsDouble: -1.0 and an exception for no number */
    PyRef (*error)(void);                          /* PyErr_Occurred */
    /* those of 12. (the shim's own doStep) */
    void (*incref)(PyRef);                         /* Py_IncRef */
    PyRef (*from_double)(double);                  /* PyFloat_FromDouble */
    PyRef (*get_attr)(PyRef, PyRef);               /* PyObject_GetAttr */
    int (*set_attr)(PyRef, PyRef, PyRef);          /* PyObject_SetAttr */
    PyRef (*call_args)(PyRef, ...);                /* PyObject_CallFunctionObjArgs */
    ssize_t (*size)(PyRef);                        /* PyObject_Size: -1 and an exception for no sized object */
    ssize_t (*tuple_size)(PyRef);                  /* PyTuple_Size: -1 and an exception for no tuple */
    PyRef (*tuple_item)(PyRef, ssize_t);           /* PyTuple_GetItem: borrowed */
    void (*fetch)(PyRef *, PyRef *, PyRef *);      /* PyErr_Fetch */
    PyRef (*repr)(PyRef);                          /* PyObject_Repr */
} api;
static pthread_once_t api_once = PTHREAD_ONCE_INIT;
static int api_ok = 0;
static int direct_ok = 0;                          /* the calls of 12. are there too */

static void api_lookup(void) {
    pthread_once(&py_once, py_lookup);
    *(void **)&api.sys_get = dlsym(RTLD_DEFAULT, "PySys_GetObject");
    *(void **)&api.dict_get = dlsym(RTLD_DEFAULT, "PyDict_GetItem");
    *(void **)&api.dict_del = dlsym(RTLD_DEFAULT, "PyDict_DelItem");
    *(void **)&api.from_ulong = dlsym(RTLD_DEFAULT, "PyLong_FromUnsignedLong");
    *(void **)&api.thread_id = dlsym(RTLD_DEFAULT, "PyThread_get_thread_ident");
    *(void **)&api.call = dlsym(RTLD_DEFAULT, "PyObject_CallObject");
    *(void **)&api.call_method = dlsym(RTLD_DEFAULT, "PyObject_CallMethod");
    *(void **)&api.memory = dlsym(RTLD_DEFAULT, "PyMemoryView_FromMemory");
    *(void **)&api.is_true = dlsym(RTLD_DEFAULT, "PyObject_IsTrue");
    *(void **)&api.decref = dlsym(RTLD_DEFAULT, "Py_DecRef");
    *(void **)&api.clear = dlsym(RTLD_DEFAULT, "PyErr_Clear");
    *(void **)&api.dict_get_string = dlsym(RTLD_DEFAULT, "PyDict_GetItemString");
    *(void **)&api.utf8 = dlsym(RTLD_DEFAULT, "PyUnicode_AsUTF8");
    *(void **)&api.as_double = dlsym(RTLD_DEFAULT, "PyFloat_AsDouble");
    *(void **)&api.error = dlsym(RTLD_DEFAULT, "PyErr_Occurred");
    api_ok = py.ensure && api.sys_get && api.dict_get && api.dict_del && api.from_ulong && api.thread_id &&
             api.call && api.call_method && api.memory && api.is_true && api.decref && api.clear &&
             api.dict_get_string && api.utf8 && api.as_double && api.error;
    *(void **)&api.incref = dlsym(RTLD_DEFAULT, "Py_IncRef");
    *(void **)&api.from_double = dlsym(RTLD_DEFAULT, "PyFloat_FromDouble");
    *(void **)&api.get_attr = dlsym(RTLD_DEFAULT, "PyObject_GetAttr");
    *(void **)&api.set_attr = dlsym(RTLD_DEFAULT, "PyObject_SetAttr");
    *(void **)&api.call_args = dlsym(RTLD_DEFAULT, "PyObject_CallFunctionObjArgs");
    *(void **)&api.size = dlsym(RTLD_DEFAULT, "PyObject_Size");
    *(void **)&api.tuple_size = dlsym(RTLD_DEFAULT, "PyTuple_Size");
    *(void **)&api.tuple_item = dlsym(RTLD_DEFAULT, "PyTuple_GetItem");
    *(void **)&api.fetch = dlsym(RTLD_DEFAULT, "PyErr_Fetch");
    *(void **)&api.repr = dlsym(RTLD_DEFAULT, "PyObject_Repr");
    direct_ok = api_ok && api.incref && api.from_double && api.get_attr && api.set_attr && api.call_args &&
                api.size && api.tuple_size && api.tuple_item && api.fetch && api.repr;
}

/* True if the Python C API is there and Python is initialised: the GIL can be taken. */
static int python_ready(void) {
    pthread_once(&api_once, api_lookup);
    if (!api_ok || !py.initialized()) return 0;
    keep_thread_state();
    return 1;
}

/* Take (and remove) the entry of this thread in sys.fmu_shell_new_slaves: the slave made last on
 * it (a new reference, or NULL). Called with the GIL. */
static PyRef take_new_slave(void) {
    PyRef slaves = api.sys_get(NEW_SLAVES), key = api.from_ulong(api.thread_id()), slave = NULL;
    PyRef ref = slaves && key ? api.dict_get(slaves, key) : NULL;
    if (ref) {
        slave = api.call(ref, NULL);                   /* the weak reference's object, or None */
        api.dict_del(slaves, key);
    }
    api.decref(key);
    api.clear();
    return slave;
}

/* 12. The shim's own doStep. pythonfmu's export library enters Python at every fmi2DoStep through
 * PyObject_CallMethod with a format string, and then hands the slave's queued log messages to the
 * logger, and FmuShell.do_step pulls the inputs from the shared values and pushes what a step changes
 * back in Python. For a slave that accepts it (an FmuShell whose do_step is FmuShell's own, and whose
 * first n_stepped slots are attributes of the variable table) the shim does all of that itself: the
 * host's inputs into the slave's attributes, one call of its do_step(t, h) (True: fmi2OK, False:
 * fmi2Discard, as the export library maps them), the inputs, outputs and locals back into the shared
 * values (one that is no number as nan, as FmuShell._push does), under the GIL as the export library
 * takes it. Queued messages, which FmuShell logs when it refuses a step or its model fails, are handed
 * to the logger by the export library still: the shim then makes it an fmi2GetInteger of no variable,
 * after which the export library passes on the queue as after every call of its own. An exception out
 * of do_step (only a BaseException such as KeyboardInterrupt escapes FmuShell's) is fmi2Fatal with
 * its repr, as in the export library. COSIM_SHIM_STEP=pythonfmu in the environment at fmi2Instantiate
 * leaves every doStep to the export library (to measure the difference: benchmarks/bench.py). */

/* Drop the shim's references to the slave of 12. (before a new slave, and with the record). */
static void drop_direct(Instance *inst) {
    if (!inst->step_fn) return;
    if (python_ready()) {                          /* never after Python is finalised */
        int gil = py.ensure();
        for (size_t i = 0; i < inst->n_stepped; i++) api.decref(inst->step_names[i]);
        api.decref(inst->step_fn);
        api.decref(inst->step_log);
        api.decref(inst->step_self);
        py.release(gil);
    }
    free(inst->step_names);
    inst->step_names = NULL;
    inst->step_fn = inst->step_log = inst->step_self = NULL;
}

/* Keep what _share_values returned for 12.: (do_step, the attribute names of the first n_stepped
 * slots, the log queue). 1 if kept; 0 if it is such a tuple the shim cannot use; -1 if it is no tuple
 * (True or False: the slave steps through the export library). Called with the GIL. */
static int take_direct(Instance *inst, PyRef slave, PyRef taken) {
    if (api.tuple_size(taken) < 0) {
        api.clear();
        return -1;
    }
    PyRef fn = api.tuple_size(taken) == 3 ? api.tuple_item(taken, 0) : NULL;
    PyRef names = fn ? api.tuple_item(taken, 1) : NULL, queue = fn ? api.tuple_item(taken, 2) : NULL;
    void **held = names && api.tuple_size(names) == (ssize_t)inst->n_stepped ?
                  calloc(inst->n_stepped ? inst->n_stepped : 1, sizeof *held) : NULL;
    for (size_t i = 0; held && i < inst->n_stepped; i++) {
        held[i] = api.tuple_item(names, (ssize_t)i);
        if (!api.utf8(held[i])) {                  /* no str */
            free(held);
            held = NULL;
        }
    }
    api.clear();
    if (!held) return 0;
    for (size_t i = 0; i < inst->n_stepped; i++) api.incref(held[i]);
    api.incref(fn);
    api.incref(queue);
    api.incref(slave);
    inst->step_names = held;
    inst->step_fn = fn;
    inst->step_log = queue;
    inst->step_self = slave;
    return 1;
}

/* The pending Python exception as "what raised REPR" into out (the exception is cleared). */
static void exception_text(char *out, size_t cap, const char *what) {
    PyRef type = NULL, value = NULL, trace = NULL;
    api.fetch(&type, &value, &trace);
    PyRef repr = value ? api.repr(value) : type ? api.repr(type) : NULL;
    const char *text = repr ? api.utf8(repr) : NULL;
    snprintf(out, cap, "%s raised %s", what, text ? text : "an exception that cannot be shown");
    api.decref(repr);
    api.decref(trace);
    api.decref(value);
    api.decref(type);
    api.clear();
}

/* fmi2DoStep of 12. (the caller has begun the call). */
static fmi2Status direct_step(Instance *inst, double t, double h) {
    char problem[1024] = "";
    int gil = py.ensure();
    for (size_t i = 0; i < inst->n_inputs && !problem[0]; i++) {
        PyRef x = api.from_double(inst->values[i]);
        if (!x || api.set_attr(inst->step_self, inst->step_names[i], x) < 0)
            exception_text(problem, sizeof problem, "setting an input");
        api.decref(x);
    }
    fmi2Status status = fmi2OK;
    if (!problem[0]) {
        PyRef at = api.from_double(t), step = at ? api.from_double(h) : NULL;
        PyRef result = step ? api.call_args(inst->step_fn, at, step, NULL) : NULL;
        int ok = result ? api.is_true(result) : -1;
        if (ok < 0) exception_text(problem, sizeof problem, "do_step");
        status = ok > 0 ? fmi2OK : fmi2Discard;
        api.decref(result);
        api.decref(step);
        api.decref(at);
    }
    for (size_t i = 0; i < inst->n_stepped; i++) {
        PyRef x = api.get_attr(inst->step_self, inst->step_names[i]);
        double value = x ? api.as_double(x) : 0.0;
        if (!x || api.error()) {
            api.clear();
            value = NAN;
        }
        api.decref(x);
        inst->values[i] = value;
    }
    ssize_t queued = api.size(inst->step_log);
    if (queued < 0) api.clear();
    py.release(gil);
    if (queued && fmi2GetInteger_real()) fmi2GetInteger_real()(inst->real, NULL, 0, NULL);   /* the messages */
    if (!problem[0]) return status;
    char text[1200], at[32];
    for (int digits = 1; digits <= 17; digits++) {   /* the shortest that reads back as t, as Python's repr */
        snprintf(at, sizeof at, "%.*g", digits, t);
        if (strtod(at, NULL) == t) break;
    }
    snprintf(text, sizeof text, "fmi2DoStep at t = %s s: the FMU's %s", at, problem);
    if (inst->worst < fmi2Fatal) {
        inst->worst = fmi2Fatal;
        copy_text(inst->worst_text, sizeof inst->worst_text, text);
    }
    if (inst->host.logger)
        inst->host.logger(inst->host.componentEnvironment, inst->name, fmi2Fatal, "logStatusFatal", "%s", text);
    return fmi2Fatal;
}

/* Before the export library makes a new Python slave for inst (fmi2Instantiate, fmi2Reset): the
 * shim stops serving the old one's values and forgets any slave made earlier on this thread. */
static void before_new_slave(Instance *inst) {
    inst->shared = 0;
    drop_direct(inst);
    if (!inst->n_values || !python_ready()) return;
    int gil = py.ensure();
    api.decref(take_new_slave());
    py.release(gil);
}

/* After the export library made a new Python slave for inst: offer it the values (9. above), and
 * to step it (12. above). */
static void after_new_slave(Instance *inst) {
    inst->shared = inst->stale = 0;
    if (!inst->n_values || !python_ready()) return;
    const char *mode = getenv("COSIM_SHIM_STEP");
    int direct = direct_ok && !(mode && strcmp(mode, "pythonfmu") == 0);
    int gil = py.ensure();
    PyRef slave = take_new_slave();
    PyRef values = slave ? api.memory((char *)inst->values, (ssize_t)(inst->n_values * sizeof *inst->values),
                                      PY_BUF_WRITE) : NULL;
    PyRef vrs = values ? api.memory((char *)inst->value_vrs, (ssize_t)(inst->n_values * sizeof *inst->value_vrs),
                                    PY_BUF_READ) : NULL;
    PyRef kinds = vrs ? api.memory(inst->value_kinds, (ssize_t)inst->n_values, PY_BUF_READ) : NULL;
    PyRef taken = kinds ? api.call_method(slave, "_share_values", "OOOi", values, vrs, kinds, direct) : NULL;
    int kept = taken && direct ? take_direct(inst, slave, taken) : -1;
    if (kept == 0) {                               /* a tuple the shim cannot use: Python pushes after all */
        api.decref(taken);
        taken = api.call_method(slave, "_share_values", "OOOi", values, vrs, kinds, 0);
    }
    inst->shared = kept == 1 || (taken && api.is_true(taken) == 1);
    api.decref(taken);
    api.decref(kinds);
    api.decref(vrs);
    api.decref(values);
    api.decref(slave);
    api.clear();
    py.release(gil);
}

/* The instance behind c if the call is allowed in its state, ready for the call; NULL (the call
 * returns fmi2Error) after a message if c is no instance in use or the call is out of order. */
static Instance *begin(fmi2Component c, int call) {
    keep_thread_state();
    Instance *inst = live(c, call);
    if (!inst) return NULL;
    if (!(rules[call].allowed & inst->state)) {
        char text[1536];
        int hurt = inst->state & (ERROR_STATE | FATAL_STATE | STEP_FAILED);
        snprintf(text, sizeof text, "%s is not allowed in state %s (%s)%s%s", rules[call].name,
                 state_name(inst->state), rules[call].hint, hurt && inst->why[0] ? "; " : "", hurt ? inst->why : "");
        log_error(inst, text);
        leave(inst);
        return NULL;
    }
    inst->worst = fmi2OK;
    inst->worst_text[0] = '\0';
    return inst;
}

/* The status of call and the state it leads to: fmi2Error puts the instance into state error,
 * fmi2Fatal into fatal, fmi2Discard of fmi2DoStep into stepFailed; a call that succeeds moves
 * it to next (0: it stays). A checked call (value access, initialisation, FMU state) returns
 * fmi2Error if an error was logged during it (1. above). */
static fmi2Status finish(Instance *inst, int call, fmi2Status status, int checked, int next) {
    if (checked && status < fmi2Error && inst->worst >= fmi2Error) status = fmi2Error;
    if (status == fmi2Error)
        fall(inst, ERROR_STATE, call, status);
    else if (status == fmi2Fatal)
        fall(inst, FATAL_STATE, call, status);
    else if (status == fmi2Discard && call == K_fmi2DoStep)
        fall(inst, STEP_FAILED, call, status);
    else if (status == fmi2Pending && call == K_fmi2DoStep)
        inst->state = STEP_IN_PROGRESS;
    else if (status <= fmi2Warning && next)
        inst->state = next;
    return status;
}

/* Refuse a call with fmi2Error and the message "call: what" (the instance enters state error). */
static fmi2Status fail(Instance *inst, int call, const char *format, ...) {
    char what[1024], text[1200];
    va_list args;
    va_start(args, format);
    vsnprintf(what, sizeof what, format, args);
    va_end(args);
    snprintf(text, sizeof text, "%s: %s", rules[call].name, what);
    log_error(inst, text);
    copy_text(inst->worst_text, sizeof inst->worst_text, what);
    return finish(inst, call, fmi2Error, 0, 0);
}

/* Record the time of fmi2LastSuccessfulTime (11. below); known 0: unknown. */
static void set_time(Instance *inst, int known, double t) {
    inst->time_known = known;
    inst->last_time = t;
}

static fmi2Status missing(Instance *inst, int call) {
    return fail(inst, call, "%s", load_error[0] ? load_error : "pythonfmu-export.so does not have it");
}

#define EXPORT __attribute__((visibility("default")))

EXPORT const char *fmi2GetTypesPlatform(void) { return fmi2GetTypesPlatform_real() ? fmi2GetTypesPlatform_real()() : "default"; }
EXPORT const char *fmi2GetVersion(void) { return fmi2GetVersion_real() ? fmi2GetVersion_real()() : "2.0"; }

/* Free the live FMU states of an instance (the host frees it, and them with it). */
static void free_states(Instance *inst) {
    fmi2FreeFMUstate_t f = fmi2FreeFMUstate_real();
    while (inst->saved) {
        Saved *s = inst->saved;
        inst->saved = s->next;
        if (f) f(inst->real, &s->state);
        free(s);
    }
}

/* Free the shim's record of an instance (not the export library's). */
static void free_record(Instance *inst) {
    drop_direct(inst);
    set_categories(inst, 0, NULL);
    free_variables(inst);
    free_slots(inst);
    free(inst->key);
    free(inst);
}

static void free_for_real(Instance *inst) {
    if (fmi2FreeInstance_real()) fmi2FreeInstance_real()(inst->real);
    free_record(inst);
}

/* A parked instance for this key, reset to a fresh state for the new host; NULL if none. */
static Instance *reuse(const char *key, const fmi2CallbackFunctions *callbacks, fmi2Boolean loggingOn) {
    pthread_mutex_lock(&lock);
    Instance *inst = key ? unlink_from(&parked, key) : NULL;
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
    before_new_slave(inst);
    if (!reset || reset(inst->real) > fmi2Warning) {
        free_for_real(inst);
        return NULL;
    }
    after_new_slave(inst);
    inst->state = INSTANTIATED;
    inst->why[0] = '\0';
    set_time(inst, 0, 0.0);
    return inst;
}

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const fmi2CallbackFunctions *callbacks, fmi2Boolean visible,
                                     fmi2Boolean loggingOn) {
    fmi2Instantiate_t f = fmi2Instantiate_real();
    if (!callbacks) return NULL;
    if (!f) {
        if (callbacks->logger)
            callbacks->logger(callbacks->componentEnvironment, name ? name : "", fmi2Error, "logStatusError", "%s",
                              load_error[0] ? load_error : "pythonfmu-export.so has no fmi2Instantiate");
        return NULL;
    }
    const char *wrong = type != fmi2CoSimulation ? "this FMU has only the co-simulation interface (fmuType 1)"
                        : !name ? "instanceName is NULL" : !guid ? "fmuGUID is NULL"
                        : !resources ? "fmuResourceLocation is NULL" : NULL;
    char guid_here[128], why[2048], dir[PATH_MAX];
    char *xml = NULL;
    if (!wrong && !resource_folder(resources, dir, sizeof dir, why, sizeof why)) wrong = why;
    if (!wrong) xml = read_model_description(dir);
    if (xml && model_guid(xml, guid_here, sizeof guid_here) && strcmp(guid_here, guid) != 0) {
        snprintf(why, sizeof why, "fmuGUID %.100s is not the GUID of this FMU, %s", guid, guid_here);
        wrong = why;
    }
    if (!wrong && entry_module_missing(dir, why, sizeof why)) wrong = why;
    if (wrong) {
        free(xml);
        if (callbacks->logger)
            callbacks->logger(callbacks->componentEnvironment, name ? name : "", fmi2Error, "logStatusError",
                              "fmi2Instantiate: %s", wrong);
        return NULL;
    }
    keep_thread_state();
    depth++;                                          /* a free from the host's logger in here is deferred */
    char *key = make_key(guid, dir, name, visible);
    Instance *inst = reuse(key, callbacks, loggingOn);
    if (inst) {
        free(key);
    } else if ((inst = calloc(1, sizeof *inst))) {
        inst->key = key;
        inst->state = INSTANTIATED;
        snprintf(inst->name, sizeof inst->name, "%s", name);
        inst->logging_on = loggingOn != fmi2False;
        inst->host = *callbacks;
        inst->mine = *callbacks;
        inst->mine.logger = logger;
        inst->mine.componentEnvironment = inst;
        if (xml) read_variables(inst, xml);
        make_slots(inst);
        before_new_slave(inst);
        inst->real = f(name, type, guid, dir, &inst->mine, visible, fmi2True);   /* see 7. above */
        if (!inst->real) {
            free_record(inst);
            inst = NULL;
        } else {
            after_new_slave(inst);
        }
    } else {
        free(key);
    }
    free(xml);
    fmi2Component handle = NULL;
    if (inst) {
        pthread_mutex_lock(&lock);
        handle = inst->handle = new_handle();
        if (handle) {
            if (!inst->reusable && inst->key) inst->reusable = seen_before(inst->key);
            inst->next = instances;
            instances = inst;
        }
        pthread_mutex_unlock(&lock);
        if (!handle) {
            log_error(inst, "fmi2Instantiate: no address space is left for a new instance handle");
            free_for_real(inst);
        }
    }
    if (--depth == 0 && deferred) free_later();
    return handle;   /* the host's handle of our record; every call below finds the real one in it */
}

/* What becomes of an instance its host has freed, once no call is in progress on it: its live FMU
 * states are freed, and it is parked, forgotten (state fatal, see 5. above) or freed for real. */
static void dispose(Instance *inst) {
    memset(&inst->host, 0, sizeof inst->host);        /* nothing reaches the old host from here on */
    free_states(inst);
    Instance *evicted = NULL;
    pthread_mutex_lock(&lock);
    if (inst->state == FATAL_STATE) {            /* see 5. above: kept, never freed nor reused */
        inst->next = forgotten;
        forgotten = inst;
    } else if (inst->reusable) {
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
    } else {
        evicted = inst;
    }
    pthread_mutex_unlock(&lock);
    while (evicted) {
        Instance *next = evicted->next;
        free_for_real(evicted);
        evicted = next;
    }
}

/* Wait until no call is in progress on inst (other threads'). The GIL, if this thread holds it (a
 * Python host calling through ctypes.PyDLL), is released meanwhile: those calls may need it. */
static void wait_idle(Instance *inst) {
    if (!__atomic_load_n(&inst->busy, __ATOMIC_SEQ_CST)) return;
    pthread_once(&py_once, py_lookup);
    void *saved = py.ensure && py.check && py.initialized() && py.check() ? py.save() : NULL;
    const struct timespec pause = {0, 200000};       /* 0.2 ms */
    while (__atomic_load_n(&inst->busy, __ATOMIC_SEQ_CST)) nanosleep(&pause, NULL);
    if (saved) py.restore(saved);
}

/* Dispose of the instances this thread freed from inside a call, now that its outermost call ended. */
static void free_later(void) {
    while (deferred) {
        Instance *inst = deferred;
        deferred = inst->next;
        inst->next = NULL;
        wait_idle(inst);
        dispose(inst);
    }
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;                                   /* nothing to free, as free(NULL) */
    keep_thread_state();
    pthread_mutex_lock(&lock);
    Instance *inst = NULL;
    for (Instance **p = &instances; *p; p = &(*p)->next) {   /* compares handles only */
        if ((*p)->handle == c) {
            inst = *p;
            *p = inst->next;
            inst->next = NULL;
            break;
        }
    }
    pthread_mutex_unlock(&lock);
    if (!inst) {
        live(c, K_fmi2FreeInstance);                  /* says so on stderr */
        return;
    }
    if (depth > 0) {                                  /* inside a call of this thread: at its end */
        memset(&inst->host, 0, sizeof inst->host);
        inst->next = deferred;
        deferred = inst;
        return;
    }
    wait_idle(inst);
    dispose(inst);
}

/* One FMI call on the export library's instance, once begin() has found the instance and
 * allowed the call. Null arguments the standard requires are refused before the call; next is
 * the state a successful call leads to (0: it stays), checked as for finish(). */
#define CALL(fn, params, args, nulls, checked, next) EXPORT fmi2Status fn params { \
    BEGIN(K_##fn); \
    fn##_t f = fn##_real(); \
    if (!f) return missing(inst, K_##fn); \
    if (nulls) return fail(inst, K_##fn, "a required pointer argument is NULL"); \
    return finish(inst, K_##fn, f args, checked, next); }
#define CHECKED(fn, params, args, nulls, next) CALL(fn, params, args, nulls, 1, next)
#define FORWARD(fn, params, args, nulls, next) CALL(fn, params, args, nulls, 0, next)
#define R inst->real

/* Debug logging is the shim's filter (7. above): the export library always logs. */
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    BEGIN(K_fmi2SetDebugLogging);
    if (n && !cat) return fail(inst, K_fmi2SetDebugLogging, "a required pointer argument is NULL");
    inst->logging_on = on != fmi2False;
    return set_categories(inst, n, cat) ? fmi2OK : fail(inst, K_fmi2SetDebugLogging, "out of memory");
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                                      fmi2Real t1) {
    BEGIN(K_fmi2SetupExperiment);
    fmi2SetupExperiment_t f = fmi2SetupExperiment_real();
    if (!f) return missing(inst, K_fmi2SetupExperiment);
    fmi2Status status = finish(inst, K_fmi2SetupExperiment, f(R, td, tol, t0, sd, t1), 1, 0);
    if (status <= fmi2Warning) set_time(inst, 1, t0);
    return status;
}
CHECKED(fmi2EnterInitializationMode, (fmi2Component c), (R), 0, INITIALIZATION_MODE)
CHECKED(fmi2ExitInitializationMode, (fmi2Component c), (R), 0, STEP_COMPLETE)
CHECKED(fmi2Terminate, (fmi2Component c), (R), 0, TERMINATED)

/* The export library's fmi2Reset makes a new Python slave: it gets the values (9. above) only if
 * the reset succeeded. */
EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN(K_fmi2Reset);
    fmi2Reset_t f = fmi2Reset_real();
    if (!f) return missing(inst, K_fmi2Reset);
    before_new_slave(inst);
    fmi2Status status = finish(inst, K_fmi2Reset, f(R), 1, INSTANTIATED);
    if (status <= fmi2Warning) {
        after_new_slave(inst);
        set_time(inst, 0, 0.0);
    }
    return status;
}

/* True if inst is in initialisation mode, a value was set since its Python slave last computed the
 * outputs and locals, and one of vr[0..n) of this kind (0 Real, 1 Integer, 2 Boolean) has the slot of
 * such a value: the get goes to Python, which computes them from the values set so far
 * (FmuShell._initial_values). Out of initialisation mode the mark is dropped: fmi2ExitInitializationMode
 * computed everything. */
static int computed(Instance *inst, int kind, const fmi2ValueReference vr[], size_t n) {
    if (inst->state != INITIALIZATION_MODE) return inst->stale = 0;
    for (size_t i = 0; i < n; i++) {
        int k = slot_at(inst, kind, vr[i]);
        if (k >= (int)inst->n_inputs && (size_t)k < inst->n_stepped) return 1;
    }
    return 0;
}

/* The status of a get the export library answered. In initialisation mode its Python slave (an
 * FmuShell) has computed the outputs and locals from the values set so far and pushed them into the
 * shared values: they are no longer stale. */
static fmi2Status from_python(Instance *inst, int call, fmi2Status status) {
    status = finish(inst, call, status, 1, 0);
    if (status <= fmi2Warning) inst->stale = 0;
    return status;
}

/* Real inputs and outputs from the shared values, without Python (9. above); the rest as before. */
EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    BEGIN(K_fmi2GetReal);
    fmi2GetReal_t f = fmi2GetReal_real();
    if (!f) return missing(inst, K_fmi2GetReal);
    if (n && (!vr || !v)) return fail(inst, K_fmi2GetReal, "a required pointer argument is NULL");
    if (!served(inst, 'R', vr, n, 0) || (inst->stale && computed(inst, 0, vr, n)))
        return from_python(inst, K_fmi2GetReal, f(R, vr, n, v));
    for (size_t i = 0; i < n; i++) v[i] = inst->values[inst->slot_of[0][vr[i]]];
    return fmi2OK;
}

/* True if every slot of vr[0..n) of this kind (1 Integer, 2 Boolean) holds a value of its type: a
 * whole number within int32 (0 or 1 for a Boolean). A value Python could not push is nan there. */
static int whole_values(const Instance *inst, int kind, const fmi2ValueReference vr[], size_t n) {
    for (size_t i = 0; i < n; i++) {
        double x = inst->values[inst->slot_of[kind][vr[i]]];
        if (!(x >= -2147483648.0 && x <= 2147483647.0 && x == (double)(long)x)) return 0;
    }
    return 1;
}

/* Integer and Boolean variables from the shared values, without Python (9. above); the rest, and
 * a slot without a value of the type, as before. */
#define DISCRETE_GETTER(fn, T, type, kind, convert) \
EXPORT fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t n, T v[]) { \
    BEGIN(K_##fn); \
    fn##_t f = fn##_real(); \
    if (!f) return missing(inst, K_##fn); \
    if (n && (!vr || !v)) return fail(inst, K_##fn, "a required pointer argument is NULL"); \
    if (!served(inst, type, vr, n, 0) || !whole_values(inst, kind, vr, n) || \
        (inst->stale && computed(inst, kind, vr, n))) \
        return from_python(inst, K_##fn, f(R, vr, n, v)); \
    for (size_t i = 0; i < n; i++) { \
        double x = inst->values[inst->slot_of[kind][vr[i]]]; \
        v[i] = convert; \
    } \
    return fmi2OK; }
DISCRETE_GETTER(fmi2GetInteger, fmi2Integer, 'I', 1, (fmi2Integer)x)
DISCRETE_GETTER(fmi2GetBoolean, fmi2Boolean, 'B', 2, x != 0.0 ? fmi2True : fmi2False)
CHECKED(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (R, vr, n, v),
        n && (!vr || !v), 0)
FORWARD(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                       const fmi2ValueReference z[], size_t nz, const fmi2Real dz[], fmi2Real dv[]),
        (R, u, nu, z, nz, dz, dv), 0, 0)
FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer order[], const fmi2Real v[]), (R, vr, n, order, v), 0, 0)
FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], fmi2Real v[]), (R, vr, n, order, v), 0, 0)
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    BEGIN(K_fmi2DoStep);
    fmi2DoStep_t f = fmi2DoStep_real();
    if (!f) return missing(inst, K_fmi2DoStep);
    fmi2Status status = inst->step_fn ? direct_step(inst, t, h) : f(R, t, h, noSetPrior);   /* 12. above */
    if (status == fmi2Discard && inst->worst >= fmi2Error) status = fmi2Error;   /* the model's error: 1. above */
    status = finish(inst, K_fmi2DoStep, status, 0, STEP_COMPLETE);
    if (status <= fmi2Warning) set_time(inst, 1, t + h);
    return status;
}
FORWARD(fmi2CancelStep, (fmi2Component c), (R), 0, STEP_CANCELED)

/* 11. Status calls. The export library answers every fmi2Get*Status with fmi2Error ("FMI function not
 * supported"), which would put the instance into state error; the shim answers them itself.
 * fmi2GetRealStatus(fmi2LastSuccessfulTime): the end of the last step that succeeded (the start
 * time before the first; after fmi2SetFMUstate the time of the FMU state). fmi2GetBooleanStatus(
 * fmi2Terminated): fmi2False, the FMU never asks to end the simulation. Every other kind is
 * fmi2Discard with a message: doStep is never pending here (fmi2DoStepStatus, fmi2PendingStatus),
 * and FMI 2.0 defines no Integer status. The state rules of rules[] come first. */
static const char *const KIND[] = {"fmi2DoStepStatus", "fmi2PendingStatus", "fmi2LastSuccessfulTime",
                                   "fmi2Terminated"};

static fmi2Status status_kind(Instance *inst, int call, fmi2StatusKind k, int defined, const char *why) {
    if (defined) return fmi2OK;
    char text[600];
    if ((unsigned)k < 4)
        snprintf(text, sizeof text, "%s: %s %s", rules[call].name, KIND[k], why);
    else
        snprintf(text, sizeof text, "%s: %d is no fmi2StatusKind", rules[call].name, (int)k);
    if (inst->host.logger)
        inst->host.logger(inst->host.componentEnvironment, inst->name, fmi2Discard, "logStatusDiscard", "%s", text);
    return fmi2Discard;
}

#define NOT_HERE "is not available from this function (FMI 2.0, section 4.2.3)"
#define NEVER_PENDING "is defined only while fmi2DoStep is pending, which it never is in this FMU"

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    BEGIN(K_fmi2GetStatus);
    if (!v) return fail(inst, K_fmi2GetStatus, "a required pointer argument is NULL");
    return status_kind(inst, K_fmi2GetStatus, k, 0, k == fmi2DoStepStatus ? NEVER_PENDING : NOT_HERE);
}

EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    BEGIN(K_fmi2GetRealStatus);
    if (!v) return fail(inst, K_fmi2GetRealStatus, "a required pointer argument is NULL");
    int known = k == fmi2LastSuccessfulTime && inst->time_known;
    if (known) *v = inst->last_time;
    return status_kind(inst, K_fmi2GetRealStatus, k, known, k == fmi2LastSuccessfulTime ?
                       "is not known: the FMU state set last did not say its time" : NOT_HERE);
}

EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    BEGIN(K_fmi2GetIntegerStatus);
    if (!v) return fail(inst, K_fmi2GetIntegerStatus, "a required pointer argument is NULL");
    return status_kind(inst, K_fmi2GetIntegerStatus, k, 0, NOT_HERE);
}

EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    BEGIN(K_fmi2GetBooleanStatus);
    if (!v) return fail(inst, K_fmi2GetBooleanStatus, "a required pointer argument is NULL");
    if (k == fmi2Terminated) *v = fmi2False;
    return status_kind(inst, K_fmi2GetBooleanStatus, k, k == fmi2Terminated, NOT_HERE);
}

EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    BEGIN(K_fmi2GetStringStatus);
    if (!v) return fail(inst, K_fmi2GetStringStatus, "a required pointer argument is NULL");
    return status_kind(inst, K_fmi2GetStringStatus, k, 0, k == fmi2PendingStatus ? NEVER_PENDING : NOT_HERE);
}

/* --- setting variables ---------------------------------------------------------------------- */

/* Why the host may not set v in the current state: 0 if it may, else 1 (an output), 2 (a
 * fixed parameter after initialisation) or 3 (another reason). FMI 2.0, the conditions of the
 * table of section 4.2.4: before fmi2ExitInitializationMode parameters and inputs, and other
 * variables not constant whose initial is exact (or approx while instantiated); in state
 * stepComplete inputs and tunable parameters. Outputs never: the FMU computes them. */
static int refused_variable(const Instance *inst, const Variable *v) {
    int before_init = inst->state & (INSTANTIATED | INITIALIZATION_MODE);
    if (v->causality == OUTPUT) return 1;
    if (v->variability == CONSTANT) return 3;
    if (v->causality == INPUT) return 0;
    if (v->causality == PARAMETER) return before_init || v->variability == TUNABLE ? 0 : 2;
    if (inst->state == INSTANTIATED && (v->initial == EXACT || v->initial == APPROX)) return 0;
    if (inst->state == INITIALIZATION_MODE && v->initial == EXACT) return 0;
    return 3;
}

/* Append ", name" (or "name" first) to a list, as far as it fits. */
static void list_append(char *list, size_t cap, const char *name) {
    size_t n = strlen(list);
    snprintf(list + n, cap - n, "%s%s", n ? ", " : "", name);
}

/* 1 if the host may set every variable of vr[0..n) of this type now; else 0 after refusing
 * the call with the variables and the reason. Value references the model description does not
 * have are left to the FMU. */
static int settable(Instance *inst, int call, char type, const fmi2ValueReference vr[], size_t n) {
    char lists[4][400] = {"", "", "", ""};
    if (inst->state == INITIALIZATION_MODE) inst->stale = 1;
    int refused = 0;
    for (size_t i = 0; i < n; i++) {
        const Variable *v = variable(inst, type, vr[i]);
        int why = v ? refused_variable(inst, v) : 0;
        if (why) list_append(lists[why], sizeof lists[why], v->name);
        refused |= why;
    }
    if (!refused) return 1;
    char what[1024] = "";
    if (lists[1][0])
        snprintf(what, sizeof what, "outputs %s are computed by the FMU: the host cannot set them", lists[1]);
    if (lists[2][0])
        snprintf(what + strlen(what), sizeof what - strlen(what), "%sparameters %s are fixed after initialisation: "
                 "set them before fmi2ExitInitializationMode", what[0] ? "; " : "", lists[2]);
    if (lists[3][0])
        snprintf(what + strlen(what), sizeof what - strlen(what), "%svariables %s cannot be set in state %s",
                 what[0] ? "; " : "", lists[3], state_name(inst->state));
    fail(inst, call, "%s", what);
    return 0;
}

#define SETTER(fn, T, type) EXPORT fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t n, \
                                                 const T v[]) { \
    BEGIN(K_##fn); \
    fn##_t f = fn##_real(); \
    if (!f) return missing(inst, K_##fn); \
    if (n && (!vr || !v)) return fail(inst, K_##fn, "a required pointer argument is NULL"); \
    if (!settable(inst, K_##fn, type, vr, n)) return fmi2Error; \
    return finish(inst, K_##fn, f(R, vr, n, v), 1, 0); }

/* Real inputs into the shared values, without Python (9. above); the rest as before. The
 * refusals of settable() cannot concern an input in a state where fmi2SetReal is allowed. */
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    BEGIN(K_fmi2SetReal);
    fmi2SetReal_t f = fmi2SetReal_real();
    if (!f) return missing(inst, K_fmi2SetReal);
    if (n && (!vr || !v)) return fail(inst, K_fmi2SetReal, "a required pointer argument is NULL");
    if (served(inst, 'R', vr, n, 1)) {
        for (size_t i = 0; i < n; i++) inst->values[inst->slot_of[0][vr[i]]] = v[i];
        if (inst->state == INITIALIZATION_MODE) inst->stale = 1;
        return fmi2OK;
    }
    if (!settable(inst, K_fmi2SetReal, 'R', vr, n)) return fmi2Error;
    return finish(inst, K_fmi2SetReal, f(R, vr, n, v), 1, 0);
}

SETTER(fmi2SetInteger, fmi2Integer, 'I')
SETTER(fmi2SetBoolean, fmi2Boolean, 'B')

/* The offset of the first byte of s that is not part of strict UTF-8 (no overlong forms, no
 * surrogates, at most U+10FFFF: what Python decodes), -1 if all of s is UTF-8. */
static long not_utf8(const char *text) {
    const unsigned char *s = (const unsigned char *)text;
    for (long i = 0; s[i];) {
        unsigned c = s[i];
        int n = c < 0x80 ? 0 : (c & 0xE0) == 0xC0 ? 1 : (c & 0xF0) == 0xE0 ? 2 : (c & 0xF8) == 0xF0 ? 3 : -1;
        if (n < 0 || c == 0xC0 || c == 0xC1 || c > 0xF4) return i;
        unsigned code = n ? c & (0x3F >> n) : c;
        for (int k = 1; k <= n; k++) {
            if ((s[i + k] & 0xC0) != 0x80) return i;
            code = code << 6 | (s[i + k] & 0x3F);
        }
        if ((n == 2 && (code < 0x800 || (code >= 0xD800 && code <= 0xDFFF))) || (n == 3 && (code < 0x10000 ||
            code > 0x10FFFF)))
            return i;
        i += n + 1;
    }
    return -1;
}

/* A String value must be UTF-8 text: the export library makes a Python str of it, and bytes that are
 * not UTF-8 raised into it (fmi2Fatal, with a message about something else). */
EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    BEGIN(K_fmi2SetString);
    fmi2SetString_t f = fmi2SetString_real();
    if (!f) return missing(inst, K_fmi2SetString);
    if (n && (!vr || !v)) return fail(inst, K_fmi2SetString, "a required pointer argument is NULL");
    if (!settable(inst, K_fmi2SetString, 'S', vr, n)) return fmi2Error;
    for (size_t i = 0; i < n; i++) {
        const Variable *var = variable(inst, 'S', vr[i]);
        char what[64];
        snprintf(what, sizeof what, "value reference %u", vr[i]);
        long at = v[i] ? not_utf8(v[i]) : -1;
        if (!v[i])
            return fail(inst, K_fmi2SetString, "the value of %s is NULL: give a string", var ? var->name : what);
        if (at >= 0)
            return fail(inst, K_fmi2SetString, "the value of %s is not UTF-8 text (byte 0x%02x at offset %ld): give "
                        "UTF-8", var ? var->name : what, (unsigned char)v[i][at], at);
    }
    return finish(inst, K_fmi2SetString, f(R, vr, n, v), 1, 0);
}

/* --- FMU states ----------------------------------------------------------------------------- */

/* The time of an FMU state of an FmuShell (its "_t", where the next step starts) into *t; 0 if unknown. */
static int state_time(Instance *inst, fmi2FMUstate state, double *t) {
    if (!inst->shared || !python_ready()) return 0;
    int gil = py.ensure();
    PyRef value = api.dict_get_string((PyRef)state, "_t");
    double got = value ? api.as_double(value) : 0.0;
    int known = value && !api.error();
    if (known) *t = got;
    api.clear();
    py.release(gil);
    return known;
}

/* Why FmuShell refused deserialised bytes, into why ("" if it did not): its _fmu_state_from_bytes
 * gives a dict with only the key "_refused" and the reason (fmu_runtime/fmu_base.py), and the export
 * library's fmi2FMUstate is that Python object. Asked only of a slave that took the shared values
 * (an FmuShell); a class method cannot log, so the shim says it. */
static void refused_state(Instance *inst, fmi2FMUstate state, char *why, size_t cap) {
    if (!inst->shared || !python_ready()) return;
    int gil = py.ensure();
    PyRef reason = api.dict_get_string((PyRef)state, "_refused");
    const char *text = reason ? api.utf8(reason) : NULL;
    if (text) copy_text(why, cap, text[0] ? text : "refused by the FMU");
    api.clear();
    py.release(gil);
}


/* The link to the live FMU state s of inst; NULL if s is not one (it is only compared). */
static Saved **saved_state(Instance *inst, fmi2FMUstate s) {
    for (Saved **p = &inst->saved; *p; p = &(*p)->next)
        if ((*p)->state == s) return p;
    return NULL;
}

static fmi2Status not_live(Instance *inst, int call, fmi2FMUstate s) {
    return fail(inst, call, "the FMU state %p is not a live FMU state of this instance (freed by fmi2FreeFMUstate, "
                "or not made by its fmi2GetFMUstate or fmi2DeSerializeFMUstate)", s);
}

/* Hand the new FMU state fresh, taken in call-order state taken_in, to the host in *s. A live
 * state in *s is the host's old one to be replaced (FMI 2.0: fmi2GetFMUstate may reuse it):
 * it is freed; any other value in *s is overwritten unread. */
static fmi2Status hand_out(Instance *inst, int call, fmi2FMUstate fresh, int taken_in, fmi2FMUstate *s) {
    Saved *record = malloc(sizeof *record);
    if (!record) {
        if (fmi2FreeFMUstate_real()) fmi2FreeFMUstate_real()(R, &fresh);
        return fail(inst, call, "out of memory");
    }
    Saved **old = *s ? saved_state(inst, *s) : NULL;
    if (old) {
        Saved *gone = *old;
        *old = gone->next;
        if (fmi2FreeFMUstate_real()) fmi2FreeFMUstate_real()(R, &gone->state);
        free(gone);
    }
    *record = (Saved){.state = fresh, .taken_in = taken_in, .next = inst->saved};
    inst->saved = record;
    *s = fresh;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    BEGIN(K_fmi2GetFMUstate);
    fmi2GetFMUstate_t f = fmi2GetFMUstate_real();
    if (!f) return missing(inst, K_fmi2GetFMUstate);
    if (!s) return fail(inst, K_fmi2GetFMUstate, "a required pointer argument is NULL");
    fmi2FMUstate fresh = NULL;
    int taken_in = inst->state;
    fmi2Status status = finish(inst, K_fmi2GetFMUstate, f(R, &fresh), 1, 0);
    if (status > fmi2Warning) {                     /* a state the host must not use: never handed out */
        if (fresh && fmi2FreeFMUstate_real()) fmi2FreeFMUstate_real()(R, &fresh);
        return status;
    }
    fmi2Status handed = hand_out(inst, K_fmi2GetFMUstate, fresh, taken_in, s);
    return handed != fmi2OK ? handed : status;
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    BEGIN(K_fmi2SetFMUstate);
    fmi2SetFMUstate_t f = fmi2SetFMUstate_real();
    if (!f) return missing(inst, K_fmi2SetFMUstate);
    if (!s) return fail(inst, K_fmi2SetFMUstate, "a required pointer argument is NULL");
    Saved **saved = saved_state(inst, s);
    if (!saved) return not_live(inst, K_fmi2SetFMUstate, s);
    fmi2Status status = finish(inst, K_fmi2SetFMUstate, f(R, s), 1, (*saved)->taken_in);
    if (status <= fmi2Warning) {
        double t = 0.0;
        int known = state_time(inst, s, &t);
        set_time(inst, known, t);
    }
    return status;
}

/* FMI 2.0: a NULL FMU state (or pointer to it) is ignored; *s is NULL afterwards. */
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    BEGIN(K_fmi2FreeFMUstate);
    fmi2FreeFMUstate_t f = fmi2FreeFMUstate_real();
    if (!f) return missing(inst, K_fmi2FreeFMUstate);
    if (!s || !*s) return fmi2OK;
    Saved **saved = saved_state(inst, *s);
    if (!saved) return not_live(inst, K_fmi2FreeFMUstate, *s);
    Saved *gone = *saved;
    *saved = gone->next;
    free(gone);
    fmi2Status status = finish(inst, K_fmi2FreeFMUstate, f(R, s), 0, 0);
    *s = NULL;
    return status;
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    BEGIN(K_fmi2SerializedFMUstateSize);
    fmi2SerializedFMUstateSize_t f = fmi2SerializedFMUstateSize_real();
    if (!f) return missing(inst, K_fmi2SerializedFMUstateSize);
    if (!s || !n) return fail(inst, K_fmi2SerializedFMUstateSize, "a required pointer argument is NULL");
    if (!saved_state(inst, s)) return not_live(inst, K_fmi2SerializedFMUstateSize, s);
    return finish(inst, K_fmi2SerializedFMUstateSize, f(R, s, n), 1, 0);
}

/* The export library copies as many bytes as the host says its buffer holds, from a serialised
 * state of its own length: a smaller buffer would get a truncated state, a larger one bytes from
 * beyond. So the shim asks the length first and passes exactly that. */
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    BEGIN(K_fmi2SerializeFMUstate);
    fmi2SerializeFMUstate_t f = fmi2SerializeFMUstate_real();
    fmi2SerializedFMUstateSize_t size_of = fmi2SerializedFMUstateSize_real();
    if (!f || !size_of) return missing(inst, K_fmi2SerializeFMUstate);
    if (!s || (n && !b)) return fail(inst, K_fmi2SerializeFMUstate, "a required pointer argument is NULL");
    if (!saved_state(inst, s)) return not_live(inst, K_fmi2SerializeFMUstate, s);
    size_t need = 0;
    fmi2Status status = finish(inst, K_fmi2SerializeFMUstate, size_of(R, s, &need), 1, 0);
    if (status > fmi2Warning) return status;
    if (n < need)
        return fail(inst, K_fmi2SerializeFMUstate, "the buffer holds %zu bytes, the serialised FMU state needs %zu "
                    "(fmi2SerializedFMUstateSize)", n, need);
    return finish(inst, K_fmi2SerializeFMUstate, f(R, s, b, need), 1, 0);
}

/* Whether serialised FMU state bytes say that the instance was initialised. fmu_runtime/fmu_base.py
 * writes them (pythonfmu's json.dumps of the state's dict): a top-level key "_initialized" whose
 * value is true. A quote preceded by a backslash is inside a string value, not a key. */
static int serialised_initialized(const fmi2Byte *b, size_t n) {
    static const char key[] = "\"_initialized\"";
    const size_t k = sizeof key - 1;
    for (size_t i = 0; i + k <= n; i++) {
        if (memcmp(b + i, key, k) != 0 || (i && b[i - 1] == '\\')) continue;
        size_t j = i + k;
        while (j < n && isspace((unsigned char)b[j])) j++;
        if (j >= n || b[j] != ':') continue;
        for (j++; j < n && isspace((unsigned char)b[j]); j++) {}
        return j + 4 <= n && memcmp(b + j, "true", 4) == 0;
    }
    return 0;
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    BEGIN(K_fmi2DeSerializeFMUstate);
    fmi2DeSerializeFMUstate_t f = fmi2DeSerializeFMUstate_real();
    if (!f) return missing(inst, K_fmi2DeSerializeFMUstate);
    if (!s || (n && !b)) return fail(inst, K_fmi2DeSerializeFMUstate, "a required pointer argument is NULL");
    fmi2FMUstate fresh = NULL;
    fmi2Status status = finish(inst, K_fmi2DeSerializeFMUstate, f(R, b, n, &fresh), 1, 0);
    char refused[1024] = "";
    if (status <= fmi2Warning && fresh) refused_state(inst, fresh, refused, sizeof refused);
    if (status > fmi2Warning || refused[0]) {
        if (fresh && fmi2FreeFMUstate_real()) fmi2FreeFMUstate_real()(R, &fresh);
        return refused[0] ? fail(inst, K_fmi2DeSerializeFMUstate, "the bytes are %s", refused) : status;
    }
    int taken_in = n && serialised_initialized(b, n) ? STEP_COMPLETE : INSTANTIATED;
    fmi2Status handed = hand_out(inst, K_fmi2DeSerializeFMUstate, fresh, taken_in, s);
    return handed != fmi2OK ? handed : status;
}
