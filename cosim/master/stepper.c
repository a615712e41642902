/* The stepping loop of cosim.master.loop.Master in C (the native loop).
 *
 * Compiled on first use by cosim/master/loop.py (_native_stepper) and called through ctypes.CDLL, so the
 * GIL is released while it runs; every FMU call goes through the function pointers fmpy loaded
 * from the FMU's binary (pythonfmu's export library takes the GIL itself at every call).
 *
 * cosim_run_rows steps from the step count *k to the rows row0 .. row1 - 1: row r is at step
 * min(r * every, n_steps), and after reaching it the recorded columns keep[0 .. n_keep - 1] of the
 * shared output buffer are copied into data[r * n_keep ...]. Before the step from step count k, the
 * input signals' values signals[k * n_signals ...] are copied to signal_slots[0 .. n_signals - 1] (the
 * buffer's last slots, which the inputs they feed read). After each step, from step count k to k + 1, the
 * judged columns judged[0 .. n_judged - 1] of the buffer are copied into full[(k + 1) * n_judged ...]
 * (the columns kept at every step whatever every; none when n_judged is 0). Time is t = start_time + k * h, as
 * Python computes it. Gauss-Seidel steps each component in the plan's order (SetReal of its
 * inputs from the buffer, an input whose connection has a Linear transform as factor * value +
 * offset; DoStep; GetReal of its outputs into the buffer); Jacobi makes all SetReal calls, then
 * all DoStep calls, then all GetReal calls. Integer (and Enumeration) and Boolean variables are
 * held in the buffer as doubles too (a number, 0 or 1): after SetReal come fmi2SetInteger and
 * fmi2SetBoolean of the component's discrete inputs (each through its value map, if it has one),
 * after GetReal fmi2GetInteger and fmi2GetBoolean, whose values are copied into the buffer.
 * String variables are held in the buffer as their index in the run's table of String values
 * (cosim_strings, shared with Python): fmi2SetString comes last of the sets, with the table's
 * copies of the sources' values; fmi2GetString last of the gets, each value copied into the
 * table unless it equals the one its slot holds (an FMU's string is valid only until its next call).
 * The first status > fmi2Warning stops the loop: *failure holds the component's index in the plan,
 * the call and the status; a value a strict map does not hold stops it too (call MAP, with the
 * discrete group, the input and the value).
 * Returns the number of rows recorded; *k is the step count reached (the failing step's). */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

typedef int (*cosim_set_real)(void *, const unsigned int *, size_t, const double *);
typedef int (*cosim_do_step)(void *, double, double, int);
typedef int (*cosim_get_real)(void *, const unsigned int *, size_t, double *);
typedef int (*cosim_set_int)(void *, const unsigned int *, size_t, const int *);
typedef int (*cosim_get_int)(void *, const unsigned int *, size_t, int *);

typedef int (*cosim_set_str)(void *, const unsigned int *, size_t, const char *const *);
typedef int (*cosim_get_str)(void *, const unsigned int *, size_t, const char **);

/* The String values of a run: items[0 .. n - 1], each a malloc'ed copy. */
typedef struct {
    char **items;
    int64_t n, cap;
} cosim_strings;

/* The String variables of one component. */
typedef struct {
    cosim_set_str set;            /* fmi2SetString */
    cosim_get_str get;            /* fmi2GetString */
    const unsigned int *in_vr;    /* inputs: value references, */
    const char **in_val;          /* their values (the table's copies), */
    const int64_t *in_src;        /* index in the buffer of each input's source */
    size_t n_in;
    const unsigned int *out_vr;   /* outputs read: value references, */
    const char **out_val;         /* the FMU's strings, */
    const int64_t *out_dst;       /* and where in the buffer their index goes */
    size_t n_out;
    cosim_strings *strings;       /* the run's table */
} cosim_text;

/* Append a copy of s to the table: its index, or -1 without memory. */
int64_t cosim_strings_add(cosim_strings *t, const char *s) {
    if (t->n == t->cap) {
        int64_t cap = t->cap ? 2 * t->cap : 64;
        char **items = realloc(t->items, (size_t)cap * sizeof *items);
        if (!items) return -1;
        t->items = items;
        t->cap = cap;
    }
    size_t len = strlen(s);
    char *copy = malloc(len + 1);
    if (!copy) return -1;
    memcpy(copy, s, len + 1);
    t->items[t->n] = copy;
    return t->n++;
}

/* Free the table's copies (the table is empty again). */
void cosim_strings_free(cosim_strings *t) {
    for (int64_t i = 0; i < t->n; i++) free(t->items[i]);
    free(t->items);
    t->items = NULL;
    t->n = t->cap = 0;
}

