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
 *
 * The statuses are FMI 3.0's, whose numbers are FMI 2.0's (OK 0, Warning 1, Discard 2, Error 3,
 * Fatal 4); a call that forwards several calls returns the worst. A value the adapter refuses itself
 * (out of its type's range) is fmi3Error with its reason in cosim_fmi3_message. The value references
 * of every type are one table (FMI 3.0 value references are unique over all types), sorted.
 */
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum kind { F64, F32, I8, U8, I16, U16, I32, ENUM64, BOOL, STR, N_KINDS };

typedef int (*set_fn)(void *, const uint32_t *, size_t, const void *, size_t);
typedef int (*get_fn)(void *, const uint32_t *, size_t, void *, size_t);
typedef int (*do_step_fn)(void *, double, double, bool, bool *, bool *, bool *, double *);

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

void cosim_fmi3_free(cosim_fmi3 *a) {
    if (!a) return;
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
