/* A C host that runs a script of FMI calls on one FMU and prints what each returned, to check that
 * every value the status shim serves is the FMU's current one (tests/test_shim_values.py).
 *
 *   values_host FMU_DIR MODEL_IDENTIFIER GUID < SCRIPT
 *
 * SCRIPT, one call a line:
 *   instantiate NAME | setup T0 | enter | exit | terminate | reset | free
 *   step T H                       fmi2DoStep(T, H)
 *   get R|I|B VR...                one fmi2GetReal, fmi2GetInteger or fmi2GetBoolean of the VRs
 *   get1 R|I|B VR...               the same, one call per value reference
 *   set R|I|B VR=VALUE...          one fmi2SetReal, fmi2SetInteger or fmi2SetBoolean
 *   getstate K | setstate K        fmi2GetFMUstate into slot K (0 to 15), fmi2SetFMUstate from it
 *   serialize K J                  slot K serialised, the bytes deserialised into slot J
 * Prints for each line "LINE -> S" (S the status: ok, warning, discard, error, fatal, or null for a
 * failed fmi2Instantiate) and, for a get, the values (reals %.17g); each message the logger gets as
 * "log S MESSAGE". Exit 0 at the script's end, 2 on bad usage or a line it does not know.
 * Build: gcc -O2 -Wall -o values_host values_host.c -ldl */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_host.h"

typedef fmi2Status (*GetInt)(fmi2Component, const fmi2ValueReference *, size_t, int *);
typedef fmi2Status (*StateT)(fmi2Component, void **);
typedef fmi2Status (*SetStateT)(fmi2Component, void *);
typedef fmi2Status (*SizeT)(fmi2Component, void *, size_t *);
typedef fmi2Status (*SerializeT)(fmi2Component, void *, char *, size_t);
typedef fmi2Status (*DeserializeT)(fmi2Component, const char *, size_t, void **);

static const char *const STATUS[] = {"ok", "warning", "discard", "error", "fatal", "pending"};

static void logger(void *e, const char *n, fmi2Status s, const char *c, const char *m, ...)
{
    (void)e, (void)n, (void)c;
    char text[4096];
    va_list a;
    va_start(a, m);
    vsnprintf(text, sizeof text, m ? m : "", a);
    va_end(a);
    printf("log %s %s\n", (unsigned)s < 6 ? STATUS[s] : "?", text);
}

static void *lib;

static void *sym(const char *fn)
{
    void *p = dlsym(lib, fn);
    if (!p) {
        fprintf(stderr, "values_host: %s not found\n", fn);
        exit(2);
    }
    return p;
}

#define MAX_VALUES 256

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: values_host FMU_DIR MODEL_IDENTIFIER GUID < SCRIPT\n");
        return 2;
    }
    char path[4600], res[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(res, sizeof res, "file://%s/resources", argv[1]);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "values_host: %s\n", dlerror());
        return 2;
    }
    Instantiate instantiate;
    SetupExperiment setup;
    NoArg enter, exit_init, terminate, reset;
    FreeInstance free_instance;
    SetReal set_real;
    GetReal get_real;
    SetInt set_int, set_bool;
    GetInt get_int, get_bool;
    DoStep step;
    StateT get_state;
    SetStateT set_state;
    SizeT size_of;
    SerializeT serialize;
    DeserializeT deserialize;
    void *p;
