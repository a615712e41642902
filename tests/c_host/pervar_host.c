/* One FMU alone, every listed Real variable read with its own fmi2GetReal call after every step,
 * as the FMU Compliance Checker reads them. Used by tests/test_c_host_pervar.py (the values equal
 * our master's) and benchmarks/bench.py (the time).
 *
 *   pervar_host SYSTEM RUNS [print]
 *
 * SYSTEM: the file tests/test_c_host_loop.py's write_system writes, for an experiment of one FMU:
 * its fmu, real/integer/boolean start values, step, steps and output lines (the variables read;
 * connect lines are refused). Each run instantiates the FMU, sets the start values, initialises,
 * reads every variable, then makes STEPS doSteps (t = k H), each followed by one fmi2GetReal per
 * variable, and frees the instance. Only the stepping loop is timed.
 * Prints, with `print`, the last run's STEPS + 1 rows "t v1 v2 ..." (%.17g, tab separated), then
 *   pervar: STEPS steps x N Real variables, one fmi2GetReal each: median S s [MIN, MAX] over RUNS runs
 * Exit status: 0 done; 1 a call returned a status above fmi2Warning; 2 bad usage or system file.
 *
 * Build: gcc -O2 -Wall -Werror -o pervar_host pervar_host.c -ldl */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2_host.h"

#define MAX_VARS 1024
#define MAX_STARTS 1024

typedef struct { int type; fmi2ValueReference vr; double real; int integer; } Start;

static char name[256], dir[4096], ident[256], guid[256];
static Start starts[MAX_STARTS];
static int n_starts, n_fmus;
static fmi2ValueReference vrs[MAX_VARS];
static int n_vars;
static double h = -1.0;
static long n_steps = -1;

static void logger(void *e, const char *n, fmi2Status s, const char *c, const char *m, ...)
{
    (void)e;
    va_list a;
    va_start(a, m);
    fprintf(stderr, "[%d] %s (%s): ", s, n ? n : "NULL", c ? c : "NULL");
    vfprintf(stderr, m ? m : "NULL", a);
    fputc('\n', stderr);
    va_end(a);
}

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

static void check(fmi2Status s, const char *call, double t)
{
    if (s > 1) {
        fprintf(stderr, "pervar_host: %s of %s at t = %.17g returned status %d\n", call, name, t, s);
        exit(1);
    }
}

static void bad(const char *what, const char *line)
{
    fprintf(stderr, "pervar_host: %s: %s", what, line);
    exit(2);
}

static void *sym(void *lib, const char *fn)
{
    void *p = dlsym(lib, fn);
    if (!p) {
        fprintf(stderr, "pervar_host: %s not found\n", fn);
        exit(1);
    }
    return p;
}

static void parse(const char *path)
{
    char line[8192], comp[256], kind[16], value[256];
    FILE *f = fopen(path, "r");
    if (!f) {
        fprintf(stderr, "pervar_host: cannot open %s\n", path);
        exit(2);
    }
    while (fgets(line, sizeof line, f)) {
        unsigned vr;
        int used;
        if (sscanf(line, "fmu %255s %4095s %255s %255s", name, dir, ident, guid) == 4) {
            if (++n_fmus > 1) bad("one fmu line only", line);
        } else if (sscanf(line, "%15s %255s %u %255s", kind, comp, &vr, value) == 4 &&
                   (!strcmp(kind, "real") || !strcmp(kind, "integer") || !strcmp(kind, "boolean"))) {
            if (n_starts >= MAX_STARTS) bad("too many start values", line);
            Start *s = &starts[n_starts++];
            s->vr = vr;
            s->type = kind[0] == 'r' ? 0 : kind[0] == 'i' ? 1 : 2;
            s->real = strtod(value, NULL);
            s->integer = s->type == 2 ? (!strcmp(value, "1") || !strcmp(value, "true")) : atoi(value);
        } else if (sscanf(line, "output %255s%n", comp, &used) == 1) {
            char *p = line + used, *end;
            for (;;) {
                unsigned long v = strtoul(p, &end, 10);
                if (end == p) break;
                if (n_vars >= MAX_VARS) bad("too many variables", line);
                vrs[n_vars++] = (fmi2ValueReference)v;
                p = end;
            }
        } else if (sscanf(line, "step %lf", &h) == 1 || sscanf(line, "steps %ld", &n_steps) == 1) {
        } else if (!strncmp(line, "connect ", 8) || !strncmp(line, "string ", 7)) {
            bad("not supported (one FMU, no string start values)", line);
        }
    }
    fclose(f);
    if (n_fmus != 1 || !(h > 0) || n_steps < 0 || !n_vars) {
        fprintf(stderr, "pervar_host: %s needs one fmu, step, steps and output lines\n", path);
        exit(2);
    }
}

