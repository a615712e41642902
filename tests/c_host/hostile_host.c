/*
 * A C host that does what the FMI 2.0 standard forbids or leaves open, to show that the FMU answers
 * with a status and a message and never crashes its host (tests/test_c_host_hostile.py).
 *
 *   hostile_host FMU_DIR MODEL_IDENTIFIER GUID SCENARIO [ARG...]
 *
 *   instantiate LOCATION...     fmi2Instantiate with each fmuResourceLocation; a handle is then
 *                               initialised and stepped once (0.1 ms): "LOCATION -> ok S S S S" (the
 *                               statuses of fmi2SetupExperiment, Enter-, ExitInitializationMode and
 *                               fmi2DoStep) or "LOCATION -> null"
 *   setters LOCATION T:VR...    each variable (T: R, I, B or S) set in state instantiated and after
 *                               initialisation, each in a fresh instance: "T:VR STATE -> S"
 *   stale N LOCATION IN OUT     N cycles of fmi2Instantiate and fmi2FreeInstance of one instance name,
 *                               then calls on every freed handle while that name is live again
 *   free-in-logger LOCATION     fmi2FreeInstance from inside the logger, during a doStep that fails
 *                               and during a call the shim refuses
 *   free-while-stepping LOCATION ROUNDS  fmi2FreeInstance on the main thread while a second thread
 *                               is in a doStep of the same instance (held there by its logger)
 *   status LOCATION BADVR       fmi2Get*Status in every state: "STATE: S S S S S time T terminated B"
 *   setstring LOCATION VR       fmi2SetString with bytes that are not UTF-8, and with a NULL value
 *   deserialize LOCATION FILE...  fmi2DeSerializeFMUstate of each file's bytes, then fmi2SetFMUstate
 *                               and fmi2DoStep: "FILE -> S S S"
 *
 * Every line goes to stdout, each message the logger gets as "log S MESSAGE". Exit 0 if the scenario
 * ran to its end, 2 on bad usage. Build: gcc -O2 -Wall -o hostile_host hostile_host.c -ldl -lpthread
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <semaphore.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2_host.h"

typedef fmi2Status (*GetStatusT)(fmi2Component, int, void *);
typedef fmi2Status (*SerializeT)(fmi2Component, void *, char *, size_t);
typedef fmi2Status (*DeSerializeT)(fmi2Component, const char *, size_t, void **);
typedef fmi2Status (*SetStateT)(fmi2Component, void *);
typedef fmi2Status (*GetIntT)(fmi2Component, const fmi2ValueReference *, size_t, int *);

static struct {
    Instantiate instantiate;
    SetupExperiment setup;
    NoArg enter, exit_init, terminate, reset;
    FreeInstance free_instance;
    SetReal set_real;
    GetReal get_real;
    SetInt set_integer, set_boolean;
    SetString set_string;
    GetIntT get_integer;
    DoStep do_step;
    GetStatusT status[5];
    DeSerializeT deserialize;
    SetStateT set_state;
} F;

static const char *guid;
static fmi2Component victim = NULL;     /* freed by the logger at its next message, if set */
static sem_t inside, freeing;
static int hold_in_logger = 0;          /* free-while-stepping: the logger waits for the free */
static volatile int logger_returned = 0;
static pthread_mutex_t out = PTHREAD_MUTEX_INITIALIZER;

static void say(const char *format, ...)
{
    va_list args;
    pthread_mutex_lock(&out);
    va_start(args, format);
    vprintf(format, args);
    va_end(args);
    putchar('\n');
    fflush(stdout);
    pthread_mutex_unlock(&out);
}

static void logger(void *env, const char *instance, fmi2Status status, const char *category,
                   const char *message, ...)
{
    char text[4096];
    va_list args;
    (void)env;
    (void)instance;
    (void)category;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "(NULL)", args);
    va_end(args);
    for (char *p = text; *p; p++)
        if (*p == '\n') *p = ' ';
    say("log %d %s", status, text);
    if (victim) {
        fmi2Component c = victim;
        victim = NULL;
        F.free_instance(c);
        say("freed in the logger");
    }
    if (hold_in_logger) {
        hold_in_logger = 0;
        sem_post(&inside);
        sem_wait(&freeing);
        /* the free has been called (or is about to be): stay in the call a little longer, so that it
         * comes while this doStep is in progress; the outcome checked does not depend on how long */
        struct timespec pause = {0, 100 * 1000 * 1000};
        nanosleep(&pause, NULL);
        logger_returned = 1;
    }
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void *symbol(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "hostile_host: %s not found: %s\n", name, dlerror());
        exit(1);
    }
    return f;
}