#define LOAD(v, fn) (p = sym(fn), memcpy(&v, &p, sizeof v))
    LOAD(instantiate, "fmi2Instantiate"); LOAD(setup, "fmi2SetupExperiment");
    LOAD(enter, "fmi2EnterInitializationMode"); LOAD(exit_init, "fmi2ExitInitializationMode");
    LOAD(terminate, "fmi2Terminate"); LOAD(reset, "fmi2Reset"); LOAD(free_instance, "fmi2FreeInstance");
    LOAD(set_real, "fmi2SetReal"); LOAD(get_real, "fmi2GetReal"); LOAD(set_int, "fmi2SetInteger");
    LOAD(set_bool, "fmi2SetBoolean"); LOAD(get_int, "fmi2GetInteger"); LOAD(get_bool, "fmi2GetBoolean");
    LOAD(step, "fmi2DoStep"); LOAD(get_state, "fmi2GetFMUstate"); LOAD(set_state, "fmi2SetFMUstate");
    LOAD(size_of, "fmi2SerializedFMUstateSize"); LOAD(serialize, "fmi2SerializeFMUstate");
    LOAD(deserialize, "fmi2DeSerializeFMUstate");
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = NULL;
    void *states[16] = {NULL};
    char line[8192];
    while (fgets(line, sizeof line, stdin)) {
        line[strcspn(line, "\n")] = '\0';
        char word[32] = "", type = 0, name[256];
        int used = 0, k, j;
        double t, h;
        fmi2Status s = 0;
        char values[8192] = "";
        if (!line[0]) continue;
        sscanf(line, "%31s%n", word, &used);
        char *rest = line + used;
        if (!strcmp(word, "instantiate") && sscanf(rest, "%255s", name) == 1) {
            c = instantiate(name, 1, argv[3], res, &cb, 0, 0);
            printf("%s -> %s\n", line, c ? "ok" : "null");
            fflush(stdout);
            continue;
        } else if (!strcmp(word, "setup") && sscanf(rest, "%lf", &t) == 1) {
            s = setup(c, 0, 0.0, t, 0, 0.0);
        } else if (!strcmp(word, "enter")) {
            s = enter(c);
        } else if (!strcmp(word, "exit")) {
            s = exit_init(c);
        } else if (!strcmp(word, "terminate")) {
            s = terminate(c);
        } else if (!strcmp(word, "reset")) {
            s = reset(c);
        } else if (!strcmp(word, "free")) {
            free_instance(c);
            c = NULL;
        } else if (!strcmp(word, "step") && sscanf(rest, "%lf %lf", &t, &h) == 2) {
            s = step(c, t, h, 1);
        } else if ((!strcmp(word, "get") || !strcmp(word, "get1")) && sscanf(rest, " %c%n", &type, &used) == 1 &&
                   strchr("RIB", type)) {
            fmi2ValueReference vr[MAX_VALUES];
            double real[MAX_VALUES];
            int integer[MAX_VALUES];
            size_t n = 0;
            char *q = rest + used, *end;
            for (unsigned long v; n < MAX_VALUES && (v = strtoul(q, &end, 10), end != q); q = end) vr[n++] = (unsigned)v;
            int one = !strcmp(word, "get1");
            for (size_t i = 0; i < (one ? n : 1); i++) {
                const fmi2ValueReference *at = one ? vr + i : vr;
                size_t m = one ? 1 : n;
                fmi2Status got = type == 'R' ? get_real(c, at, m, real + (one ? i : 0))
                                 : (type == 'I' ? get_int : get_bool)(c, at, m, integer + (one ? i : 0));
                if (got > s) s = got;
            }
            for (size_t i = 0; i < n; i++) {
                size_t len = strlen(values);
                if (type == 'R')
                    snprintf(values + len, sizeof values - len, " %.17g", real[i]);
                else
                    snprintf(values + len, sizeof values - len, " %d", integer[i]);
            }
        } else if (!strcmp(word, "set") && sscanf(rest, " %c%n", &type, &used) == 1 && strchr("RIB", type)) {
            fmi2ValueReference vr[MAX_VALUES];
            double real[MAX_VALUES];
            int integer[MAX_VALUES];
            size_t n = 0;
            char *q = rest + used, *end;
            for (; n < MAX_VALUES; n++) {
                unsigned long v = strtoul(q, &end, 10);
                if (end == q || *end != '=') break;
                vr[n] = (unsigned)v;
                q = end + 1;
                real[n] = strtod(q, &end);
                integer[n] = (int)real[n];
                q = end;
            }
            s = type == 'R' ? set_real(c, vr, n, real) : (type == 'I' ? set_int : set_bool)(c, vr, n, integer);
        } else if (!strcmp(word, "getstate") && sscanf(rest, "%d", &k) == 1 && k >= 0 && k < 16) {
            s = get_state(c, &states[k]);
        } else if (!strcmp(word, "setstate") && sscanf(rest, "%d", &k) == 1 && k >= 0 && k < 16) {
            s = set_state(c, states[k]);
        } else if (!strcmp(word, "serialize") && sscanf(rest, "%d %d", &k, &j) == 2 && k >= 0 && k < 16 && j >= 0 &&
                   j < 16) {
            size_t size = 0;
            s = size_of(c, states[k], &size);
            char *bytes = s <= 1 ? malloc(size) : NULL;
            if (bytes) {
                s = serialize(c, states[k], bytes, size);
                if (s <= 1) s = deserialize(c, bytes, size, &states[j]);
                free(bytes);
            }
        } else {
            fprintf(stderr, "values_host: cannot read the line '%s'\n", line);
            return 2;
        }
        printf("%s -> %s%s\n", line, (unsigned)s < 6 ? STATUS[s] : "?", values);
        fflush(stdout);
    }
    return 0;
}
