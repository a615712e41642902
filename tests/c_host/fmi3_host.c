/*
 * A minimal FMI 3.0 co-simulation host in C, written against the FMI 3.0 headers (fmi3FunctionTypes.h):
 * it reads the model identifier and instantiation token from an unzipped FMU's modelDescription.xml,
 * dlopens binaries/x86_64-linux/<modelIdentifier>.so, instantiates it, sets start values, steps it
 * at a fixed step and prints the chosen Float64 variables as CSV.
 *
 *   fmi3_host FMU_DIR STEP N_STEPS [SPEC...]
 *
 *   SPEC  p:VR=VALUE  Float64 start value, set before fmi3EnterInitializationMode
 *         i:VR=VALUE  Int32 start value, likewise
 *         b:VR=0|1    Boolean start value, likewise
 *         s:VR=TEXT   String start value, likewise
 *         u:VR=VALUE  Float64 input, set to VALUE before every step
 *         y:VR        Float64 variable, printed
 *         c:VR        the FMU's periodic input Clock: event mode (below)
 *
 * Prints a header "time,vrVR,..." and N_STEPS + 1 rows "t,y1,y2,..." (%.17g): after initialisation
 * and after each step, with t = k STEP from the step count (start time 0).
 * With c:VR the host instantiates with eventModeUsed = true, gets the clock's interval Ts with
 * fmi3GetIntervalDecimal in initialization mode (Ts / STEP must be a whole number), and at each tick
 * t = k Ts (k = 0 right after fmi3ExitInitializationMode, which enters event mode) calls
 * fmi3EnterEventMode, fmi3SetClock, sets the inputs, fmi3UpdateDiscreteStates, gets the y variables
 * (a row per tick, at the tick's time) and fmi3EnterStepMode; it steps STEP in between. If the FMU ends the
 * simulation (terminateSimulation), the last row is at its lastSuccessfulTime and the host stops
 * there, saying so on stderr. The FMU's log messages go to stderr. Exit 1 on any status other than
 * fmi3OK (naming the call and the status), 2 on bad usage (one line naming what was wrong).
 * Build: gcc -O2 -Wall -Wextra -Werror -I<fmpy>/c-code -o fmi3_host fmi3_host.c -ldl
 */
#include <dlfcn.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

#define MAX_VARS 64

static const char *STATUS_NAMES[] = {"fmi3OK", "fmi3Warning", "fmi3Discard", "fmi3Error", "fmi3Fatal"};

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    fprintf(stderr, "[%s] %s (%s): %s\n", status <= fmi3Fatal ? STATUS_NAMES[status] : "?", (const char *)env,
            category ? category : "", message ? message : "");
}

static void *symbol(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "fmi3_host: %s not found in the FMU's binary: %s\n", name, dlerror());
        exit(1);
    }
    return f;
}

/* Any status but fmi3OK ends the host. */
static void check(fmi3Status status, const char *call)
{
    if (status != fmi3OK) {
        fprintf(stderr, "fmi3_host: %s returned %s (%d)\n", call,
                status >= fmi3OK && status <= fmi3Fatal ? STATUS_NAMES[status] : "an unknown status", status);
        exit(1);
    }
}

static void usage(const char *what)
{
    fprintf(stderr, "fmi3_host: %s\nusage: fmi3_host FMU_DIR STEP N_STEPS [p:VR=X i:VR=N b:VR=0|1 s:VR=TEXT "
            "u:VR=X y:VR]...\n", what);
    exit(2);
}

/* The value of attribute `name` (after `after`, if given) in the XML text, copied into out. */
static int attribute(const char *xml, const char *after, const char *name, char *out, size_t n)
{
    const char *at = after ? strstr(xml, after) : xml;
    char key[64];
    snprintf(key, sizeof key, " %s=", name);
    if (!at || !(at = strstr(at, key))) return 0;
    at += strlen(key);
    const char quote = *at++;
    const char *end = strchr(at, quote);
    if ((quote != '"' && quote != '\'') || !end || (size_t)(end - at) >= n) return 0;
    memcpy(out, at, end - at);
    out[end - at] = 0;
    return 1;
}

static char *read_file(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    char *text = NULL;
    if (fseek(f, 0, SEEK_END) == 0) {
        long size = ftell(f);
        if (size >= 0 && fseek(f, 0, SEEK_SET) == 0 && (text = malloc(size + 1))) {
            text[fread(text, 1, size, f)] = 0;
        }
    }
    fclose(f);
    return text;
}

static double number(const char *spec, const char *text)
{
    char *end;
    errno = 0;
    double x = strtod(text, &end);
    if (end == text || *end || errno) {
        char what[256];
        snprintf(what, sizeof what, "spec %s: '%s' is not a number", spec, text);
        usage(what);
    }
    return x;
}