static fmi2Component make(const char *name, const char *location)
{
    return F.instantiate(name, 1, guid, location, &callbacks, 0, 0);
}

/* Setup, initialisation and one step of 0.1 ms: their statuses into s[0..4). */
static void initialise(fmi2Component c, int s[4], int step)
{
    s[0] = F.setup(c, 0, 0.0, 0.0, 0, 0.0);
    s[1] = F.enter(c);
    s[2] = F.exit_init(c);
    s[3] = step ? F.do_step(c, 0.0, 1e-4, 1) : 0;
}

static int instantiate_each(int argc, char **argv)
{
    for (int i = 0; i < argc; i++) {
        fmi2Component c = make("hostile", argv[i]);
        if (!c) {
            say("%s -> null", argv[i]);
            continue;
        }
        int s[4];
        initialise(c, s, 1);
        say("%s -> ok %d %d %d %d", argv[i], s[0], s[1], s[2], s[3]);
        F.terminate(c);
        F.free_instance(c);
    }
    return 0;
}

static int set_one(fmi2Component c, char type, fmi2ValueReference vr)
{
    double real = 0.25;
    int integer = 1;
    const char *text = "text";
    switch (type) {
    case 'R': return F.set_real(c, &vr, 1, &real);
    case 'I': return F.set_integer(c, &vr, 1, &integer);
    case 'B': return F.set_boolean(c, &vr, 1, &integer);
    default: return F.set_string(c, &vr, 1, &text);
    }
}

static int setters(const char *location, int argc, char **argv)
{
    for (int i = 0; i < argc; i++) {
        char type = argv[i][0];
        fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i] + 2, NULL, 10);
        if (!strchr("RIBS", type) || argv[i][1] != ':') {
            fprintf(stderr, "hostile_host: bad variable %s (T:VR, T one of R I B S)\n", argv[i]);
            return 2;
        }
        for (int after_init = 0; after_init < 2; after_init++) {
            char name[64];
            snprintf(name, sizeof name, "setter%d_%d", i, after_init);
            fmi2Component c = make(name, location);
            if (!c) {
                say("%s -> null", argv[i]);
                return 0;
            }
            int s[4];
            if (after_init) initialise(c, s, 0);
            say("%s %s -> %d", argv[i], after_init ? "stepComplete" : "instantiated", set_one(c, type, vr));
            F.free_instance(c);
        }
    }
    return 0;
}

#define MAX_CYCLES 1000

static int stale(int n, const char *location, fmi2ValueReference in, fmi2ValueReference out_vr)
{
    static fmi2Component freed[MAX_CYCLES];
    if (n < 1 || n > MAX_CYCLES) {
        fprintf(stderr, "hostile_host: N from 1 to %d\n", MAX_CYCLES);
        return 2;
    }
    int s[4];
    for (int k = 0; k < n; k++) {
        fmi2Component c = make("cycled", location);
        if (!c) {
            say("cycle %d -> null", k);
            return 0;
        }
        initialise(c, s, 0);
        freed[k] = c;
        F.free_instance(c);
    }
    fmi2Component live = make("cycled", location);
    initialise(live, s, 0);
    double half = 0.5, nine = 9.0, got = -1.0;
    F.set_real(live, &in, 1, &half);
    int distinct = 0, is_live = 0, answered = 0;
    for (int k = 0; k < n; k++) {
        int seen = 0;
        for (int j = 0; j < k && !seen; j++) seen = freed[j] == freed[k];
        distinct += !seen;
        is_live += freed[k] == live;
    }
    for (int k = 0; k < n; k++) {
        double y;
        answered += F.set_real(freed[k], &in, 1, &nine) < 3;
        answered += F.get_real(freed[k], &out_vr, 1, &y) < 3;
        answered += F.do_step(freed[k], 0.0, 1e-4, 1) < 3;
    }
    int live_get = F.get_real(live, &in, 1, &got);
    say("distinct %d of %d; the live handle among the freed %d; calls on freed handles answered %d of %d",
        distinct, n, is_live, answered, 3 * n);
    say("live input %.17g (status %d); live doStep %d", got, live_get, F.do_step(live, 0.0, 1e-4, 1));
    F.free_instance(live);
    return 0;
}

