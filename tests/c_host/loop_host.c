/*
 * A small generic FMI 2.0 co-simulation master in C: it dlopens the binaries of unzipped FMUs,
 * connects Real outputs to Real inputs and steps them all at a fixed step, as cosim.master.loop.Master
 * does (same calls in the same order, so that the results agree to the last bit).
 *
 *   loop_host SYSTEM_FILE
 *
 * SYSTEM_FILE is plain text, one statement a line, '#' starts a comment, fields separated by
 * blanks:
 *
 *   fmu       NAME DIR MODEL_IDENTIFIER GUID   a component (instance NAME) of the FMU unzipped in DIR
 *   real      NAME VR VALUE                    start values / parameters, set in initialization
 *   integer   NAME VR VALUE                      mode, one call each, in the order of the file
 *   boolean   NAME VR 0|1|true|false
 *   string    NAME VR TEXT                     TEXT: the rest of the line, blanks at its ends removed
 *   connect   SRC VR DST VR                    Real output of SRC -> Real input of DST
 *   order     NAME NAME ...                    stepping order (default: the order of the fmu lines)
 *   algorithm gauss-seidel|jacobi              default gauss-seidel
 *   step      H                                communication step [s]
 *   steps     N                                number of steps
 *   output    NAME VR [VR ...]                 Real variables printed per row, in this order
 *
 * The calls, as cosim/master/loop.py makes them:
 *   for each component (fmu lines' order): fmi2Instantiate (co-simulation, resources file://DIR/resources,
 *       visible false, loggingOn true), fmi2SetupExperiment(no tolerance, start 0, no stop time),
 *       fmi2EnterInitializationMode;
 *   every start value, in the file's order: one fmi2SetReal/Integer/Boolean/String;
 *   for each component: fmi2ExitInitializationMode; then for each: fmi2GetReal of its outputs;
 *   step k = 0 .. N-1, t = k H:
 *     gauss-seidel: for each component in `order`: fmi2SetReal of its inputs from the latest
 *                   outputs, fmi2DoStep(t, H, true), fmi2GetReal of its outputs;
 *     jacobi:       all fmi2SetReal, then all fmi2DoStep, then all fmi2GetReal, in `order`;
 *   for each component: fmi2Terminate, fmi2FreeInstance.
 * "Its outputs" are the sources of its connections and its `output` variables, in one call.
 *
 * Prints N + 1 rows "t v1 v2 ..." (%.17g, tab separated): after initialisation and after each step,
 * t = k H. Every log message goes to stderr.
 *
 * Exit status: 0 done; 1 a call returned a status above fmi2Warning (or logged an error while it
 * returned OK or warning), or an FMU could not be loaded: the call, component and time are printed;
 * 2 bad usage or a bad system file; 3 the run was done but a log message came with a NULL
 * category, instance name or message (each is printed as "NULL category from INSTANCE" etc.).
 *
 * Build: gcc -O2 -Wall -Werror -o loop_host loop_host.c -ldl
 */
#define _XOPEN_SOURCE 700
#include <ctype.h>
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_host.h"

#define MAX_FMUS 32
#define MAX_IO 256          /* inputs, read outputs, printed outputs per system */
#define MAX_STARTS 1024
#define MAX_LINE 8192
#define MAX_TEXT 4096

enum { REAL, INTEGER, BOOLEAN, STRING };
static const char *const TYPE_NAMES[] = {"real", "integer", "boolean", "string"};
static const char *const SETTER_NAMES[] = {"fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString"};

typedef struct {
    char name[256], dir[PATH_MAX], identifier[256], guid[256];
    void *lib;
    fmi2Component c;
    Instantiate instantiate;
    SetupExperiment setup;
    NoArg enter, exit_init, terminate;
    FreeInstance free_instance;
    SetReal set_real;
    GetReal get_real;
    SetInt set_integer, set_boolean;
    SetString set_string;
    DoStep do_step;
    fmi2CallbackFunctions callbacks;
    int worst_logged;                       /* worst status logged since the last call began */
    /* inputs: in_vr[j] is set from buffer[in_src[j]] */
    fmi2ValueReference in_vr[MAX_IO];
    double in_val[MAX_IO];
    int in_src[MAX_IO];                     /* while parsing: the source component */
    fmi2ValueReference in_src_vr[MAX_IO];   /* while parsing: the source value reference */
    size_t n_in;
    /* outputs read after each step into buffer[out_at .. out_at + n_out) */
    fmi2ValueReference out_vr[MAX_IO];
    size_t n_out, out_at;
} Component;

