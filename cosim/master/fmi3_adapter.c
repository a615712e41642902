/* An FMI 3.0 co-simulation instance behind the FMI 2.0 signatures the master's loops call.
 *
 * The master steps every component through the same six access functions and doStep, with FMI 2.0
 * signatures (handle, value references, count, values): fmi2SetReal, fmi2GetReal, fmi2SetInteger,
 * fmi2GetInteger, fmi2SetBoolean, fmi2GetBoolean, fmi2SetString, fmi2GetString, fmi2DoStep. For an
 * FMI 3.0 instance the handle is a cosim_fmi3 record and these functions forward to the FMU's own:
 *
 * - Real: Float64 variables in one fmi3SetFloat64/fmi3GetFloat64 (the values as they are); a
 *   Float32 variable through fmi3SetFloat32/fmi3GetFloat32, rounded to the nearest float on set.
 * - Integer: Int32 variables in one fmi3SetInt32/fmi3GetInt32; Int8, UInt8, Int16 and UInt16
 *   through their own functions, a value outside the type's range refused with fmi3Error; an
 *   Enumeration through fmi3SetInt64/fmi3GetInt64, its value within a C int.
 * - Boolean: the loop's ints (0 or 1) as fmi3Boolean (C bool) and back.
 * - String: fmi3SetString/fmi3GetString, the same char pointers.
 * - DoStep: fmi3DoStep with early return not allowed. An FMU that ends the simulation
 *   (terminateSimulation true) gives fmi2Discard here, and cosim_fmi3_terminated then says so,
 *   with its lastSuccessfulTime, as fmi2GetBooleanStatus(fmi2Terminated) and
 *   fmi2GetRealStatus(fmi2LastSuccessfulTime) do for FMI 2.0.
 * - An FMU with a periodic input clock gets the *_clocked access functions and doStep of the last
 *   section instead, which make its ticks in event mode; an FMU without one never runs them.
 *
 * The statuses are FMI 3.0's, whose numbers are FMI 2.0's (OK 0, Warning 1, Discard 2, Error 3,
 * Fatal 4); a call that forwards several calls returns the worst. A value the adapter refuses itself
 * (out of its type's range) is fmi3Error with its reason in cosim_fmi3_message. The value references
 * of every type are one table (FMI 3.0 value references are unique over all types), sorted.
 */
#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum kind { F64, F32, I8, U8, I16, U16, I32, ENUM64, BOOL, STR, N_KINDS };

typedef int (*set_fn)(void *, const uint32_t *, size_t, const void *, size_t);
typedef int (*get_fn)(void *, const uint32_t *, size_t, void *, size_t);
typedef int (*do_step_fn)(void *, double, double, bool, bool *, bool *, bool *, double *);
typedef int (*mode_fn)(void *);        /* fmi3ExitInitializationMode, fmi3EnterEventMode, fmi3EnterStepMode */
typedef int (*set_clock_fn)(void *, const uint32_t *, size_t, const bool *);
typedef int (*update_fn)(void *, bool *, bool *, bool *, bool *, bool *, double *);

typedef struct cosim_clock cosim_clock;

typedef struct {
    void *instance;
    set_fn set[N_KINDS];
    get_fn get[N_KINDS];
    do_step_fn do_step;
    uint32_t *vr;                 /* sorted */
    int32_t *kind;                /* of each vr */
    size_t n;
    int mixed_real;               /* it has Float32 variables: a Real call may need more than Float64's */
    int mixed_integer;            /* it has integers other than Int32: likewise for an Integer call */
    int terminated;
    double last_time;
    char message[256];
    cosim_clock *clock;           /* its periodic input clock; NULL: none (eventModeUsed false) */
} cosim_fmi3;

/* A new record for `instance`: the FMU's functions (set[k], get[k] for each kind: an FMI 3.0 library
 * has them all) and the kind of each value reference; NULL without memory. */
