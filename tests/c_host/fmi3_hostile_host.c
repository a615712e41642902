/*
 * A C host, written against the FMI 3.0 headers, that does what FMI 3.0 forbids or leaves open, to
 * show that an FMI 3.0 build of a project FMU answers with fmi3Error and a message and never crashes
 * its host (tests/test_fmi3_hostile.py).
 *
 *   fmi3_hostile_host FMU_DIR MODEL_IDENTIFIER TOKEN SCENARIO [ARG...]
 *
 *   freed IN OUT            calls on a freed instance, fmi3FreeInstance twice, then a new instance
 *   null                    a NULL instance to every function class: "CALL -> S"
 *   threads IN OUT N        two instances stepped N times at once on two threads (inputs 1 and 2),
 *                           then the same steps of two more on the main thread: "NAME: S Y"
 *   state IN OUT            a freed FMU state used again, the state of another instance, a short
 *                           serialisation buffer and truncated bytes: "WHAT -> S"
 *   reload N                N rounds of dlopen, instantiate, step, free and dlclose of the FMU's
 *                           library, then the first round's handle used while a new instance is
 *                           live: "round K -> S S S S"
 *
 * IN and OUT are value references of a Float64 input and output. Every line goes to stdout, each
 * message the logger gets as "log S MESSAGE". Exit 0 if the scenario ran to its end, 2 on bad usage.
 * Build: gcc -O2 -Wall -Werror -I<fmpy>/c-code -o fmi3_hostile_host fmi3_hostile_host.c -ldl -lpthread
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

#define CALLS(X)                                                                                            \
    X(InstantiateCoSimulation) X(FreeInstance) X(SetDebugLogging) X(EnterInitializationMode)              \
    X(ExitInitializationMode) X(Terminate) X(Reset) X(GetFloat64) X(SetFloat64) X(GetInt32) X(SetInt32)   \
    X(GetBoolean) X(SetBoolean) X(GetString) X(SetString) X(GetFloat32) X(GetBinary) X(GetClock)          \
    X(DoStep) X(GetFMUState) X(SetFMUState) X(FreeFMUState) X(SerializedFMUStateSize)                     \
    X(SerializeFMUState) X(DeserializeFMUState) X(EnterEventMode) X(GetDirectionalDerivative)             \
    X(EnterConfigurationMode) X(GetIntervalDecimal) X(GetContinuousStates) X(GetOutputDerivatives)

#define FIELD(name) fmi3##name##TYPE *name;
static struct { CALLS(FIELD) } F;

static const char *dir, *id, *token;
static pthread_mutex_t out = PTHREAD_MUTEX_INITIALIZER;

static void say(const char *format, ...) __attribute__((format(printf, 1, 2)));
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

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env, (void)category;
    say("log %d %s", status, message ? message : "(NULL)");
}

static void *open_library(void)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", dir, id);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "fmi3_hostile_host: cannot load %s: %s\n", path, dlerror());
        exit(1);
    }
#define LOAD(name)                                                                                          \
    if (!(F.name = (fmi3##name##TYPE *)dlsym(lib, "fmi3" #name))) {                                         \
        fprintf(stderr, "fmi3_hostile_host: fmi3" #name " not found: %s\n", dlerror());                    \
        exit(1);                                                                                            \
    }
    CALLS(LOAD)
    return lib;
}

static fmi3Instance make(const char *name)
{
    char resources[4200];
    snprintf(resources, sizeof resources, "%s/resources/", dir);
    return F.InstantiateCoSimulation(name, token, resources, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0,
                                     NULL, logger, NULL);
}

static int initialise(fmi3Instance c)
{
    int s = F.EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0);
    int t = F.ExitInitializationMode(c);
    return s > t ? s : t;
}

static int step(fmi3Instance c, double t, double h)
{
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    return F.DoStep(c, t, h, fmi3True, &event, &terminate, &early, &last);
}

static int freed(fmi3ValueReference in, fmi3ValueReference outvr)
{
    fmi3Instance c = make("freed");
    say("initialise -> %d", initialise(c));
    F.FreeInstance(c);
    double one = 1.0, y = -1.0;
    fmi3FMUState state = NULL;
    say("set -> %d", F.SetFloat64(c, &in, 1, &one, 1));
    say("get -> %d", F.GetFloat64(c, &outvr, 1, &y, 1));
    say("doStep -> %d", step(c, 0.0, 1e-4));
    say("getFMUState -> %d", F.GetFMUState(c, &state));
    say("terminate -> %d", F.Terminate(c));
    F.FreeInstance(c);
    say("freed twice");
    fmi3Instance again = make("freed");
    int init = initialise(again), stepped = step(again, 0.0, 1e-4);
    say("new instance -> %s, %d %d", again == c ? "the freed handle" : "a new handle", init, stepped);
    say("the freed handle -> %d", step(c, 1e-4, 1e-4));
    say("the new one -> %d", step(again, 1e-4, 1e-4));
    F.FreeInstance(again);
    return 0;
}

static int null(void)
{
    fmi3Instance n = NULL;
    fmi3ValueReference vr = 0;
    double real = 0.0;
    fmi3Int32 integer = 0;
    fmi3Boolean boolean = fmi3False;
    fmi3String text = "x";
    fmi3Float32 single = 0.0f;
    size_t size = 0;
    fmi3Binary binary = NULL;
    fmi3Clock clock = fmi3False;
    fmi3FMUState state = NULL;
    fmi3Byte bytes[8] = {0};
    fmi3IntervalQualifier qualifier;
    fmi3Int32 order = 1;
    say("fmi3SetDebugLogging -> %d", F.SetDebugLogging(n, fmi3True, 0, NULL));
    say("fmi3EnterInitializationMode -> %d", F.EnterInitializationMode(n, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    say("fmi3ExitInitializationMode -> %d", F.ExitInitializationMode(n));
    say("fmi3Terminate -> %d", F.Terminate(n));
    say("fmi3Reset -> %d", F.Reset(n));
    say("fmi3GetFloat64 -> %d", F.GetFloat64(n, &vr, 1, &real, 1));
    say("fmi3SetFloat64 -> %d", F.SetFloat64(n, &vr, 1, &real, 1));
    say("fmi3GetInt32 -> %d", F.GetInt32(n, &vr, 1, &integer, 1));
    say("fmi3SetInt32 -> %d", F.SetInt32(n, &vr, 1, &integer, 1));
    say("fmi3GetBoolean -> %d", F.GetBoolean(n, &vr, 1, &boolean, 1));
    say("fmi3SetBoolean -> %d", F.SetBoolean(n, &vr, 1, &boolean, 1));
    say("fmi3GetString -> %d", F.GetString(n, &vr, 1, &text, 1));
    say("fmi3SetString -> %d", F.SetString(n, &vr, 1, &text, 1));
    say("fmi3GetFloat32 -> %d", F.GetFloat32(n, &vr, 1, &single, 1));
    say("fmi3GetBinary -> %d", F.GetBinary(n, &vr, 1, &size, &binary, 1));
    say("fmi3GetClock -> %d", F.GetClock(n, &vr, 1, &clock));
    say("fmi3DoStep -> %d", step(n, 0.0, 1e-4));
    say("fmi3GetFMUState -> %d", F.GetFMUState(n, &state));
    say("fmi3SetFMUState -> %d", F.SetFMUState(n, state));
    say("fmi3FreeFMUState -> %d", F.FreeFMUState(n, &state));
    say("fmi3SerializedFMUStateSize -> %d", F.SerializedFMUStateSize(n, state, &size));
    say("fmi3SerializeFMUState -> %d", F.SerializeFMUState(n, state, bytes, sizeof bytes));
    say("fmi3DeserializeFMUState -> %d", F.DeserializeFMUState(n, bytes, sizeof bytes, &state));
    say("fmi3EnterEventMode -> %d", F.EnterEventMode(n));
    say("fmi3GetDirectionalDerivative -> %d", F.GetDirectionalDerivative(n, &vr, 1, &vr, 1, &real, 1, &real, 1));
    say("fmi3EnterConfigurationMode -> %d", F.EnterConfigurationMode(n));
    say("fmi3GetIntervalDecimal -> %d", F.GetIntervalDecimal(n, &vr, 1, &real, &qualifier));
    say("fmi3GetContinuousStates -> %d", F.GetContinuousStates(n, &real, 1));
    say("fmi3GetOutputDerivatives -> %d", F.GetOutputDerivatives(n, &vr, 1, &order, &real, 1));
    F.FreeInstance(n);
    say("fmi3FreeInstance done");
    return 0;
}

typedef struct {
    fmi3Instance c;
    fmi3ValueReference in, out;
    double input;
    int n, status;
    double y;
    pthread_barrier_t *start;
} Run;

static void *stepping(void *arg)
{
    Run *r = arg;
    if (r->start) pthread_barrier_wait(r->start);
    r->status = 0;
    for (int k = 0; k < r->n; k++) {
        int s = F.SetFloat64(r->c, &r->in, 1, &r->input, 1);
        int t = step(r->c, k * 1e-4, 1e-4);
        if (s > r->status) r->status = s;
        if (t > r->status) r->status = t;
    }
    int g = F.GetFloat64(r->c, &r->out, 1, &r->y, 1);
    if (g > r->status) r->status = g;
    return NULL;
}

static int threads(fmi3ValueReference in, fmi3ValueReference outvr, int n)
{
    pthread_barrier_t start;
    pthread_barrier_init(&start, NULL, 2);
    Run runs[4] = {{make("a"), in, outvr, 1.0, n, 0, 0.0, &start}, {make("b"), in, outvr, 2.0, n, 0, 0.0, &start},
                   {make("a alone"), in, outvr, 1.0, n, 0, 0.0, NULL},
                   {make("b alone"), in, outvr, 2.0, n, 0, 0.0, NULL}};
    for (int i = 0; i < 4; i++) initialise(runs[i].c);
    pthread_t a, b;
    pthread_create(&a, NULL, stepping, &runs[0]);
    pthread_create(&b, NULL, stepping, &runs[1]);
    pthread_join(a, NULL);
    pthread_join(b, NULL);
    stepping(&runs[2]);
    stepping(&runs[3]);
    const char *names[] = {"A", "B", "A alone", "B alone"};
    for (int i = 0; i < 4; i++) {
        say("%s: %d %.17g", names[i], runs[i].status, runs[i].y);
        F.FreeInstance(runs[i].c);
    }
    return 0;
}

static int state(fmi3ValueReference in, fmi3ValueReference outvr)
{
    fmi3Instance a = make("a"), b = make("b"), c = make("undisturbed");
    fmi3Instance all[3] = {a, b, c};
    double one = 1.0, ya, yb, yc;
    for (int i = 0; i < 3; i++) {
        initialise(all[i]);
        F.SetFloat64(all[i], &in, 1, &one, 1);
        step(all[i], 0.0, 1e-4);
    }
    fmi3FMUState s = NULL, of_b = NULL, back = NULL;
    say("get -> %d", F.GetFMUState(a, &s));
    fmi3FMUState stale = s;
    int status = F.FreeFMUState(a, &s);
    say("free -> %d %s", status, s ? "the pointer kept" : "the pointer set to NULL");
    size_t size = 0;
    static fmi3Byte buffer[1 << 16];
    say("set a freed state -> %d", F.SetFMUState(a, stale));
    say("size of a freed state -> %d", F.SerializedFMUStateSize(a, stale, &size));
    say("serialise a freed state -> %d", F.SerializeFMUState(a, stale, buffer, sizeof buffer));
    say("free a freed state -> %d", F.FreeFMUState(a, &stale));
    say("get of b -> %d", F.GetFMUState(b, &of_b));
    say("set a state of another instance -> %d", F.SetFMUState(a, of_b));
    fmi3FMUState other = of_b;
    say("free a state of another instance -> %d", F.FreeFMUState(a, &other));
    say("size -> %d", F.SerializedFMUStateSize(b, of_b, &size));
    if (size < 2 || size > sizeof buffer) {
        say("size %zu out of range", size);
        return 0;
    }
    say("serialise into %zu bytes of %zu -> %d", size - 1, size, F.SerializeFMUState(b, of_b, buffer, size - 1));
    say("serialise into %zu bytes -> %d", size, F.SerializeFMUState(b, of_b, buffer, size));
    status = F.DeserializeFMUState(a, buffer, size - 1, &back);
    say("deserialise %zu bytes of %zu -> %d %s", size - 1, size, status, back ? "a state" : "no state");
    /* both instances back from state error with b's state: their next step is the undisturbed one's */
    status = F.DeserializeFMUState(a, buffer, size, &back);
    say("deserialise %zu bytes -> %d %s", size, status, back ? "a state" : "no state");
    int set_a = F.SetFMUState(a, back), set_b = F.SetFMUState(b, of_b);
    int steps[3] = {step(a, 1e-4, 1e-4), step(b, 1e-4, 1e-4), step(c, 1e-4, 1e-4)};
    F.GetFloat64(a, &outvr, 1, &ya, 1);
    F.GetFloat64(b, &outvr, 1, &yb, 1);
    F.GetFloat64(c, &outvr, 1, &yc, 1);
    say("set -> %d %d; doStep -> %d %d %d; the outputs of the undisturbed instance -> %s", set_a, set_b, steps[0],
        steps[1], steps[2], ya == yc && yb == yc && yc > 0 ? "yes" : "no");
    F.FreeFMUState(a, &back);
    F.FreeFMUState(b, &of_b);
    for (int i = 0; i < 3; i++) F.FreeInstance(all[i]);
    return 0;
}