typedef struct {
    int comp, type;
    fmi2ValueReference vr;
    double real;
    int integer;
    char *text;
} Start;

static Component comps[MAX_FMUS];
static int n_comps = 0;
static Start starts[MAX_STARTS];
static int n_starts = 0;
static int order[MAX_FMUS], n_order = 0;
static int jacobi = 0;
static double h = 0.0;
static long n_steps = -1;
static int print_comp[MAX_IO];
static fmi2ValueReference print_vr[MAX_IO];
static int print_at[MAX_IO];
static size_t n_print = 0;
static double buffer[MAX_IO];
static size_t n_buffer = 0;
static int null_seen = 0;

/* --- callbacks ----------------------------------------------------------------------- */
static void logger(void *env, const char *instance, fmi2Status status, const char *category,
                   const char *message, ...)
{
    Component *comp = (Component *)env;
    const char *who = instance ? instance : comp ? comp->name : "?";
    if (!instance) {
        fprintf(stderr, "NULL instance name from %s\n", comp ? comp->name : "an unknown component");
        null_seen = 1;
    }
    if (!category) {
        fprintf(stderr, "NULL category from %s\n", who);
        null_seen = 1;
    }
    if (!message) {
        fprintf(stderr, "NULL message from %s\n", who);
        null_seen = 1;
    }
    if (comp && status > comp->worst_logged) comp->worst_logged = status;
    fprintf(stderr, "[%d] %s (%s): ", status, who, category ? category : "NULL");
    if (message) {
        va_list args;
        va_start(args, message);
        vfprintf(stderr, message, args);
        va_end(args);
    }
    fputc('\n', stderr);
}

/* --- checks --------------------------------------------------------------------------- */
static void before(Component *comp)
{
    comp->worst_logged = 0;
}

static void check(Component *comp, fmi2Status status, const char *call, double t)
{
    if (status > 1) {
        fprintf(stderr, "host: %s of %s at t = %.17g returned status %d\n", call, comp->name, t, status);
        fflush(stdout);
        exit(1);
    }
    if (comp->worst_logged > 2) {
        fprintf(stderr, "host: %s of %s at t = %.17g returned status %d but logged status %d\n", call,
                comp->name, t, status, comp->worst_logged);
        fflush(stdout);
        exit(1);
    }
}

static void *symbol(Component *comp, const char *name)
{
    void *f = dlsym(comp->lib, name);
    if (!f) {
        fprintf(stderr, "host: %s: %s not found: %s\n", comp->name, name, dlerror());
        exit(1);
    }
    return f;
}

/* --- the system file ------------------------------------------------------------------- */
static const char *file_name;
static int line_no;

static void bad(const char *fmt, ...)
{
    va_list args;
    fprintf(stderr, "host: %s:%d: ", file_name, line_no);
    va_start(args, fmt);
    vfprintf(stderr, fmt, args);
    va_end(args);
    fputc('\n', stderr);
    exit(2);
}

static char *next_token(char **s)
{
    char *p = *s;
    while (*p && isspace((unsigned char)*p)) p++;
    if (!*p) {
        *s = p;
        return NULL;
    }
    char *start = p;
    while (*p && !isspace((unsigned char)*p)) p++;
    if (*p) *p++ = '\0';
    *s = p;
    return start;
}

static char *need(char **s, const char *what)
{
    char *t = next_token(s);
    if (!t) bad("missing %s", what);
    return t;
}

static void no_more(char **s)
{
    char *t = next_token(s);
    if (t) bad("unexpected '%s'", t);
}

static void copy(char *dst, size_t cap, const char *src, const char *what)
{
    if (strlen(src) >= cap) bad("%s is too long", what);
    strcpy(dst, src);
}

static int component(const char *name)
{
    for (int i = 0; i < n_comps; i++)
        if (strcmp(comps[i].name, name) == 0) return i;
    bad("unknown component '%s'", name);
    return -1;
}

static fmi2ValueReference parse_vr(const char *s)
{
    char *end;
    errno = 0;
    unsigned long v = strtoul(s, &end, 10);
    if (!isdigit((unsigned char)s[0]) || *end || errno || v > 0xFFFFFFFFul) bad("bad value reference '%s'", s);
    return (fmi2ValueReference)v;
}

static double parse_real(const char *s)
{
    char *end;
    errno = 0;
    double v = strtod(s, &end);
    if (end == s || *end || errno == ERANGE) bad("bad number '%s'", s);
    return v;
}

static long parse_long(const char *s)
{
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (end == s || *end || errno) bad("bad integer '%s'", s);
    return v;
}