cosim_fmi3 *cosim_fmi3_new(void *instance, void *const *set, void *const *get, void *do_step,
                           const uint32_t *vr, const int32_t *kind, size_t n) {
    cosim_fmi3 *a = calloc(1, sizeof *a);
    if (!a) return NULL;
    a->vr = malloc((n ? n : 1) * sizeof *a->vr);
    a->kind = malloc((n ? n : 1) * sizeof *a->kind);
    if (!a->vr || !a->kind) {
        free(a->vr); free(a->kind); free(a);
        return NULL;
    }
    a->instance = instance;
    for (int k = 0; k < N_KINDS; k++) {
        a->set[k] = (set_fn)set[k];
        a->get[k] = (get_fn)get[k];
    }
    a->do_step = (do_step_fn)do_step;
    for (size_t i = 0; i < n; i++) {          /* insertion sort: a model's variables, once */
        size_t j = i;
        while (j > 0 && a->vr[j - 1] > vr[i]) {
            a->vr[j] = a->vr[j - 1];
            a->kind[j] = a->kind[j - 1];
            j--;
        }
        a->vr[j] = vr[i];
        a->kind[j] = kind[i];
    }
    a->n = n;
    for (size_t i = 0; i < n; i++) {
        a->mixed_real |= kind[i] == F32;
        a->mixed_integer |= kind[i] == I8 || kind[i] == U8 || kind[i] == I16 || kind[i] == U16 || kind[i] == ENUM64;
    }
    return a;
}

static void free_clock(cosim_fmi3 *a);

void cosim_fmi3_free(cosim_fmi3 *a) {
    if (!a) return;
    free_clock(a);
    free(a->vr);
    free(a->kind);
    free(a);
}

int cosim_fmi3_terminated(const cosim_fmi3 *a) { return a->terminated; }
double cosim_fmi3_last_time(const cosim_fmi3 *a) { return a->last_time; }
const char *cosim_fmi3_message(const cosim_fmi3 *a) { return a->message; }

static int kind_of(const cosim_fmi3 *a, uint32_t vr) {
    size_t lo = 0, hi = a->n;
    while (lo < hi) {
        size_t mid = (lo + hi) / 2;
        if (a->vr[mid] < vr) lo = mid + 1;
        else hi = mid;
    }
    return lo < a->n && a->vr[lo] == vr ? a->kind[lo] : -1;
}

static int worst(int a, int b) { return a > b ? a : b; }

static int refuse(cosim_fmi3 *a, const char *what, uint32_t vr, long long value) {
    snprintf(a->message, sizeof a->message, "%s: value reference %u: %lld is out of its type's range", what,
             (unsigned)vr, value);
    return 3;
}

/* true if every value reference is of kind k (then one batched call does); asked only of an FMU with
 * variables of more than one kind in the group, so an FMU of Float64 and Int32 variables alone is never
 * scanned per call */
static int all_of(const cosim_fmi3 *a, const uint32_t *vr, size_t n, int k) {
    for (size_t i = 0; i < n; i++)
        if (kind_of(a, vr[i]) != k) return 0;
    return 1;
}


int cosim_fmi3_set_real(cosim_fmi3 *a, const uint32_t *vr, size_t n, const double *v) {
    if (n == 0 || !a->mixed_real || all_of(a, vr, n, F64)) return a->set[F64](a->instance, vr, n, v, n);
    int status = 0;
    for (size_t i = 0; i < n && status <= 1; i++) {
        int k = kind_of(a, vr[i]);
        if (k == F32) {
            float f = (float)v[i];
            status = worst(status, a->set[F32](a->instance, &vr[i], 1, &f, 1));
        } else {
            status = worst(status, a->set[F64](a->instance, &vr[i], 1, &v[i], 1));
        }
    }
    return status;
}

int cosim_fmi3_get_real(cosim_fmi3 *a, const uint32_t *vr, size_t n, double *v) {
    if (n == 0 || !a->mixed_real || all_of(a, vr, n, F64)) return a->get[F64](a->instance, vr, n, v, n);
    int status = 0;
    for (size_t i = 0; i < n && status <= 1; i++) {
        if (kind_of(a, vr[i]) == F32) {
            float f = 0.0f;
            status = worst(status, a->get[F32](a->instance, &vr[i], 1, &f, 1));
            v[i] = (double)f;
        } else {
            status = worst(status, a->get[F64](a->instance, &vr[i], 1, &v[i], 1));
        }
    }
    return status;
}

static const char *const INT_SET[] = {[I8] = "fmi3SetInt8", [U8] = "fmi3SetUInt8", [I16] = "fmi3SetInt16",
                                      [U16] = "fmi3SetUInt16"};

