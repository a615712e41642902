/* IntegerSource: Integer outputs only, no Real variable at all.
 *
 *     i1 = floor(t / 0.5 s),   i2 = 2 i1
 *
 * at the start time and at the end of every step (a count changes at t = n 0.5 s, to 1e-9 of it).
 */
#include <limits.h>
#include <math.h>

#include "slave.h"

enum { I1, I2, N_INTEGER };

static const Variable INTEGERS[N_INTEGER] = {
    [I1] = {"i1", OUTPUT, DISCRETE, CALCULATED},
    [I2] = {"i2", OUTPUT, DISCRETE, CALCULATED},
};

static int outputs_at(Instance *c, double t) {
    const double i1 = floor(t / 0.5 + 1e-9);
    if (!(2 * i1 <= INT_MAX && 2 * i1 >= INT_MIN)) {
        slave_error(c, "i2 = 2 floor(t / 0.5 s) at t = %g s does not fit an fmi2Integer", t);
        return 0;
    }
    c->i[I1] = (int)i1;
    c->i[I2] = 2 * (int)i1;
    return 1;
}

static int initial_outputs(Instance *c) { return outputs_at(c, c->start_time); }

static fmi2Status step(Instance *c, double t, double h) { return outputs_at(c, t + h) ? fmi2OK : fmi2Error; }

const Model MODEL = {
    .identifier = MODEL_IDENTIFIER, .guid = MODEL_GUID,
    .n_integer = N_INTEGER, .integers = INTEGERS,
    .initial_outputs = initial_outputs, .step = step,
};
