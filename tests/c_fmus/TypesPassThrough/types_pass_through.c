/* TypesPassThrough: one input and one output of every FMI 2.0 type, each output from its input.
 *
 *     real_out = gain real_in + offset           int_out = int_in + int_offset
 *     bool_out = invert ? !bool_in : bool_in     string_out = prefix + string_in
 *     enum_out = enum_in (Enumeration Mode: off = 1, slow = 2, fast = 3)
 *     x_exact(t + h) = x_exact(t) + e real_in h  (x_exact: initial="exact", its start value settable)
 *
 * Direct feed-through: in initialisation mode every get computes the outputs from the inputs set so
 * far, and so does fmi2ExitInitializationMode; after it the outputs change in fmi2DoStep only, from
 * the inputs (held over the step) and parameters at the step's start. gain is tunable (it may be set
 * between steps); offset, int_offset, invert, prefix and e are fixed.
 *
 * The declared ranges (real_in in [-10, 10] V, e in [0.5, 2]) are not checked here: they are for
 * a host's own range checks. An enum_in that is not an item of Mode and an int_out that overflows
 * fmi2Integer are refused with fmi2Error and a message.
 */
#include <limits.h>
#include <stdlib.h>
#include <string.h>

#include "slave.h"

enum { REAL_IN, REAL_OUT, GAIN, OFFSET, X_EXACT, E, N_REAL };
enum { INT_IN, INT_OUT, INT_OFFSET, ENUM_IN, ENUM_OUT, N_INTEGER };
enum { BOOL_IN, BOOL_OUT, INVERT, N_BOOLEAN };
enum { STRING_IN, STRING_OUT, PREFIX, N_STRING };

static const Variable REALS[N_REAL] = {
    [REAL_IN] = {"real_in", INPUT, CONTINUOUS, EXACT},
    [REAL_OUT] = {"real_out", OUTPUT, CONTINUOUS, CALCULATED},
    [GAIN] = {"gain", PARAMETER, TUNABLE, EXACT},
    [OFFSET] = {"offset", PARAMETER, FIXED, EXACT},
    [X_EXACT] = {"x_exact", OUTPUT, CONTINUOUS, EXACT},
    [E] = {"e", PARAMETER, FIXED, EXACT},
};
static const Variable INTEGERS[N_INTEGER] = {
    [INT_IN] = {"int_in", INPUT, DISCRETE, EXACT},
    [INT_OUT] = {"int_out", OUTPUT, DISCRETE, CALCULATED},
    [INT_OFFSET] = {"int_offset", PARAMETER, FIXED, EXACT},
    [ENUM_IN] = {"enum_in", INPUT, DISCRETE, EXACT},
    [ENUM_OUT] = {"enum_out", OUTPUT, DISCRETE, CALCULATED},
};
static const Variable BOOLEANS[N_BOOLEAN] = {
    [BOOL_IN] = {"bool_in", INPUT, DISCRETE, EXACT},
    [BOOL_OUT] = {"bool_out", OUTPUT, DISCRETE, CALCULATED},
    [INVERT] = {"invert", PARAMETER, FIXED, EXACT},
};
static const Variable STRINGS[N_STRING] = {
    [STRING_IN] = {"string_in", INPUT, DISCRETE, EXACT},
    [STRING_OUT] = {"string_out", OUTPUT, DISCRETE, CALCULATED},
    [PREFIX] = {"prefix", PARAMETER, FIXED, EXACT},
};

enum { MODE_OFF = 1, MODE_FAST = 3 };

static void defaults(Instance *c) {
    c->r[GAIN] = 1.0;
    c->r[X_EXACT] = 0.0;
    c->r[E] = 1.0;
    c->i[ENUM_IN] = MODE_OFF;
}

static int outputs(Instance *c) {
    const long long sum = (long long)c->i[INT_IN] + c->i[INT_OFFSET];
    if (sum > INT_MAX || sum < INT_MIN) {
        slave_error(c, "int_out = int_in + int_offset = %d + %d = %lld does not fit an fmi2Integer", c->i[INT_IN],
                    c->i[INT_OFFSET], sum);
        return 0;
    }
    if (c->i[ENUM_IN] < MODE_OFF || c->i[ENUM_IN] > MODE_FAST) {
        slave_error(c, "enum_in = %d is not an item of Mode (off = 1, slow = 2, fast = 3)", c->i[ENUM_IN]);
        return 0;
    }
    const size_t np = strlen(c->s[PREFIX]), ni = strlen(c->s[STRING_IN]);
    char *joined = malloc(np + ni + 1);
    if (!joined) {
        slave_error(c, "out of memory for string_out (%zu bytes)", np + ni + 1);
        return 0;
    }
    memcpy(joined, c->s[PREFIX], np);
    memcpy(joined + np, c->s[STRING_IN], ni + 1);
    const int ok = slave_set_string(c, STRING_OUT, joined);
    free(joined);
    if (!ok) return 0;
    c->r[REAL_OUT] = c->r[GAIN] * c->r[REAL_IN] + c->r[OFFSET];
    c->i[INT_OUT] = (int)sum;
    c->i[ENUM_OUT] = c->i[ENUM_IN];
    c->b[BOOL_OUT] = c->b[INVERT] ? !c->b[BOOL_IN] : c->b[BOOL_IN];
    return 1;
}

static fmi2Status step(Instance *c, double t, double h) {
    (void)t;
    const double x = c->r[X_EXACT];
    if (!outputs(c)) return fmi2Error;
    c->r[X_EXACT] = x + c->r[E] * c->r[REAL_IN] * h;
    return fmi2OK;
}

const Model MODEL = {
    .identifier = MODEL_IDENTIFIER, .guid = MODEL_GUID,
    .n_real = N_REAL, .n_integer = N_INTEGER, .n_boolean = N_BOOLEAN, .n_string = N_STRING,
    .reals = REALS, .integers = INTEGERS, .booleans = BOOLEANS, .strings = STRINGS,
    .defaults = defaults, .initial_outputs = outputs, .step = step,
};