int cosim_fmi3_set_integer(cosim_fmi3 *a, const uint32_t *vr, size_t n, const int *v) {
    if (n == 0 || !a->mixed_integer || all_of(a, vr, n, I32)) return a->set[I32](a->instance, vr, n, v, n);
    int status = 0;
    for (size_t i = 0; i < n && status <= 1; i++) {
        int k = kind_of(a, vr[i]);
        long long x = v[i];
        if (k == I32 || k < 0) {      /* a reference the table lacks: the FMU says what is wrong */
            status = worst(status, a->set[I32](a->instance, &vr[i], 1, &v[i], 1));
        } else if (k == ENUM64) {
            int64_t e = x;
            status = worst(status, a->set[ENUM64](a->instance, &vr[i], 1, &e, 1));
        } else if (k == I8 || k == U8 || k == I16 || k == U16) {
            long long lo = k == I8 ? INT8_MIN : k == I16 ? INT16_MIN : 0;
            long long hi = k == I8 ? INT8_MAX : k == U8 ? UINT8_MAX : k == I16 ? INT16_MAX : UINT16_MAX;
            if (x < lo || x > hi) return refuse(a, INT_SET[k], vr[i], x);
            union { int8_t i8; uint8_t u8; int16_t i16; uint16_t u16; } s;
            if (k == I8) s.i8 = (int8_t)x;
            else if (k == U8) s.u8 = (uint8_t)x;
            else if (k == I16) s.i16 = (int16_t)x;
            else s.u16 = (uint16_t)x;
            status = worst(status, a->set[k](a->instance, &vr[i], 1, &s, 1));
        } else {
            status = worst(status, a->set[I32](a->instance, &vr[i], 1, &v[i], 1));
        }
    }
    return status;
}

int cosim_fmi3_get_integer(cosim_fmi3 *a, const uint32_t *vr, size_t n, int *v) {
    if (n == 0 || !a->mixed_integer || all_of(a, vr, n, I32)) return a->get[I32](a->instance, vr, n, v, n);
    int status = 0;
    for (size_t i = 0; i < n && status <= 1; i++) {
        int k = kind_of(a, vr[i]);
        if (k == I32 || k < 0) {      /* a reference the table lacks: the FMU says what is wrong */
            status = worst(status, a->get[I32](a->instance, &vr[i], 1, &v[i], 1));
        } else if (k == ENUM64) {
            int64_t e = 0;
            status = worst(status, a->get[ENUM64](a->instance, &vr[i], 1, &e, 1));
            if (status <= 1 && (e < INT32_MIN || e > INT32_MAX)) {
                snprintf(a->message, sizeof a->message, "fmi3GetInt64: value reference %u: the Enumeration "
                         "value %lld is beyond a C int", (unsigned)vr[i], (long long)e);
                return 3;
            }
            v[i] = (int)e;
        } else if (k == I8 || k == U8 || k == I16 || k == U16) {
            union { int8_t i8; uint8_t u8; int16_t i16; uint16_t u16; } s = {0};
            status = worst(status, a->get[k](a->instance, &vr[i], 1, &s, 1));
            v[i] = k == I8 ? s.i8 : k == U8 ? s.u8 : k == I16 ? s.i16 : s.u16;
        } else {
            status = worst(status, a->get[I32](a->instance, &vr[i], 1, &v[i], 1));
        }
    }
    return status;
}

enum { CHUNK = 64 };

int cosim_fmi3_set_boolean(cosim_fmi3 *a, const uint32_t *vr, size_t n, const int *v) {
    bool b[CHUNK] = {false};
    int status = 0;
    for (size_t i0 = 0; i0 < n && status <= 1; i0 += CHUNK) {
        size_t m = n - i0 < CHUNK ? n - i0 : CHUNK;
        for (size_t i = 0; i < m; i++) b[i] = v[i0 + i] != 0;
        status = worst(status, a->set[BOOL](a->instance, vr + i0, m, b, m));
    }
    return n ? status : a->set[BOOL](a->instance, vr, 0, b, 0);
}

int cosim_fmi3_get_boolean(cosim_fmi3 *a, const uint32_t *vr, size_t n, int *v) {
    bool b[CHUNK] = {false};
    int status = 0;
    for (size_t i0 = 0; i0 < n && status <= 1; i0 += CHUNK) {
        size_t m = n - i0 < CHUNK ? n - i0 : CHUNK;
        status = worst(status, a->get[BOOL](a->instance, vr + i0, m, b, m));
        for (size_t i = 0; i < m; i++) v[i0 + i] = b[i] ? 1 : 0;
    }
    return n ? status : a->get[BOOL](a->instance, vr, 0, b, 0);
}