/* The Integer (and Enumeration) or the Boolean variables of one component. */
typedef struct {
    cosim_set_int set;            /* fmi2SetInteger or fmi2SetBoolean */
    cosim_get_int get;            /* fmi2GetInteger or fmi2GetBoolean */
    const unsigned int *in_vr;    /* inputs: value references, */
    int *in_val;                  /* their values, set from the buffer, */
    const int64_t *in_src;        /* index in the buffer of each input's source, */
    const int64_t *in_map;        /* each input's value map (-1: none), */
    size_t n_in;
    const double *pairs;          /* map m: (from, to) pairs pairs[2 * map_start[m] .. 2 * map_start[m + 1]) */
    const int64_t *map_start;
    const int64_t *strict;        /* map m stops the run on a value it does not hold, else passes it on */
    const unsigned int *out_vr;   /* outputs read: value references, */
    int *out_val;                 /* their values, */
    const int64_t *out_dst;       /* and where in the buffer they go */
    size_t n_out;
    int64_t boolean;              /* 1: Boolean (the buffer holds 0 or 1, an input gets fmi2True or fmi2False) */
} cosim_discrete;

typedef struct {
    void *handle;                 /* the fmi2Component */
    cosim_set_real set_real;
    cosim_do_step do_step;
    cosim_get_real get_real;
    const unsigned int *in_vr;    /* value references of the connected inputs */
    double *in_val;               /* their values, taken from the buffer before SetReal */
    const int64_t *in_src;        /* index in the buffer of each input's source */
    size_t n_in;
    const int64_t *scaled;        /* the inputs whose connection has a Linear transform */
    const double *scale;          /* their factor and offset, two per input */
    size_t n_scaled;
    const unsigned int *out_vr;   /* value references of the outputs read */
    double *out_val;              /* their slice of the buffer */
    size_t n_out;
    int64_t discrete;             /* 1: the Integer and Boolean groups below have variables */
    cosim_discrete groups[2];     /* Integer (and Enumeration), Boolean */
    int64_t texts;                /* 1: the String group below has variables */
    cosim_text text;
} cosim_component;

typedef struct {
    int64_t component;            /* index in the plan */
    int64_t call;                 /* SET, STEP, GET, SET_INT, GET_INT, SET_BOOL, GET_BOOL, MAP, SET_STR,
                                     GET_STR, or NO_MEMORY (a String could not be copied) */
    int64_t status;
    int64_t group;                /* MAP: the discrete group (0 Integer, 1 Boolean), */
    int64_t input;                /* the input, */
    double value;                 /* and the value the map does not hold */
} cosim_failure;

enum { SET = 0, STEP = 1, GET = 2, SET_INT = 3, GET_INT = 4, SET_BOOL = 5, GET_BOOL = 6, MAP = 7, SET_STR = 8,
       GET_STR = 9, NO_MEMORY = 10 };

static int set_inputs(const cosim_component *c, const double *buf) {
    for (size_t j = 0; j < c->n_in; j++) c->in_val[j] = buf[c->in_src[j]];
    for (size_t i = 0; i < c->n_scaled; i++) {
        double *v = &c->in_val[c->scaled[i]];
        *v = c->scale[2 * i] * *v + c->scale[2 * i + 1];
    }
    return c->set_real(c->handle, c->in_vr, c->n_in, c->in_val);
}

/* Set the discrete inputs of c from the buffer; 0, or 1 after filling *failure (component i). */
static int set_discrete(const cosim_component *c, int64_t i, const double *buf, cosim_failure *failure) {
    for (int64_t g = 0; g < 2; g++) {
        const cosim_discrete *d = &c->groups[g];
        if (!d->n_in) continue;
        for (size_t j = 0; j < d->n_in; j++) {
            double v = buf[d->in_src[j]];
            int64_t m = d->in_map[j];
            if (m >= 0) {
                int64_t p = d->map_start[m], end = d->map_start[m + 1];
                while (p < end && d->pairs[2 * p] != v) p++;
                if (p < end) v = d->pairs[2 * p + 1];
                else if (d->strict[m]) {
                    failure->component = i; failure->call = MAP; failure->status = 0;
                    failure->group = g; failure->input = (int64_t)j; failure->value = v;
                    return 1;
                }
            }
            d->in_val[j] = d->boolean ? (v != 0.0) : (int)v;
        }
        int status = d->set(c->handle, d->in_vr, d->n_in, d->in_val);
        if (status > 1) {
            failure->component = i; failure->call = g ? SET_BOOL : SET_INT; failure->status = status;
            return 1;
        }
    }
    return 0;
}

/* Get the discrete outputs of c into the buffer; 0, or 1 after filling *failure (component i). */
static int get_discrete(const cosim_component *c, int64_t i, double *buf, cosim_failure *failure) {
    for (int64_t g = 0; g < 2; g++) {
        const cosim_discrete *d = &c->groups[g];
        if (!d->n_out) continue;
        int status = d->get(c->handle, d->out_vr, d->n_out, d->out_val);
        if (status > 1) {
            failure->component = i; failure->call = g ? GET_BOOL : GET_INT; failure->status = status;
            return 1;
        }
        for (size_t j = 0; j < d->n_out; j++)
            buf[d->out_dst[j]] = d->boolean ? (d->out_val[j] ? 1.0 : 0.0) : (double)d->out_val[j];
    }
    return 0;
}