static int free_in_logger(const char *location)
{
    int s[4];
    fmi2Component c = make("freed_in_logger", location);
    initialise(c, s, 0);
    victim = c;
    say("failing doStep -> %d", F.do_step(c, 0.0, -1.0, 1));     /* a step < 0: fmi2Discard and a message */
    say("doStep on the freed handle -> %d", F.do_step(c, 0.0, 1e-4, 1));
    c = make("freed_in_logger", location);
    initialise(c, s, 1);
    say("instantiated again -> %d %d %d %d", s[0], s[1], s[2], s[3]);
    F.free_instance(c);

    c = make("refused_call", location);                          /* the shim's own refusal logs */
    victim = c;
    say("doStep before initialisation -> %d", F.do_step(c, 0.0, 1e-4, 1));
    say("setup on the freed handle -> %d", F.setup(c, 0, 0.0, 0.0, 0, 0.0));
    return 0;
}

static void *failing_step(void *c)
{
    int status = F.do_step(c, 0.0, -1.0, 1);
    say("doStep on the second thread returned %d", status);
    return NULL;
}

static int free_while_stepping(const char *location, int rounds)
{
    int s[4];
    sem_init(&inside, 0, 0);
    sem_init(&freeing, 0, 0);
    for (int round = 0; round < rounds; round++) {
        fmi2Component c = make("stepping", location);
        initialise(c, s, 0);
        logger_returned = 0;
        hold_in_logger = 1;
        pthread_t thread;
        pthread_create(&thread, NULL, failing_step, c);
        sem_wait(&inside);
        sem_post(&freeing);
        F.free_instance(c);
        say("freed; the doStep in progress had left the logger: %s", logger_returned ? "yes" : "no");
        pthread_join(thread, NULL);
        say("a call on the freed handle -> %d", F.do_step(c, 0.0, 1e-4, 1));
    }
    return 0;
}

static void statuses(fmi2Component c, const char *state)
{
    int st = -1, integer = -1, boolean = -1;
    double real = -1.0;
    const char *text = "unset";
    int r[5] = {F.status[0](c, 0 /* fmi2DoStepStatus */, &st), F.status[1](c, 2 /* fmi2LastSuccessfulTime */, &real),
                F.status[2](c, 0, &integer), F.status[3](c, 3 /* fmi2Terminated */, &boolean),
                F.status[4](c, 1 /* fmi2PendingStatus */, &text)};
    say("%s: %d %d %d %d %d time %g terminated %d", state, r[0], r[1], r[2], r[3], r[4], real, boolean);
}

static int status(const char *location, fmi2ValueReference bad)
{
    fmi2Component c = make("status", location);
    statuses(c, "instantiated");
    F.setup(c, 0, 0.0, 0.0, 0, 0.0);
    F.enter(c);
    statuses(c, "initializationMode");
    F.exit_init(c);
    statuses(c, "stepComplete");
    say("doStep -> %d", F.do_step(c, 0.0, 1e-4, 1));
    statuses(c, "stepComplete after a step");
    say("failing doStep -> %d", F.do_step(c, 1e-4, -1.0, 1));
    statuses(c, "stepFailed");
    say("terminate -> %d", F.terminate(c));
    statuses(c, "terminated");
    say("reset -> %d", F.reset(c));
    int s[4], value;
    initialise(c, s, 1);
    say("getInteger of a value reference that is no Integer -> %d", F.get_integer(c, &bad, 1, &value));
    statuses(c, "error");
    F.free_instance(c);
    return 0;
}

static int setstring(const char *location, fmi2ValueReference vr)
{
    const char *bad = "caf\xe9 \xff";
    const char *none = NULL, *good = "caf\xc3\xa9";
    const char *values[][1] = {{bad}, {none}, {good}};
    const char *what[] = {"not UTF-8", "NULL", "UTF-8"};
    for (int i = 0; i < 3; i++) {
        char name[32];
        snprintf(name, sizeof name, "string%d", i);
        fmi2Component c = make(name, location);
        F.setup(c, 0, 0.0, 0.0, 0, 0.0);
        F.enter(c);
        say("%s -> %d", what[i], F.set_string(c, &vr, 1, values[i]));
        F.free_instance(c);
    }
    return 0;
}