int cosim_fmi3_set_string(cosim_fmi3 *a, const uint32_t *vr, size_t n, const char *const *v) {
    return a->set[STR](a->instance, vr, n, v, n);
}

int cosim_fmi3_get_string(cosim_fmi3 *a, const uint32_t *vr, size_t n, const char **v) {
    return a->get[STR](a->instance, vr, n, (void *)v, n);
}

int cosim_fmi3_do_step(cosim_fmi3 *a, double t, double h, int no_set_prior) {
    bool event = false, terminate = false, early = false;
    double last = t + h;
    int status = a->do_step(a->instance, t, h, no_set_prior != 0, &event, &terminate, &early, &last);
    if (status <= 2 && terminate) {
        a->terminated = 1;
        a->last_time = last;
        return 2;                                   /* as FMI 2.0: discard, and terminated says why */
    }
    return status;
}

/* ---- an FMU with a periodic input clock ------------------------------------------------------
 *
 * Instantiated with eventModeUsed = true. Its clocked variables are set and got only in event mode
 * while the clock is active, or in initialisation mode (FMI 3.0), so the record's own access
 * functions (the *_clocked ones) keep the loop's values of clocked inputs (passing them on in
 * initialisation mode only) and, in step mode, answer the loop's gets of the other clocked
 * variables from the values read at the last tick; every other variable goes to the FMU as above.
 * The communication step is split into m sub-steps of equal length (m > 1 when it is a whole
 * multiple of the interval); a tick is at the start of sub-step s (counted from the start time) when
 * s >= q and (s - q) is a multiple of p. At a tick, in this order: fmi3EnterEventMode, fmi3SetClock
 * (active), the clocked inputs the loop has set (their last values), the gets of the other clocked
 * variables (kept), fmi3UpdateDiscreteStates (which deactivates the clock) until
 * discreteStatesNeedUpdate is false (at most MAX_ITERATIONS calls), fmi3EnterStepMode, then
 * fmi3DoStep of the sub-step. The event mode that fmi3ExitInitializationMode enters is held, when a
 * tick falls at the start time (q = 0), until the first step: that tick takes the clocked inputs the
 * loop gives the FMU for its first step (the other FMUs' outputs after their initialisation, as an
 * FMI 2.0 controller's first sample in its first fmi2DoStep does), not the values of the
 * initialisation exchange (an output may change when its FMU leaves initialisation). An FMU that asks for event mode itself (eventHandlingNeeded
 * from fmi3DoStep, or a nextEventTime at a sub-step's start) gets one, without a tick, at the start
 * of the next sub-step; a nextEventTime inside a sub-step is refused. terminateSimulation from
 * fmi3UpdateDiscreteStates ends the simulation as fmi3DoStep's does. */

enum { G_REAL, G_INTEGER, G_BOOLEAN };
enum { INSTANTIATED, INITIALISING, STEPPING };
enum { MAX_ITERATIONS = 100 };

typedef struct {
    uint32_t vr;
    int32_t group;                /* G_REAL, G_INTEGER (and Enumeration), G_BOOLEAN: the loop's type */
    int32_t input;                /* 1: a clocked input, set at each tick; 0: got at each tick */
    int given;                    /* an input the loop has set */
    double real;                  /* its value: a Real, */
    int integer;                  /* or an Integer, Enumeration or Boolean (0 or 1) */
} clocked;

struct cosim_clock {
    uint32_t vr;                  /* the Clock variable */
    int64_t m, p, q;              /* sub-steps per communication step, per interval; the first tick's */
    int64_t done;                 /* sub-steps done since the start time */
    int phase;                    /* INSTANTIATED (clocked sets kept), INITIALISING (kept and forwarded),
                                     STEPPING (kept; clocked gets answered from the last tick) */
    int pending;                  /* the FMU asked for event mode */
    int at_start;                 /* in the event mode after initialisation, its tick at the start time to come */
    double next_event;            /* its nextEventTime, INFINITY when it defines none */
    clocked *var;
    size_t n_var;
    mode_fn exit_init, enter_event, enter_step;
    set_clock_fn set_clock;
    update_fn update;
};