static void parse(const char *path)
{
    char line[MAX_LINE];
    FILE *f = fopen(path, "r");
    file_name = path;
    line_no = 0;
    if (!f) {
        fprintf(stderr, "host: cannot open %s\n", path);
        exit(2);
    }
    while (fgets(line, sizeof line, f)) {
        line_no++;
        size_t len = strlen(line);
        if (len == sizeof line - 1 && line[len - 1] != '\n') bad("line too long");
        char *hash = strchr(line, '#');
        if (hash) *hash = '\0';
        char *s = line;
        char *kw = next_token(&s);
        if (!kw) continue;
        if (strcmp(kw, "fmu") == 0) {
            if (n_comps >= MAX_FMUS) bad("too many fmu lines");
            Component *c = &comps[n_comps];
            copy(c->name, sizeof c->name, need(&s, "component name"), "component name");
            for (int i = 0; i < n_comps; i++)
                if (strcmp(comps[i].name, c->name) == 0) bad("component '%s' twice", c->name);
            copy(c->dir, sizeof c->dir, need(&s, "FMU folder"), "FMU folder");
            copy(c->identifier, sizeof c->identifier, need(&s, "model identifier"), "model identifier");
            copy(c->guid, sizeof c->guid, need(&s, "GUID"), "GUID");
            no_more(&s);
            n_comps++;
        } else if (strcmp(kw, "real") == 0 || strcmp(kw, "integer") == 0 || strcmp(kw, "boolean") == 0 ||
                   strcmp(kw, "string") == 0) {
            if (n_starts >= MAX_STARTS) bad("too many start values");
            Start *st = &starts[n_starts];
            st->type = kw[0] == 'r' ? REAL : kw[0] == 'i' ? INTEGER : kw[0] == 'b' ? BOOLEAN : STRING;
            st->comp = component(need(&s, "component name"));
            st->vr = parse_vr(need(&s, "value reference"));
            if (st->type == STRING) {
                while (*s && isspace((unsigned char)*s)) s++;
                char *end = s + strlen(s);
                while (end > s && isspace((unsigned char)end[-1])) *--end = '\0';
                if (strlen(s) >= MAX_TEXT) bad("string value too long");
                st->text = strdup(s);
            } else {
                char *v = need(&s, "value");
                if (st->type == REAL) st->real = parse_real(v);
                else if (st->type == INTEGER) {
                    long x = parse_long(v);
                    if (x < INT_MIN || x > INT_MAX) bad("integer %s out of range", v);
                    st->integer = (int)x;
                } else if (!strcmp(v, "1") || !strcmp(v, "true")) st->integer = 1;
                else if (!strcmp(v, "0") || !strcmp(v, "false")) st->integer = 0;
                else bad("bad boolean '%s'", v);
                no_more(&s);
            }
            n_starts++;
        } else if (strcmp(kw, "connect") == 0) {
            int src = component(need(&s, "source component"));
            fmi2ValueReference svr = parse_vr(need(&s, "source value reference"));
            int dst = component(need(&s, "destination component"));
            fmi2ValueReference dvr = parse_vr(need(&s, "destination value reference"));
            no_more(&s);
            Component *d = &comps[dst];
            for (size_t j = 0; j < d->n_in; j++)
                if (d->in_vr[j] == dvr) bad("input %s %u is connected twice", d->name, dvr);
            if (d->n_in >= MAX_IO) bad("too many connections");
            d->in_vr[d->n_in] = dvr;
            d->in_src[d->n_in] = src;              /* made a buffer position in layout() */
            d->in_src_vr[d->n_in] = svr;
            d->n_in++;
        } else if (strcmp(kw, "order") == 0) {
            char *t;
            n_order = 0;
            while ((t = next_token(&s))) {
                if (n_order >= MAX_FMUS) bad("order names too many components");
                order[n_order++] = component(t);
            }
        } else if (strcmp(kw, "algorithm") == 0) {
            char *a = need(&s, "algorithm");
            if (strcmp(a, "jacobi") == 0) jacobi = 1;
            else if (strcmp(a, "gauss-seidel") == 0) jacobi = 0;
            else bad("unknown algorithm '%s': use gauss-seidel or jacobi", a);
            no_more(&s);
        } else if (strcmp(kw, "step") == 0) {
            h = parse_real(need(&s, "step"));
            no_more(&s);
            if (!(h > 0.0)) bad("step must be > 0");
        } else if (strcmp(kw, "steps") == 0) {
            n_steps = parse_long(need(&s, "number of steps"));
            no_more(&s);
            if (n_steps < 0) bad("steps must be >= 0");
        } else if (strcmp(kw, "output") == 0) {
            int c = component(need(&s, "component name"));
            char *t = need(&s, "value reference");
            do {
                if (n_print >= MAX_IO) bad("too many outputs");
                print_comp[n_print] = c;
                print_vr[n_print++] = parse_vr(t);
            } while ((t = next_token(&s)));
        } else {
            bad("unknown statement '%s'", kw);
        }
    }
    fclose(f);
    line_no = 0;
    if (!n_comps) bad("no fmu line");
    if (!(h > 0.0)) bad("no step line");
    if (n_steps < 0) bad("no steps line");
    if (!n_order) {
        for (int i = 0; i < n_comps; i++) order[i] = i;
        n_order = n_comps;
    }
    if (n_order != n_comps) bad("order must name every component exactly once");
    for (int i = 0; i < n_order; i++)
        for (int j = 0; j < i; j++)
            if (order[i] == order[j]) bad("order names %s twice", comps[order[i]].name);
}

