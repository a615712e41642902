/* A C host whose stepping threads exit while the FMU's library stays loaded (a thread pool's
 * worker, a thread per run). Used by tests/test_c_host_threads.py.
 *
 *   thread_exit_host ORDER MODE FMU_DIR MODEL_IDENTIFIER GUID VR [FIRST_DIR]
 *
 * ORDER  embed   the host initialises Python itself before it loads the FMU (as a Python program
 *                that hosts a C co-simulation library does: libcosimpy, ctypes)
 *        second  the host first instantiates the FMU unzipped in FIRST_DIR on the main thread
 *                (its library starts Python), then loads the one in FMU_DIR (a second unzip
 *                folder: a second copy of the library, loaded after Python started)
 * MODE   after   a thread steps the instance (set up on the main thread) 20 times and exits;
 *                the main thread then frees the instance
 *        before  a thread steps it 20 times, the main thread frees it while the thread still
 *                runs, then the thread exits
 *        get     a thread only calls fmi2GetReal, then exits
 *        many    200 threads one after the other, each stepping the instance 5 times and exiting
 * VR     the value reference of a Real output, read after the steps.
 *
 * Prints "last <VR's value after the steps>", for many also "thread states <before> <after>" (the
 * Python thread states of the interpreter before the first thread and after the last one ended),
 * then "end"; exit 0. Exit 1 on an FMI error, 2 on bad usage. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2_host.h"

#define STEP 1e-4

typedef struct { void *lib; Instantiate inst; SetupExperiment setup; NoArg enter, exitI, term; FreeInstance freeI;
    GetReal get; DoStep step; } Fmu;
static Fmu F;
static fmi2Component C;
static fmi2ValueReference VR;
static double last;
static long steps_done;
static pthread_mutex_t mu = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t cv = PTHREAD_COND_INITIALIZER;
static int stepped, freed;

static void logger(void *e, const char *n, fmi2Status s, const char *c, const char *m, ...) {
    (void)e; if (s < 2) return; va_list a; va_start(a, m); fprintf(stderr, "[%s %d %s] ", n, s, c); vfprintf(stderr, m, a);
    fputc('\n', stderr); va_end(a); }
static fmi2CallbackFunctions CB = {logger, calloc, free, NULL, NULL};
#define CK(x) do { fmi2Status _s = (x); if (_s > 1) { fprintf(stderr, "%s -> %d\n", #x, _s); exit(1); } } while (0)

static void *sym(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) { fprintf(stderr, "%s not found: %s\n", name, dlerror()); exit(1); }
    return f;
}

static void load(Fmu *f, const char *dir, const char *id) {
    char p[1024]; snprintf(p, sizeof p, "%s/binaries/linux64/%s.so", dir, id);
    void *l = f->lib = dlopen(p, RTLD_NOW | RTLD_LOCAL); if (!l) { fprintf(stderr, "%s\n", dlerror()); exit(1); }
    f->inst = (Instantiate)sym(l, "fmi2Instantiate"); f->setup = (SetupExperiment)sym(l, "fmi2SetupExperiment");
    f->enter = (NoArg)sym(l, "fmi2EnterInitializationMode"); f->exitI = (NoArg)sym(l, "fmi2ExitInitializationMode");
    f->term = (NoArg)sym(l, "fmi2Terminate"); f->freeI = (FreeInstance)sym(l, "fmi2FreeInstance");
    f->get = (GetReal)sym(l, "fmi2GetReal"); f->step = (DoStep)sym(l, "fmi2DoStep");
}

static fmi2Component make(Fmu *f, const char *dir, const char *name, const char *guid) {
    char res[1100]; snprintf(res, sizeof res, "file://%s/resources", dir);
    fmi2Component c = f->inst(name, 1, guid, res, &CB, 0, 0); if (!c) { fprintf(stderr, "fmi2Instantiate %s\n", dir); exit(1); }
    CK(f->setup(c, 0, 0, 0, 0, 0)); CK(f->enter(c)); CK(f->exitI(c));
    return c;
}

static void steps(int n) {
    for (int k = 0; k < n; k++, steps_done++) CK(F.step(C, steps_done * STEP, STEP, 1));
    CK(F.get(C, &VR, 1, &last));
}

static void *step_then_exit(void *n) { steps((int)(long)n); return NULL; }
static void *get_then_exit(void *p) { (void)p; CK(F.get(C, &VR, 1, &last)); return NULL; }
static void *step_wait_free_exit(void *p) {
    (void)p; steps(20);
    pthread_mutex_lock(&mu); stepped = 1; pthread_cond_broadcast(&cv);
    while (!freed) pthread_cond_wait(&cv, &mu);
    pthread_mutex_unlock(&mu);
    return NULL;
}
static void on_thread(void *(*fn)(void *), void *arg) {
    pthread_t t; if (pthread_create(&t, NULL, fn, arg)) { fprintf(stderr, "pthread_create\n"); exit(1); }
    pthread_join(t, NULL);
}

/* The Python C API, from the libpython the environment preloads (cosim host-env). */
static void *py(const char *name) { return sym(RTLD_DEFAULT, name); }
static int thread_states(void) {                   /* of the main interpreter, with the GIL */
    int (*ensure)(void) = py("PyGILState_Ensure"); void (*release)(int) = py("PyGILState_Release");
    void *(*head)(void) = py("PyInterpreterState_Head"); void *(*first)(void *) = py("PyInterpreterState_ThreadHead");
    void *(*next)(void *) = py("PyThreadState_Next");
    int g = ensure(), n = 0;
    for (void *ts = first(head()); ts; ts = next(ts)) n++;
    release(g);
    return n;
}