static void free_clock(cosim_fmi3 *a) {
    if (!a->clock) return;
    free(a->clock->var);
    free(a->clock);
    a->clock = NULL;
}

/* Give record a its clock: the Clock's value reference, the clocked variables (group and input of
 * each) and the FMU's event-mode functions; 0, or 1 without memory. */
int cosim_fmi3_clock_new(cosim_fmi3 *a, uint32_t clock_vr, const uint32_t *vr, const int32_t *group,
                         const int32_t *input, size_t n, void *exit_init, void *enter_event, void *enter_step,
                         void *set_clock, void *update) {
    cosim_clock *k = calloc(1, sizeof *k);
    if (!k || !(k->var = calloc(n ? n : 1, sizeof *k->var))) {
        free(k);
        return 1;
    }
    k->vr = clock_vr;
    for (size_t i = 0; i < n; i++) {
        k->var[i].vr = vr[i];
        k->var[i].group = group[i];
        k->var[i].input = input[i];
    }
    k->n_var = n;
    k->m = k->p = 1;
    k->next_event = INFINITY;
    k->exit_init = (mode_fn)exit_init;
    k->enter_event = (mode_fn)enter_event;
    k->enter_step = (mode_fn)enter_step;
    k->set_clock = (set_clock_fn)set_clock;
    k->update = (update_fn)update;
    free_clock(a);
    a->clock = k;
    return 0;
}

/* The ticks in sub-steps: m per communication step, a tick every p from sub-step q on. */
void cosim_fmi3_clock_plan(cosim_fmi3 *a, int64_t m, int64_t p, int64_t q) {
    a->clock->m = m;
    a->clock->p = p;
    a->clock->q = q;
}

static clocked *clocked_var(const cosim_clock *k, uint32_t vr) {
    for (size_t i = 0; i < k->n_var; i++)
        if (k->var[i].vr == vr) return &k->var[i];
    return NULL;
}

static const char *const STATUS[] = {"OK", "Warning", "Discard", "Error", "Fatal"};

static int failed(cosim_fmi3 *a, const char *call, uint32_t vr, double t, int status) {
    char what[48] = "";
    if (vr != UINT32_MAX) snprintf(what, sizeof what, " (value reference %u)", (unsigned)vr);
    snprintf(a->message, sizeof a->message, "%s%s at t = %.17g s returned fmi3%s", call, what, t,
             STATUS[status >= 0 && status <= 4 ? status : 4]);
    return status;
}

int cosim_fmi3_set_real_clocked(cosim_fmi3 *a, const uint32_t *vr, size_t n, const double *v) {
    int status = 0;
    for (size_t i = 0; i < n && status <= 1; i++) {
        clocked *c = clocked_var(a->clock, vr[i]);
        if (c && c->input) {
            c->real = v[i];
            c->given = 1;
        }
        if (!c || a->clock->phase == INITIALISING)
            status = worst(status, cosim_fmi3_set_real(a, &vr[i], 1, &v[i]));
    }
    return status;
}

int cosim_fmi3_get_real_clocked(cosim_fmi3 *a, const uint32_t *vr, size_t n, double *v) {
    int status = 0;
    for (size_t i = 0; i < n && status <= 1; i++) {
        clocked *c = clocked_var(a->clock, vr[i]);
        if (c && a->clock->phase == STEPPING) v[i] = c->real;
        else status = worst(status, cosim_fmi3_get_real(a, &vr[i], 1, &v[i]));
    }
    return status;
}

/* Integer (group G_INTEGER) and Boolean (G_BOOLEAN) values, both C ints in the loop. */
static int set_int(cosim_fmi3 *a, int group, const uint32_t *vr, size_t n, const int *v) {
    return group == G_BOOLEAN ? cosim_fmi3_set_boolean(a, vr, n, v) : cosim_fmi3_set_integer(a, vr, n, v);
}

static int get_int(cosim_fmi3 *a, int group, const uint32_t *vr, size_t n, int *v) {
    return group == G_BOOLEAN ? cosim_fmi3_get_boolean(a, vr, n, v) : cosim_fmi3_get_integer(a, vr, n, v);
}