static int deserialize(const char *location, int argc, char **argv)
{
    for (int i = 0; i < argc; i++) {
        FILE *f = fopen(argv[i], "rb");
        if (!f) {
            fprintf(stderr, "hostile_host: cannot read %s\n", argv[i]);
            return 2;
        }
        static char bytes[1 << 20];
        size_t n = fread(bytes, 1, sizeof bytes, f);
        fclose(f);
        char name[32];
        snprintf(name, sizeof name, "state%d", i);
        fmi2Component c = make(name, location);
        int s[4];
        initialise(c, s, 0);
        void *state = NULL;
        int d = F.deserialize(c, bytes, n, &state);
        int set = state ? F.set_state(c, state) : -1;
        int step = F.do_step(c, 0.0, 1e-4, 1);
        say("%s -> %d %d %d", argv[i], d, set, step);
        F.free_instance(c);
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc < 6) {
        fprintf(stderr, "usage: hostile_host FMU_DIR MODEL_IDENTIFIER GUID SCENARIO ARG...\n");
        return 2;
    }
    char path[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    guid = argv[3];
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "hostile_host: cannot load %s: %s\n", path, dlerror());
        return 1;
    }
    F.instantiate = (Instantiate)symbol(lib, "fmi2Instantiate");
    F.setup = (SetupExperiment)symbol(lib, "fmi2SetupExperiment");
    F.enter = (NoArg)symbol(lib, "fmi2EnterInitializationMode");
    F.exit_init = (NoArg)symbol(lib, "fmi2ExitInitializationMode");
    F.terminate = (NoArg)symbol(lib, "fmi2Terminate");
    F.reset = (NoArg)symbol(lib, "fmi2Reset");
    F.free_instance = (FreeInstance)symbol(lib, "fmi2FreeInstance");
    F.set_real = (SetReal)symbol(lib, "fmi2SetReal");
    F.get_real = (GetReal)symbol(lib, "fmi2GetReal");
    F.set_integer = (SetInt)symbol(lib, "fmi2SetInteger");
    F.set_boolean = (SetInt)symbol(lib, "fmi2SetBoolean");
    F.set_string = (SetString)symbol(lib, "fmi2SetString");
    F.get_integer = (GetIntT)symbol(lib, "fmi2GetInteger");
    F.do_step = (DoStep)symbol(lib, "fmi2DoStep");
    const char *status_calls[] = {"fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus",
                                  "fmi2GetStringStatus"};
    for (int i = 0; i < 5; i++) F.status[i] = (GetStatusT)symbol(lib, status_calls[i]);
    F.deserialize = (DeSerializeT)symbol(lib, "fmi2DeSerializeFMUstate");
    F.set_state = (SetStateT)symbol(lib, "fmi2SetFMUstate");

    const char *scenario = argv[4];
    int rest = argc - 6;
    char **more = argv + 6;
    if (!strcmp(scenario, "instantiate")) return instantiate_each(argc - 5, argv + 5);
    if (!strcmp(scenario, "setters")) return setters(argv[5], rest, more);
    if (!strcmp(scenario, "stale") && rest == 3)
        return stale(atoi(argv[5]), more[0], (fmi2ValueReference)atoi(more[1]), (fmi2ValueReference)atoi(more[2]));
    if (!strcmp(scenario, "free-in-logger")) return free_in_logger(argv[5]);
    if (!strcmp(scenario, "free-while-stepping") && rest == 1) return free_while_stepping(argv[5], atoi(more[0]));
    if (!strcmp(scenario, "status") && rest == 1) return status(argv[5], (fmi2ValueReference)atoi(more[0]));
    if (!strcmp(scenario, "setstring") && rest == 1) return setstring(argv[5], (fmi2ValueReference)atoi(more[0]));
    if (!strcmp(scenario, "deserialize")) return deserialize(argv[5], rest, more);
    fprintf(stderr, "hostile_host: unknown scenario or arguments: %s\n", scenario);
    return 2;
}
