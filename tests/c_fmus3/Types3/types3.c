/* Types3: one input and one output of each of Float64, Int32, Boolean, String and an Enumeration.
 *
 *     float_out = gain float_in             int_out = int_in + int_offset
 *     bool_out = not bool_in                string_out = prefix + string_in
 *     enum_out = enum_in (Enumeration Mode: off = 1, slow = 2, fast = 3; fmi3Get/SetInt64)
 *
 * Direct feed-through: in initialisation mode every get computes the outputs from the inputs set so
 * far, and so does fmi3ExitInitializationMode; after it the outputs change in fmi3DoStep only, from
 * the inputs and parameters at the step's start. gain is tunable; int_offset and prefix are fixed.
 * An enum_in that is not an item of Mode and an int_out that overflows fmi3Int32 are refused with
 * fmi3Error and a message.
 */
#include <limits.h>
#include <stdlib.h>
#include <string.h>

#include "slave3.h"

enum { TIME, FLOAT_IN, FLOAT_OUT, GAIN, INT_IN, INT_OUT, INT_OFFSET, BOOL_IN, BOOL_OUT, STRING_IN, STRING_OUT, PREFIX,
       ENUM_IN, ENUM_OUT, N_VARS };

static const Variable VARIABLES[N_VARS] = {
    [TIME] = {"time", FLOAT64, INDEPENDENT, CONTINUOUS, CALCULATED},
    [FLOAT_IN] = {"float_in", FLOAT64, INPUT, CONTINUOUS, EXACT},
    [FLOAT_OUT] = {"float_out", FLOAT64, OUTPUT, CONTINUOUS, CALCULATED},
    [GAIN] = {"gain", FLOAT64, PARAMETER, TUNABLE, EXACT},
    [INT_IN] = {"int_in", INT32, INPUT, DISCRETE, EXACT},
    [INT_OUT] = {"int_out", INT32, OUTPUT, DISCRETE, CALCULATED},
    [INT_OFFSET] = {"int_offset", INT32, PARAMETER, FIXED, EXACT},
    [BOOL_IN] = {"bool_in", BOOLEAN, INPUT, DISCRETE, EXACT},
    [BOOL_OUT] = {"bool_out", BOOLEAN, OUTPUT, DISCRETE, CALCULATED},
    [STRING_IN] = {"string_in", STRING, INPUT, DISCRETE, EXACT},
    [STRING_OUT] = {"string_out", STRING, OUTPUT, DISCRETE, CALCULATED},
    [PREFIX] = {"prefix", STRING, PARAMETER, FIXED, EXACT},
    [ENUM_IN] = {"enum_in", ENUMERATION, INPUT, DISCRETE, EXACT},
    [ENUM_OUT] = {"enum_out", ENUMERATION, OUTPUT, DISCRETE, CALCULATED},
};

enum { MODE_OFF = 1, MODE_FAST = 3 };

static void defaults(Instance *c) {
    c->f[GAIN] = 1.0;
    c->b[BOOL_OUT] = true;
    c->i64[ENUM_IN] = c->i64[ENUM_OUT] = MODE_OFF;
}

static int outputs(Instance *c) {
    const long long sum = (long long)c->i32[INT_IN] + c->i32[INT_OFFSET];
    if (sum > INT32_MAX || sum < INT32_MIN) {
        slave_error(c, "int_out = int_in + int_offset = %d + %d = %lld does not fit an fmi3Int32", (int)c->i32[INT_IN],
                    (int)c->i32[INT_OFFSET], sum);
        return 0;
    }
    if (c->i64[ENUM_IN] < MODE_OFF || c->i64[ENUM_IN] > MODE_FAST) {
        slave_error(c, "enum_in = %lld is not an item of Mode (off = 1, slow = 2, fast = 3)",
                    (long long)c->i64[ENUM_IN]);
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
    c->f[FLOAT_OUT] = c->f[GAIN] * c->f[FLOAT_IN];
    c->i32[INT_OUT] = (int32_t)sum;
    c->b[BOOL_OUT] = !c->b[BOOL_IN];
    c->i64[ENUM_OUT] = c->i64[ENUM_IN];
    return 1;
}

static int step(Instance *c, double t, double h) {
    (void)t;
    (void)h;
    return outputs(c);
}

const Model MODEL = {
    .identifier = MODEL_IDENTIFIER, .token = MODEL_TOKEN, .n = N_VARS, .variables = VARIABLES,
    .defaults = defaults, .initial_outputs = outputs, .step = step,
};