/* Position of (component, vr) among the values read, adding it to the component's reads. */
static size_t read_slot(int c, fmi2ValueReference vr)
{
    Component *comp = &comps[c];
    for (size_t j = 0; j < comp->n_out; j++)
        if (comp->out_vr[j] == vr) return j;
    if (comp->n_out >= MAX_IO) bad("too many outputs of %s", comp->name);
    comp->out_vr[comp->n_out] = vr;
    return comp->n_out++;
}

/* One buffer for every value read, component by component (as the master lays it out). */
static void layout(void)
{
    size_t src_slot[MAX_FMUS][MAX_IO];
    size_t print_slot[MAX_IO];
    for (size_t i = 0; i < n_print; i++) print_slot[i] = read_slot(print_comp[i], print_vr[i]);
    for (int c = 0; c < n_comps; c++)
        for (size_t j = 0; j < comps[c].n_in; j++)
            src_slot[c][j] = read_slot(comps[c].in_src[j], comps[c].in_src_vr[j]);
    for (int c = 0; c < n_comps; c++) {
        comps[c].out_at = n_buffer;
        n_buffer += comps[c].n_out;
        if (n_buffer > MAX_IO) bad("too many values read");
    }
    for (int c = 0; c < n_comps; c++)
        for (size_t j = 0; j < comps[c].n_in; j++) {
            comps[c].in_src[j] = (int)(comps[comps[c].in_src[j]].out_at + src_slot[c][j]);
        }
    for (size_t i = 0; i < n_print; i++) print_at[i] = (int)(comps[print_comp[i]].out_at + print_slot[i]);
}

/* file:// URI of DIR/resources, percent-encoded as Python's pathlib as_uri (fmpy) does. */
static void resource_uri(const char *dir, char *out, size_t cap)
{
    char abs[PATH_MAX], path[PATH_MAX + 16];
    if (!realpath(dir, abs)) {
        fprintf(stderr, "host: FMU folder %s: %s\n", dir, strerror(errno));
        exit(1);
    }
    snprintf(path, sizeof path, "%s/resources", abs);
    size_t n = (size_t)snprintf(out, cap, "file://");
    for (const unsigned char *p = (const unsigned char *)path; *p; p++) {
        if (n + 4 >= cap) {
            fprintf(stderr, "host: path %s too long\n", path);
            exit(1);
        }
        if (isalnum(*p) || strchr("/_.-~", *p)) out[n++] = (char)*p;
        else n += (size_t)sprintf(out + n, "%%%02X", *p);
    }
    out[n] = '\0';
}

/* A function pointer from dlsym, without ISO C's object-to-function pointer cast. */
#define LOAD(field, name) do { void *p_ = symbol(comp, name); \
                               memcpy(&comp->field, &p_, sizeof comp->field); } while (0)

static void load(Component *comp)
{
    char path[PATH_MAX + 512];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", comp->dir, comp->identifier);
    comp->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!comp->lib) {
        fprintf(stderr, "host: %s: cannot load %s: %s\n", comp->name, path, dlerror());
        exit(1);
    }
    LOAD(instantiate, "fmi2Instantiate");
    LOAD(setup, "fmi2SetupExperiment");
    LOAD(enter, "fmi2EnterInitializationMode");
    LOAD(exit_init, "fmi2ExitInitializationMode");
    LOAD(terminate, "fmi2Terminate");
    LOAD(free_instance, "fmi2FreeInstance");
    LOAD(set_real, "fmi2SetReal");
    LOAD(get_real, "fmi2GetReal");
    LOAD(set_integer, "fmi2SetInteger");
    LOAD(set_boolean, "fmi2SetBoolean");
    LOAD(set_string, "fmi2SetString");
    LOAD(do_step, "fmi2DoStep");
}