/* Set the String inputs of c (component i) from the buffer; 0, or 1 after filling *failure. */
static int set_text(const cosim_component *c, int64_t i, const double *buf, cosim_failure *failure) {
    const cosim_text *x = &c->text;
    if (!x->n_in) return 0;
    for (size_t j = 0; j < x->n_in; j++) {
        int64_t code = (int64_t)buf[x->in_src[j]];
        x->in_val[j] = code >= 0 && code < x->strings->n ? x->strings->items[code] : "";
    }
    int status = x->set(c->handle, x->in_vr, x->n_in, x->in_val);
    if (status <= 1) return 0;
    failure->component = i; failure->call = SET_STR; failure->status = status;
    return 1;
}

/* Get the String outputs of c (component i) into the table and their indices into the buffer. */
static int get_text(const cosim_component *c, int64_t i, double *buf, cosim_failure *failure) {
    const cosim_text *x = &c->text;
    if (!x->n_out) return 0;
    int status = x->get(c->handle, x->out_vr, x->n_out, x->out_val);
    failure->component = i;
    if (status > 1) {
        failure->call = GET_STR; failure->status = status;
        return 1;
    }
    cosim_strings *t = x->strings;
    for (size_t j = 0; j < x->n_out; j++) {
        const char *s = x->out_val[j] ? x->out_val[j] : "";
        double *slot = &buf[x->out_dst[j]];
        int64_t code = (int64_t)*slot;
        if (code >= 0 && code < t->n && strcmp(t->items[code], s) == 0) continue;
        if ((code = cosim_strings_add(t, s)) < 0) {
            failure->call = NO_MEMORY; failure->status = 3;
            return 1;
        }
        *slot = (double)code;
    }
    return 0;
}

/* One step from t; 0, or 1 after filling *failure. */
static int step(const cosim_component *plan, int64_t n, int jacobi, double *buf, double t, double h,
                cosim_failure *failure) {
    int status;
#define FAIL(i, which) do { failure->component = (i); failure->call = (which); failure->status = status; \
                            return 1; } while (0)
    if (!jacobi) {
        for (int64_t i = 0; i < n; i++) {
            const cosim_component *c = &plan[i];
            if (c->n_in && (status = set_inputs(c, buf)) > 1) FAIL(i, SET);
            if (c->discrete && set_discrete(c, i, buf, failure)) return 1;
            if (c->texts && set_text(c, i, buf, failure)) return 1;
            if ((status = c->do_step(c->handle, t, h, 1)) > 1) FAIL(i, STEP);
            if (c->n_out && (status = c->get_real(c->handle, c->out_vr, c->n_out, c->out_val)) > 1) FAIL(i, GET);
            if (c->discrete && get_discrete(c, i, buf, failure)) return 1;
            if (c->texts && get_text(c, i, buf, failure)) return 1;
        }
        return 0;
    }
    for (int64_t i = 0; i < n; i++) {
        if (plan[i].n_in && (status = set_inputs(&plan[i], buf)) > 1) FAIL(i, SET);
        if (plan[i].discrete && set_discrete(&plan[i], i, buf, failure)) return 1;
        if (plan[i].texts && set_text(&plan[i], i, buf, failure)) return 1;
    }
    for (int64_t i = 0; i < n; i++)
        if ((status = plan[i].do_step(plan[i].handle, t, h, 1)) > 1) FAIL(i, STEP);
    for (int64_t i = 0; i < n; i++) {
        if (plan[i].n_out && (status = plan[i].get_real(plan[i].handle, plan[i].out_vr, plan[i].n_out,
                                                        plan[i].out_val)) > 1) FAIL(i, GET);
        if (plan[i].discrete && get_discrete(&plan[i], i, buf, failure)) return 1;
        if (plan[i].texts && get_text(&plan[i], i, buf, failure)) return 1;
    }
    return 0;
#undef FAIL
}

int64_t cosim_run_rows(const cosim_component *plan, int64_t n, int jacobi, double *buf,
                       double start_time, double h, int64_t *k, int64_t n_steps, int64_t every,
                       int64_t row0, int64_t row1, const int64_t *keep, int64_t n_keep, double *data,
                       const double *signals, int64_t n_signals, double *signal_slots, const int64_t *judged,
                       int64_t n_judged, double *full, cosim_failure *failure) {
    int64_t kk = *k;
    for (int64_t row = row0; row < row1; row++) {
        int64_t end = row * every < n_steps ? row * every : n_steps;
        for (; kk < end; kk++) {
            volatile double kh = (double)kk * h;       /* rounded as Python rounds k * h, never fused */
            for (int64_t i = 0; i < n_signals; i++) signal_slots[i] = signals[kk * n_signals + i];
            if (step(plan, n, jacobi, buf, start_time + kh, h, failure)) {
                *k = kk;
                return row - row0;
            }
            if (n_judged) {
                double *kept = full + (kk + 1) * n_judged;
                for (int64_t j = 0; j < n_judged; j++) kept[j] = buf[judged[j]];
            }
        }
        double *out = data + row * n_keep;
        for (int64_t j = 0; j < n_keep; j++) out[j] = buf[keep[j]];
    }
    *k = kk;
    return row1 - row0;
}