static int set_int_clocked(cosim_fmi3 *a, int group, const uint32_t *vr, size_t n, const int *v) {
    int status = 0;
    for (size_t i = 0; i < n && status <= 1; i++) {
        clocked *c = clocked_var(a->clock, vr[i]);
        if (c && c->input) {
            c->integer = v[i];
            c->given = 1;
        }
        if (!c || a->clock->phase == INITIALISING) status = worst(status, set_int(a, group, &vr[i], 1, &v[i]));
    }
    return status;
}

static int get_int_clocked(cosim_fmi3 *a, int group, const uint32_t *vr, size_t n, int *v) {
    int status = 0;
    for (size_t i = 0; i < n && status <= 1; i++) {
        clocked *c = clocked_var(a->clock, vr[i]);
        if (c && a->clock->phase == STEPPING) v[i] = c->integer;
        else status = worst(status, get_int(a, group, &vr[i], 1, &v[i]));
    }
    return status;
}

int cosim_fmi3_set_integer_clocked(cosim_fmi3 *a, const uint32_t *vr, size_t n, const int *v) {
    return set_int_clocked(a, G_INTEGER, vr, n, v);
}

int cosim_fmi3_get_integer_clocked(cosim_fmi3 *a, const uint32_t *vr, size_t n, int *v) {
    return get_int_clocked(a, G_INTEGER, vr, n, v);
}

int cosim_fmi3_set_boolean_clocked(cosim_fmi3 *a, const uint32_t *vr, size_t n, const int *v) {
    return set_int_clocked(a, G_BOOLEAN, vr, n, v);
}

int cosim_fmi3_get_boolean_clocked(cosim_fmi3 *a, const uint32_t *vr, size_t n, int *v) {
    return get_int_clocked(a, G_BOOLEAN, vr, n, v);
}

/* Get every clocked variable that is not an input into the record (in initialisation mode, or at a tick). */
static int read_clocked(cosim_fmi3 *a, double t) {
    cosim_clock *k = a->clock;
    int status = 0;
    for (size_t i = 0; i < k->n_var; i++) {
        clocked *c = &k->var[i];
        if (c->input) continue;
        int s = c->group == G_REAL ? cosim_fmi3_get_real(a, &c->vr, 1, &c->real)
                                   : get_int(a, c->group, &c->vr, 1, &c->integer);
        if (s > 1) return failed(a, c->group == G_REAL ? "the get of a clocked Real" : "the get of a clocked "
                                 "Integer or Boolean", c->vr, t, s);
        status = worst(status, s);
    }
    return status;
}

/* Set the clocked inputs the loop has given to their kept values. */
static int set_kept(cosim_fmi3 *a, double t) {
    cosim_clock *k = a->clock;
    int status = 0;
    for (size_t i = 0; i < k->n_var; i++) {
        clocked *c = &k->var[i];
        if (!c->input || !c->given) continue;
        int s = c->group == G_REAL ? cosim_fmi3_set_real(a, &c->vr, 1, &c->real)
                                   : set_int(a, c->group, &c->vr, 1, &c->integer);
        if (s > 1) return failed(a, "the set of a clocked input", c->vr, t, s);
        status = worst(status, s);
    }
    return status;
}

/* fmi3EnterInitializationMode was called (at t): the clocked inputs set before it are set now, and
 * later sets go to the FMU too, until step mode. */
int cosim_fmi3_clock_initialising(cosim_fmi3 *a, double t) {
    a->clock->phase = INITIALISING;
    a->message[0] = 0;
    return set_kept(a, t);
}

/* The tick at t, in event mode: the clock active, the clocked inputs set, the clocked outputs read. */
static int tick(cosim_fmi3 *a, double t) {
    cosim_clock *k = a->clock;
    const bool active = true;
    int status = k->set_clock(a->instance, &k->vr, 1, &active), s;
    if (status > 1) return failed(a, "fmi3SetClock", k->vr, t, status);
    if ((s = set_kept(a, t)) > 1) return s;
    return worst(worst(status, s), read_clocked(a, t));
}

