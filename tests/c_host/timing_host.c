/* Per-call cost of fmi2GetReal / fmi2SetReal / fmi2DoStep from a C host, on one thread or several.
 * Used by tests/test_c_host_threads.py (the results on every thread equal) and benchmarks/bench.py.
 *   timing_host SYSTEM REPS STEPS MODE [ONLY]
 * SYSTEM: the file tests/test_c_host_loop.py's write_system writes (FMUs, starts, connections, order).
 * MODE: main (all reps on the main thread), fresh (each rep on a new pthread, joined),
 *       conc (4 threads at once, each with its own instances, results compared)
 * ONLY: restrict to one component (its inputs set to 0.1 at every step).
 * Prints the median per call of each function and of the whole loop per step (the calls, the timer
 * reads around them and the copying of connected values). At most 64 reps. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "fmi2_host.h"

typedef struct { char name[64], dir[512], id[128], guid[128]; void *lib; Instantiate inst; SetupExperiment setup;
    NoArg enter, exitI, term; FreeInstance freeI; SetReal set; GetReal get; SetInt seti, setb; DoStep step; } Fmu;
typedef struct { int type, fmu; unsigned vr; double v; } Start;
typedef struct { int sf, df; unsigned svr, dvr; } Conn;
static Fmu F[8]; static int nf; static Start S[256]; static int ns; static Conn C[64]; static int nc;
static int order[8], no; static double H = 1e-4; static int only = -1;
static int steps, reps;

static void logger(void *e, const char *n, int s, const char *c, const char *m, ...) {
    (void)e; if (s < 2) return; va_list a; va_start(a, m); fprintf(stderr, "[%s %d %s] ", n, s, c); vfprintf(stderr, m, a);
    fputc('\n', stderr); va_end(a); }
static fmi2CallbackFunctions CB = {logger, calloc, free, NULL, NULL};
static int idx(const char *n) { for (int i = 0; i < nf; i++) if (!strcmp(F[i].name, n)) return i; fprintf(stderr, "?%s\n", n); exit(2); }
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
#define CK(x) do { int _s = (x); if (_s > 1) { fprintf(stderr, "%s -> %d\n", #x, _s); exit(1); } } while (0)

static void load(void) {
    for (int i = 0; i < nf; i++) {
        char p[1024]; snprintf(p, sizeof p, "%s/binaries/linux64/%s.so", F[i].dir, F[i].id);
        void *l = F[i].lib = dlopen(p, RTLD_NOW | RTLD_LOCAL); if (!l) { fprintf(stderr, "%s\n", dlerror()); exit(1); }
        F[i].inst = (Instantiate)dlsym(l, "fmi2Instantiate"); F[i].setup = (SetupExperiment)dlsym(l, "fmi2SetupExperiment");
        F[i].enter = (NoArg)dlsym(l, "fmi2EnterInitializationMode"); F[i].exitI = (NoArg)dlsym(l, "fmi2ExitInitializationMode");
        F[i].term = (NoArg)dlsym(l, "fmi2Terminate"); F[i].freeI = (FreeInstance)dlsym(l, "fmi2FreeInstance");
        F[i].set = (SetReal)dlsym(l, "fmi2SetReal"); F[i].get = (GetReal)dlsym(l, "fmi2GetReal");
        F[i].seti = (SetInt)dlsym(l, "fmi2SetInteger"); F[i].setb = (SetInt)dlsym(l, "fmi2SetBoolean");
        F[i].step = (DoStep)dlsym(l, "fmi2DoStep");
    }
}

typedef struct { void *c[8]; double val[8][64]; double tget, tset, tstep; long nget, nset, nstep; double last; int tag; double tloop; } Sys;

static void make(Sys *s, int tag) {
    for (int i = 0; i < nf; i++) {
        if (only >= 0 && i != only) continue;
        char res[700], nm[100]; snprintf(res, sizeof res, "file://%.511s/resources", F[i].dir); snprintf(nm, sizeof nm, "%.63s_%d", F[i].name, tag);
        s->c[i] = F[i].inst(nm, 1, F[i].guid, res, &CB, 0, 0); if (!s->c[i]) { fprintf(stderr, "inst %s\n", nm); exit(1); }
        CK(F[i].setup(s->c[i], 0, 0, 0, 0, 0)); CK(F[i].enter(s->c[i]));
    }
    for (int k = 0; k < ns; k++) { Start *t = &S[k]; void *c = s->c[t->fmu]; if (!c) continue;
        if (t->type == 0) CK(F[t->fmu].set(c, &t->vr, 1, &t->v));
        else { int iv = (int)t->v; CK((t->type == 1 ? F[t->fmu].seti : F[t->fmu].setb)(c, &t->vr, 1, &iv)); } }
    for (int i = 0; i < nf; i++) if (s->c[i]) CK(F[i].exitI(s->c[i]));
    for (int k = 0; k < nc; k++) s->val[C[k].sf][k] = 0.1;
}
static void run(Sys *s, int n, long t0) {
    for (long k = t0; k < t0 + n; k++) {
        double t = k * H;
        for (int o = 0; o < no; o++) { int i = order[o]; if (only >= 0 && i != only) continue; void *c = s->c[i];
            unsigned vr[64]; double v[64]; int m = 0;
            for (int q = 0; q < nc; q++) if (C[q].df == i) { vr[m] = C[q].dvr; v[m++] = s->val[C[q].sf][q]; }
            double a = now(); if (m) CK(F[i].set(c, vr, m, v)); double b = now(); CK(F[i].step(c, t, H, 1)); double d = now();
            if (m) { s->tset += b - a; s->nset++; } s->tstep += d - b; s->nstep++;
            m = 0; for (int q = 0; q < nc; q++) if (C[q].sf == i) vr[m++] = C[q].svr;
            if (m) { double g[64]; a = now(); CK(F[i].get(c, vr, m, g)); b = now(); s->tget += b - a; s->nget++;
                m = 0; for (int q = 0; q < nc; q++) if (C[q].sf == i) s->val[i][q] = g[m++]; s->last = g[0]; }
        }
    }
}
static void drop(Sys *s) { for (int i = 0; i < nf; i++) if (s->c[i]) { CK(F[i].term(s->c[i])); F[i].freeI(s->c[i]); } }

static int cmpd(const void *a, const void *b) { double x = *(double *)a, y = *(double *)b; return (x > y) - (x < y); }
static Sys MAIN; static int rep_i;
static void *one_rep(void *p) { (void)p; double a = now(); run(&MAIN, steps, 50 + (long)(rep_i - 1) * steps);
    MAIN.tloop = now() - a; return NULL; }
static void *conc(void *p) { Sys *s = p; make(s, s->tag); run(s, steps * reps, 0); drop(s); return NULL; }

int main(int argc, char **argv) {
    if (argc < 5) return 2;
    FILE *f = fopen(argv[1], "r"); reps = atoi(argv[2]); steps = atoi(argv[3]); const char *mode = argv[4];
    if (!f || reps < 1 || reps > 64 || steps < 1) return 2;
    char line[8192], a[600], b[600], c2[600], d[600];
    while (fgets(line, sizeof line, f)) {
        if (sscanf(line, "fmu %63s %511s %127s %127s", F[nf].name, F[nf].dir, F[nf].id, F[nf].guid) == 4) nf++;
        else if (sscanf(line, "connect %s %s %s %s", a, b, c2, d) == 4) { C[nc] = (Conn){idx(a), idx(c2), atoi(b), atoi(d)}; nc++; }
        else if (!strncmp(line, "order ", 6)) { char *t = strtok(line + 6, " \n"); while (t) { order[no++] = idx(t); t = strtok(NULL, " \n"); } }
        else if (sscanf(line, "real %s %s %s", a, b, c2) == 3) S[ns++] = (Start){0, idx(a), atoi(b), strtod(c2, 0)};
        else if (sscanf(line, "integer %s %s %s", a, b, c2) == 3) S[ns++] = (Start){1, idx(a), atoi(b), atof(c2)};
        else if (sscanf(line, "boolean %s %s %s", a, b, c2) == 3)
            S[ns++] = (Start){2, idx(a), atoi(b), (!strcmp(c2, "1") || !strcmp(c2, "true"))};
    }
    if (argc > 5) only = idx(argv[5]);
    load();
    if (!strcmp(mode, "conc")) {
        Sys ref = {0}; make(&ref, 99); run(&ref, steps * reps, 0); drop(&ref);
        Sys s[4]; memset(s, 0, sizeof s); pthread_t th[4];
        double a0 = now();
        for (int i = 0; i < 4; i++) { s[i].tag = i; pthread_create(&th[i], NULL, conc, &s[i]); }
        for (int i = 0; i < 4; i++) pthread_join(th[i], NULL);
        double el = now() - a0;
        int ok = 1; for (int i = 0; i < 4; i++) ok &= s[i].last == ref.last;
        printf("conc: 4 threads x %d steps in %.3f s, last %.17g ref %.17g -> %s\n", steps * reps, el, s[0].last, ref.last, ok ? "SAME" : "DIFFER");
        return ok ? 0 : 1;
    }
    make(&MAIN, 0);
    run(&MAIN, 50, 0); memset(&MAIN.tget, 0, 6 * sizeof(double));   /* warm-up; zero the counters */
    double g[64], st[64], dst[64], lp[64];
    for (rep_i = 1; rep_i <= reps; rep_i++) {
        MAIN.tget = MAIN.tset = MAIN.tstep = 0; MAIN.nget = MAIN.nset = MAIN.nstep = 0;
        if (!strcmp(mode, "fresh")) { pthread_t t; pthread_create(&t, NULL, one_rep, NULL); pthread_join(t, NULL); }
        else one_rep(NULL);
        g[rep_i - 1] = 1e6 * MAIN.tget / MAIN.nget; st[rep_i - 1] = MAIN.nset ? 1e6 * MAIN.tset / MAIN.nset : 0;
        dst[rep_i - 1] = 1e6 * MAIN.tstep / MAIN.nstep; lp[rep_i - 1] = 1e6 * MAIN.tloop / steps;
    }
    drop(&MAIN);
    qsort(g, reps, sizeof *g, cmpd); qsort(st, reps, sizeof *st, cmpd); qsort(dst, reps, sizeof *dst, cmpd);
    qsort(lp, reps, sizeof *lp, cmpd);
    printf("%-6s %-10s get %6.2f  set %6.2f  doStep %6.2f us/call  loop %7.2f us/step (median of %d reps x %d steps) "
           "last %.17g\n", mode, only >= 0 ? F[only].name : "loop", g[reps / 2], st[reps / 2], dst[reps / 2],
           lp[reps / 2], reps, steps, MAIN.last);
    return 0;
}