static void set_inputs(Component *c, double t)
{
    if (!c->n_in) return;
    for (size_t j = 0; j < c->n_in; j++) c->in_val[j] = buffer[c->in_src[j]];
    before(c);
    check(c, c->set_real(c->c, c->in_vr, c->n_in, c->in_val), "fmi2SetReal (inputs)", t);
}

static void do_step(Component *c, double t)
{
    before(c);
    check(c, c->do_step(c->c, t, h, 1), "fmi2DoStep", t);
}

static void get_outputs(Component *c, double t)
{
    if (!c->n_out) return;
    before(c);
    check(c, c->get_real(c->c, c->out_vr, c->n_out, buffer + c->out_at), "fmi2GetReal", t);
}

static void print_row(long k)
{
    printf("%.17g", (double)k * h);
    for (size_t i = 0; i < n_print; i++) printf("\t%.17g", buffer[print_at[i]]);
    putchar('\n');
}

int main(int argc, char **argv)
{
    char uri[3 * PATH_MAX + 32], call[512];
    if (argc != 2) {
        fprintf(stderr, "usage: loop_host SYSTEM_FILE\n");
        return 2;
    }
    parse(argv[1]);
    layout();

    for (int i = 0; i < n_comps; i++) {
        Component *c = &comps[i];
        load(c);
        resource_uri(c->dir, uri, sizeof uri);
        c->callbacks = (fmi2CallbackFunctions){logger, calloc, free, NULL, c};
        before(c);
        c->c = c->instantiate(c->name, 1 /* fmi2CoSimulation */, c->guid, uri, &c->callbacks,
                              0 /* visible */, 1 /* loggingOn */);
        if (!c->c) {
            fprintf(stderr, "host: fmi2Instantiate of %s at t = 0 failed\n", c->name);
            return 1;
        }
        before(c);
        check(c, c->setup(c->c, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment", 0.0);
        before(c);
        check(c, c->enter(c->c), "fmi2EnterInitializationMode", 0.0);
    }
    for (int i = 0; i < n_starts; i++) {
        Start *st = &starts[i];
        Component *c = &comps[st->comp];
        fmi2Status status;
        before(c);
        switch (st->type) {
        case REAL: status = c->set_real(c->c, &st->vr, 1, &st->real); break;
        case INTEGER: status = c->set_integer(c->c, &st->vr, 1, &st->integer); break;
        case BOOLEAN: status = c->set_boolean(c->c, &st->vr, 1, &st->integer); break;
        default: status = c->set_string(c->c, &st->vr, 1, (const char *const *)&st->text); break;
        }
        snprintf(call, sizeof call, "%s (%s start value, vr %u)", SETTER_NAMES[st->type],
                 TYPE_NAMES[st->type], st->vr);
        check(c, status, call, 0.0);
    }
    for (int i = 0; i < n_comps; i++) {
        before(&comps[i]);
        check(&comps[i], comps[i].exit_init(comps[i].c), "fmi2ExitInitializationMode", 0.0);
    }
    for (int i = 0; i < n_comps; i++) get_outputs(&comps[i], 0.0);
    print_row(0);

    for (long k = 0; k < n_steps; k++) {
        double t = (double)k * h;
        if (!jacobi) {
            for (int i = 0; i < n_order; i++) {
                Component *c = &comps[order[i]];
                set_inputs(c, t);
                do_step(c, t);
                get_outputs(c, t + h);
            }
        } else {
            for (int i = 0; i < n_order; i++) set_inputs(&comps[order[i]], t);
            for (int i = 0; i < n_order; i++) do_step(&comps[order[i]], t);
            for (int i = 0; i < n_order; i++) get_outputs(&comps[order[i]], t + h);
        }
        print_row(k + 1);
    }

    for (int i = 0; i < n_comps; i++) {
        Component *c = &comps[i];
        before(c);
        check(c, c->terminate(c->c), "fmi2Terminate", (double)n_steps * h);
        c->free_instance(c->c);
        c->c = NULL;
    }
    for (int i = 0; i < n_starts; i++) free(starts[i].text);
    fflush(stdout);
    if (null_seen) {
        fprintf(stderr, "host: log messages came with a NULL category, instance name or message\n");
        return 3;
    }
    return 0;
}