int main(int argc, char **argv) {
    if (argc < 7 || (strcmp(argv[1], "embed") && strcmp(argv[1], "second")) || (!strcmp(argv[1], "second") && argc < 8)) {
        fprintf(stderr, "usage: thread_exit_host embed|second after|before|get|many FMU_DIR MODEL_IDENTIFIER GUID VR [FIRST_DIR]\n");
        return 2;
    }
    const char *order = argv[1], *mode = argv[2], *dir = argv[3], *id = argv[4], *guid = argv[5];
    VR = (fmi2ValueReference)strtoul(argv[6], NULL, 10);
    void *main_state = NULL;
    if (!strcmp(order, "embed")) {
        ((void (*)(int))py("Py_InitializeEx"))(0);
        main_state = ((void *(*)(void))py("PyEval_SaveThread"))();
    } else {
        static Fmu first;
        load(&first, argv[7], id);
        make(&first, argv[7], "first", guid);
    }
    load(&F, dir, id);
    C = make(&F, dir, "stepped", guid);
    if (!strcmp(mode, "after")) {
        on_thread(step_then_exit, (void *)20L);
        CK(F.term(C)); F.freeI(C);
    } else if (!strcmp(mode, "before")) {
        pthread_t t; if (pthread_create(&t, NULL, step_wait_free_exit, NULL)) return 1;
        pthread_mutex_lock(&mu); while (!stepped) pthread_cond_wait(&cv, &mu); pthread_mutex_unlock(&mu);
        CK(F.term(C)); F.freeI(C);
        pthread_mutex_lock(&mu); freed = 1; pthread_cond_broadcast(&cv); pthread_mutex_unlock(&mu);
        pthread_join(t, NULL);
    } else if (!strcmp(mode, "get")) {
        steps(20);
        on_thread(get_then_exit, NULL);
        CK(F.term(C)); F.freeI(C);
    } else if (!strcmp(mode, "many")) {
        int before = thread_states();
        for (int i = 0; i < 200; i++) on_thread(step_then_exit, (void *)5L);
        printf("thread states %d %d\n", before, thread_states());
        CK(F.term(C)); F.freeI(C);
    } else {
        fprintf(stderr, "unknown mode %s\n", mode);
        return 2;
    }
    printf("last %.17g\n", last);
    if (main_state) {                              /* a Python program's exit */
        ((void (*)(void *))py("PyEval_RestoreThread"))(main_state);
        ((int (*)(void))py("Py_FinalizeEx"))();
    }
    printf("end\n");
    fflush(stdout);
    return 0;
}