/* fmi3UpdateDiscreteStates until no further event iteration is needed. */
static int update(cosim_fmi3 *a, double t) {
    cosim_clock *k = a->clock;
    int status = 0;
    for (int i = 0; i < MAX_ITERATIONS; i++) {
        bool again = false, terminate = false, nominals = false, values = false, defined = false;
        double next = 0.0;
        int s = k->update(a->instance, &again, &terminate, &nominals, &values, &defined, &next);
        if (s > 1) return failed(a, "fmi3UpdateDiscreteStates", UINT32_MAX, t, s);
        status = worst(status, s);
        k->next_event = defined ? next : INFINITY;
        if (terminate) {
            a->terminated = 1;
            a->last_time = t;
            return status;
        }
        if (!again) return status;
    }
    snprintf(a->message, sizeof a->message, "fmi3UpdateDiscreteStates at t = %.17g s still asked for another event "
             "iteration (discreteStatesNeedUpdate) after %d calls: an event iteration must end", t, MAX_ITERATIONS);
    return 3;
}

/* One event mode at t (entered here if `enter`), with a tick of the clock if `with_tick`. */
static int event(cosim_fmi3 *a, double t, int with_tick, int enter) {
    cosim_clock *k = a->clock;
    int status = 0, s;
    if (enter && (status = k->enter_event(a->instance)) > 1) return failed(a, "fmi3EnterEventMode", UINT32_MAX, t,
                                                                          status);
    k->pending = 0;
    if (with_tick) {
        if ((s = tick(a, t)) > 1) return s;
        status = worst(status, s);
    }
    if ((s = update(a, t)) > 1) return s;
    status = worst(status, s);
    if (a->terminated) return status;
    if ((s = k->enter_step(a->instance)) > 1) return failed(a, "fmi3EnterStepMode", UINT32_MAX, t, s);
    return worst(status, s);
}

/* fmi3ExitInitializationMode of an FMU with a clock: the clocked outputs read before it, then the
 * event mode it enters: held for the tick at the start time if q = 0 (made at the first step), else
 * left for step mode at once. */
int cosim_fmi3_exit_initialization(cosim_fmi3 *a, double start) {
    cosim_clock *k = a->clock;
    a->message[0] = 0;
    int status = read_clocked(a, start), s;
    if (status > 1) return status;
    if ((s = k->exit_init(a->instance)) > 1) return s;
    status = worst(status, s);
    k->phase = STEPPING;
    if (k->q == 0) {
        k->at_start = 1;
        return status;
    }
    if ((s = event(a, start, 0, 0)) > 1) return s;
    if (a->terminated) {
        snprintf(a->message, sizeof a->message, "fmi3UpdateDiscreteStates ended the simulation "
                 "(terminateSimulation) at the start time %.17g s", start);
        return 3;
    }
    k->phase = STEPPING;
    return worst(status, s);
}

int cosim_fmi3_do_step_clocked(cosim_fmi3 *a, double t, double h, int no_set_prior) {
    cosim_clock *k = a->clock;
    const double end = t + h, d = h / (double)k->m;
    int status = 0;
    for (int64_t j = 0; j < k->m; j++) {
        const double tj = j ? t + (double)j * d : t;
        const double hj_end = j + 1 < k->m ? t + (double)(j + 1) * d : end, hj = hj_end - tj;
        const double tol = 1e-9 * (fabs(tj) > 1.0 ? fabs(tj) : 1.0);
        const int64_t s = k->done;
        const int first = k->at_start && j == 0;           /* still in the event mode after initialisation */
        const int ticks = first || (s > 0 && s >= k->q && (s - k->q) % k->p == 0);
        if (k->next_event <= tj + tol) k->pending = 1;
        if (ticks || k->pending) {
            int e = event(a, tj, ticks, !first);
            k->at_start = 0;
            if (e > 1) return e;
            if (a->terminated) return 2;                    /* as FMI 2.0: discard, and terminated says why */
            status = worst(status, e);
        }
        if (k->next_event < hj_end - tol) {
            snprintf(a->message, sizeof a->message, "fmi3UpdateDiscreteStates gave nextEventTime = %.17g s, inside "
                     "the step from %.17g s to %.17g s: the master enters event mode at the ticks of the FMU's clock "
                     "and at communication points", k->next_event, tj, hj_end);
            return 3;
        }
        bool need = false, terminate = false, early = false;
        double last = tj + hj;
        int r = a->do_step(a->instance, tj, hj, no_set_prior != 0, &need, &terminate, &early, &last);
        if (r <= 2 && terminate) {
            a->terminated = 1;
            a->last_time = last;
            return 2;
        }
        if (r > 1) return r;
        status = worst(status, r);
        k->done++;
        if (need) k->pending = 1;
    }
    return status;
}