static int reload(int rounds)
{
    fmi3Instance first = NULL;
    for (int k = 0; k < rounds; k++) {
        void *lib = open_library();
        fmi3Instance c = make("reloaded");
        if (!c) {
            say("round %d -> null", k);
            return 0;
        }
        int s = initialise(c), stepped = step(c, 0.0, 1e-4), ended = F.Terminate(c);
        say("round %d -> %s %d %d %d", k, k && c == first ? "the first handle" : "a handle", s, stepped, ended);
        if (k == 0) first = c;
        F.FreeInstance(c);
        dlclose(lib);
    }
    open_library();
    fmi3Instance now = make("reloaded");
    int s = initialise(now);
    say("loaded again -> %s %d", now == first ? "the first handle" : "a handle", s);
    say("the first round's handle -> %d", step(first, 0.0, 1e-4));
    F.FreeInstance(first);
    say("the first round's handle freed again; the live one -> %d", step(now, 0.0, 1e-4));
    F.FreeInstance(now);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc < 5) {
        fprintf(stderr, "usage: fmi3_hostile_host FMU_DIR MODEL_IDENTIFIER TOKEN SCENARIO [ARG...]\n");
        return 2;
    }
    dir = argv[1], id = argv[2], token = argv[3];
    const char *scenario = argv[4];
    int rest = argc - 5;
    char **more = argv + 5;
    if (!strcmp(scenario, "reload") && rest == 1) return reload(atoi(more[0]));
    open_library();
    if (!strcmp(scenario, "freed") && rest == 2)
        return freed((fmi3ValueReference)atoi(more[0]), (fmi3ValueReference)atoi(more[1]));
    if (!strcmp(scenario, "null") && rest == 0) return null();
    if (!strcmp(scenario, "threads") && rest == 3)
        return threads((fmi3ValueReference)atoi(more[0]), (fmi3ValueReference)atoi(more[1]), atoi(more[2]));
    if (!strcmp(scenario, "state") && rest == 2)
        return state((fmi3ValueReference)atoi(more[0]), (fmi3ValueReference)atoi(more[1]));
    fprintf(stderr, "fmi3_hostile_host: unknown scenario or arguments: %s\n", scenario);
    return 2;
}