static int cmpd(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    if (argc < 3 || argc > 4 || (argc == 4 && strcmp(argv[3], "print"))) {
        fprintf(stderr, "usage: pervar_host SYSTEM RUNS [print]\n");
        return 2;
    }
    parse(argv[1]);
    int runs = atoi(argv[2]);
    if (runs < 1) runs = 1;
    char path[4600], res[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, ident);
    snprintf(res, sizeof res, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "pervar_host: %s\n", dlerror());
        return 1;
    }
    Instantiate inst;
    SetupExperiment setup;
    NoArg enter, exit_init, term;
    FreeInstance free_inst;
    SetReal set_real;
    GetReal get;
    SetInt set_int, set_bool;
    DoStep step;
    void *p;
#define LOAD(v, fn) (p = sym(lib, fn), memcpy(&v, &p, sizeof v))
    LOAD(inst, "fmi2Instantiate"); LOAD(setup, "fmi2SetupExperiment");
    LOAD(enter, "fmi2EnterInitializationMode"); LOAD(exit_init, "fmi2ExitInitializationMode");
    LOAD(term, "fmi2Terminate"); LOAD(free_inst, "fmi2FreeInstance"); LOAD(set_real, "fmi2SetReal");
    LOAD(get, "fmi2GetReal"); LOAD(set_int, "fmi2SetInteger"); LOAD(set_bool, "fmi2SetBoolean");
    LOAD(step, "fmi2DoStep");
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    double *rows = malloc(sizeof(double) * (size_t)(n_steps + 1) * (size_t)n_vars);
    double *times = malloc(sizeof(double) * (size_t)runs);
    if (!rows || !times) {
        fprintf(stderr, "pervar_host: out of memory\n");
        return 1;
    }
    for (int r = 0; r < runs; r++) {
        fmi2Component c = inst(name, 1, guid, res, &cb, 0, 1);
        if (!c) {
            fprintf(stderr, "pervar_host: fmi2Instantiate of %s failed\n", name);
            return 1;
        }
        check(setup(c, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment", 0);
        check(enter(c), "fmi2EnterInitializationMode", 0);
        for (int i = 0; i < n_starts; i++) {
            Start *s = &starts[i];
            check(s->type == 0 ? set_real(c, &s->vr, 1, &s->real)
                               : (s->type == 1 ? set_int : set_bool)(c, &s->vr, 1, &s->integer),
                  "fmi2Set (start value)", 0);
        }
        check(exit_init(c), "fmi2ExitInitializationMode", 0);
        for (int j = 0; j < n_vars; j++) check(get(c, &vrs[j], 1, &rows[j]), "fmi2GetReal", 0);
        double t0 = now();
        for (long k = 0; k < n_steps; k++) {
            double t = (double)k * h, *row = rows + (size_t)(k + 1) * (size_t)n_vars;
            check(step(c, t, h, 1), "fmi2DoStep", t);
            for (int j = 0; j < n_vars; j++) check(get(c, &vrs[j], 1, &row[j]), "fmi2GetReal", t + h);
        }
        times[r] = now() - t0;
        check(term(c), "fmi2Terminate", (double)n_steps * h);
        free_inst(c);
    }
    if (argc == 4)
        for (long k = 0; k <= n_steps; k++) {
            printf("%.17g", (double)k * h);
            for (int j = 0; j < n_vars; j++) printf("\t%.17g", rows[(size_t)k * (size_t)n_vars + (size_t)j]);
            putchar('\n');
        }
    qsort(times, (size_t)runs, sizeof *times, cmpd);
    printf("pervar: %ld steps x %d Real variables, one fmi2GetReal each: median %.4f s [%.4f, %.4f] over %d runs\n",
           n_steps, n_vars, times[runs / 2], times[0], times[runs - 1], runs);
    free(rows);
    free(times);
    return 0;
}