int main(int argc, char **argv)
{
    fmi3ValueReference f_vr[MAX_VARS], i_vr[MAX_VARS], b_vr[MAX_VARS], s_vr[MAX_VARS], in_vr[MAX_VARS],
        out_vr[MAX_VARS];
    double f_val[MAX_VARS], in_val[MAX_VARS], out_val[MAX_VARS];
    fmi3Int32 i_val[MAX_VARS];
    fmi3Boolean b_val[MAX_VARS];
    fmi3String s_val[MAX_VARS];
    size_t n_f = 0, n_i = 0, n_b = 0, n_s = 0, n_in = 0, n_out = 0;
    int clocked = 0;
    fmi3ValueReference clock_vr = 0;
    char path[4096], resources[4096], identifier[256], token[256], what[4400];

    if (argc < 4) usage("needs FMU_DIR, STEP and N_STEPS");
    const char *dir = argv[1];
    const double h = number("STEP", argv[2]);
    char *end;
    const long n_steps = strtol(argv[3], &end, 10);
    if (!(h > 0)) usage("STEP must be a number > 0 (seconds)");
    if (*end || end == argv[3] || n_steps < 0) usage("N_STEPS must be a whole number >= 0");
    for (int k = 4; k < argc; k++) {
        const char *a = argv[k];
        unsigned vr;
        int used = 0;
        if (strlen(a) < 3 || a[1] != ':' || sscanf(a + 2, "%u%n", &vr, &used) != 1) {
            snprintf(what, sizeof what, "bad spec %s: give KIND:VR=VALUE or y:VR", a);
            usage(what);
        }
        const char *rest = a + 2 + used;
        const char kind = a[0];
        const int bare = kind == 'y' || kind == 'c';
        if (bare != (*rest == 0) || (!bare && *rest != '=')) {
            snprintf(what, sizeof what, "bad spec %s: %s", a,
                     !bare ? "needs =VALUE" : kind == 'y' ? "y:VR takes no value" : "c:VR takes no value");
            usage(what);
        }
        if (n_f >= MAX_VARS || n_i >= MAX_VARS || n_b >= MAX_VARS || n_s >= MAX_VARS || n_in >= MAX_VARS ||
            n_out >= MAX_VARS)
            usage("more than 64 specs of one kind");
        const char *value = rest + 1;
        switch (kind) {
        case 'p': f_vr[n_f] = vr; f_val[n_f++] = number(a, value); break;
        case 'i': i_vr[n_i] = vr; i_val[n_i++] = (fmi3Int32)number(a, value); break;
        case 'b':
            if (strcmp(value, "0") && strcmp(value, "1")) {
                snprintf(what, sizeof what, "bad spec %s: a Boolean is 0 or 1", a);
                usage(what);
            }
            b_vr[n_b] = vr;
            b_val[n_b++] = value[0] == '1';
            break;
        case 's': s_vr[n_s] = vr; s_val[n_s++] = value; break;
        case 'u': in_vr[n_in] = vr; in_val[n_in++] = number(a, value); break;
        case 'y': out_vr[n_out++] = vr; break;
        case 'c': clocked = 1; clock_vr = vr; break;
        default:
            snprintf(what, sizeof what, "bad spec %s: kind %c is none of p, i, b, s, u, y, c", a, kind);
            usage(what);
        }
    }

    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    char *xml = read_file(path);
    if (!xml) {
        snprintf(what, sizeof what, "cannot read %s: give the folder of an unzipped FMU", path);
        usage(what);
    }
    if (!attribute(xml, NULL, "fmiVersion", token, sizeof token) || strncmp(token, "3.", 2) != 0) {
        snprintf(what, sizeof what, "%s: fmiVersion is not 3.x: this host runs FMI 3.0 FMUs only", path);
        usage(what);
    }
    if (!attribute(xml, "<CoSimulation", "modelIdentifier", identifier, sizeof identifier) ||
        !attribute(xml, NULL, "instantiationToken", token, sizeof token)) {
        snprintf(what, sizeof what, "%s has no <CoSimulation modelIdentifier> or no instantiationToken", path);
        usage(what);
    }
    free(xml);

    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", dir, identifier);
    snprintf(resources, sizeof resources, "%s/resources/", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "fmi3_host: cannot load %s: %s\n", path, dlerror());
        return 1;
    }
    fmi3InstantiateCoSimulationTYPE *instantiate = symbol(lib, "fmi3InstantiateCoSimulation");
    fmi3EnterInitializationModeTYPE *enter = symbol(lib, "fmi3EnterInitializationMode");
    fmi3ExitInitializationModeTYPE *exit_init = symbol(lib, "fmi3ExitInitializationMode");
    fmi3TerminateTYPE *terminate = symbol(lib, "fmi3Terminate");
    fmi3FreeInstanceTYPE *free_instance = symbol(lib, "fmi3FreeInstance");
    fmi3SetFloat64TYPE *set_float64 = symbol(lib, "fmi3SetFloat64");
    fmi3GetFloat64TYPE *get_float64 = symbol(lib, "fmi3GetFloat64");
    fmi3SetInt32TYPE *set_int32 = symbol(lib, "fmi3SetInt32");
    fmi3SetBooleanTYPE *set_boolean = symbol(lib, "fmi3SetBoolean");
    fmi3SetStringTYPE *set_string = symbol(lib, "fmi3SetString");
    fmi3DoStepTYPE *do_step = symbol(lib, "fmi3DoStep");

    fmi3Instance c = instantiate("instance", token, resources, fmi3False, fmi3True, clocked ? fmi3True : fmi3False,
                                 fmi3False, NULL, 0, (fmi3InstanceEnvironment) "instance", logger, NULL);
    if (!c) {
        fprintf(stderr, "fmi3_host: fmi3InstantiateCoSimulation returned NULL\n");
        return 1;
    }
    if (n_f) check(set_float64(c, f_vr, n_f, f_val, n_f), "fmi3SetFloat64 (start values)");
    if (n_i) check(set_int32(c, i_vr, n_i, i_val, n_i), "fmi3SetInt32 (start values)");
    if (n_b) check(set_boolean(c, b_vr, n_b, b_val, n_b), "fmi3SetBoolean (start values)");
    if (n_s) check(set_string(c, s_vr, n_s, s_val, n_s), "fmi3SetString (start values)");
    check(enter(c, fmi3False, 0.0, 0.0, fmi3True, n_steps * h), "fmi3EnterInitializationMode");
    if (n_in) check(set_float64(c, in_vr, n_in, in_val, n_in), "fmi3SetFloat64 (inputs)");
    if (clocked) {
        long per = 0;
        double Ts = 0.0;
        fmi3IntervalQualifier qualifier;
        fmi3GetIntervalDecimalTYPE *get_interval = symbol(lib, "fmi3GetIntervalDecimal");
        fmi3EnterEventModeTYPE *enter_event = symbol(lib, "fmi3EnterEventMode");
        fmi3SetClockTYPE *set_clock = symbol(lib, "fmi3SetClock");
        fmi3UpdateDiscreteStatesTYPE *update = symbol(lib, "fmi3UpdateDiscreteStates");
        fmi3EnterStepModeTYPE *enter_step = symbol(lib, "fmi3EnterStepMode");
        check(get_interval(c, &clock_vr, 1, &Ts, &qualifier), "fmi3GetIntervalDecimal");
        per = (long)(Ts / h + 0.5);
        if (per < 1 || Ts / h - per > 1e-9 * per || per - Ts / h > 1e-9 * per) {
            fprintf(stderr, "fmi3_host: the clock's interval %.17g s is not a whole multiple of STEP %.17g s\n", Ts, h);
            return 2;
        }
        check(exit_init(c), "fmi3ExitInitializationMode");        /* eventModeUsed: now in event mode */
        printf("time");
        for (size_t j = 0; j < n_out; j++) printf(",vr%u", out_vr[j]);
        putchar('\n');
        for (long k = 0; k <= n_steps; k++) {
            fmi3Boolean event = fmi3False, stop = fmi3False, early = fmi3False, more, ended, nominals, values, defined;
            double reached = k * h, next;
            if (k % per == 0) {
                const fmi3Clock tick = fmi3True;
                if (k > 0) check(enter_event(c), "fmi3EnterEventMode");
                check(set_clock(c, &clock_vr, 1, &tick), "fmi3SetClock");
                if (n_in) check(set_float64(c, in_vr, n_in, in_val, n_in), "fmi3SetFloat64 (inputs)");
                check(update(c, &more, &ended, &nominals, &values, &defined, &next), "fmi3UpdateDiscreteStates");
                if (n_out) check(get_float64(c, out_vr, n_out, out_val, n_out), "fmi3GetFloat64");
                printf("%.17g", k * h);
                for (size_t j = 0; j < n_out; j++) printf(",%.17g", out_val[j]);
                putchar('\n');
                check(enter_step(c), "fmi3EnterStepMode");
            }
            if (k < n_steps) check(do_step(c, k * h, h, fmi3True, &event, &stop, &early, &reached), "fmi3DoStep");
        }
        check(terminate(c), "fmi3Terminate");
        free_instance(c);
        return 0;
    }
    check(exit_init(c), "fmi3ExitInitializationMode");
    printf("time");
    for (size_t j = 0; j < n_out; j++) printf(",vr%u", out_vr[j]);
    putchar('\n');
    for (long k = 0; k <= n_steps; k++) {
        double t = k * h, reached = t;
        fmi3Boolean event = fmi3False, stop = fmi3False, early = fmi3False;
        if (k > 0) {
            if (n_in) check(set_float64(c, in_vr, n_in, in_val, n_in), "fmi3SetFloat64 (inputs)");
            check(do_step(c, (k - 1) * h, h, fmi3True, &event, &stop, &early, &reached), "fmi3DoStep");
            if (stop) t = reached;
        }
        if (n_out) check(get_float64(c, out_vr, n_out, out_val, n_out), "fmi3GetFloat64");
        printf("%.17g", t);
        for (size_t j = 0; j < n_out; j++) printf(",%.17g", out_val[j]);
        putchar('\n');
        if (stop) {
            fprintf(stderr, "fmi3_host: the FMU ended the simulation at t = %.17g s (terminateSimulation)\n", t);
            break;
        }
    }
    check(terminate(c), "fmi3Terminate");
    free_instance(c);
    return 0;
}
