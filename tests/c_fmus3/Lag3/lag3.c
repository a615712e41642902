/* Lag3: a first-order lag with a tunable gain.
 *
 *     tau dy/dt = k u - y,     y(t_start) = y0
 *
 * integrated exactly over each communication step with u held at its value at the step's start:
 * y(t + h) = y(t) - (k u - y(t)) expm1(-h / tau). k is tunable (a new value acts from the next
 * step on); tau > 0 and y0 are fixed. No direct feed-through: y depends on the state only.
 */
#include <math.h>

#include "slave3.h"

enum { TIME, U, Y, K, TAU, Y0, N_VARS };   /* value references */

static const Variable VARIABLES[N_VARS] = {
    [TIME] = {"time", FLOAT64, INDEPENDENT, CONTINUOUS, CALCULATED},
    [U] = {"u", FLOAT64, INPUT, CONTINUOUS, EXACT},
    [Y] = {"y", FLOAT64, OUTPUT, CONTINUOUS, CALCULATED},
    [K] = {"k", FLOAT64, PARAMETER, TUNABLE, EXACT},
    [TAU] = {"tau", FLOAT64, PARAMETER, FIXED, EXACT},
    [Y0] = {"y0", FLOAT64, PARAMETER, FIXED, EXACT},
};

static void defaults(Instance *c) {
    c->f[K] = 1.0;
    c->f[TAU] = 1.0;
}

static int initial_outputs(Instance *c) {
    c->f[Y] = c->f[Y0];
    return 1;
}

static int check(Instance *c) {
    if (!(c->f[TAU] > 0)) {
        slave_error(c, "tau = %g s is out of range: must be > 0", c->f[TAU]);
        return 0;
    }
    return 1;
}

static int step(Instance *c, double t, double h) {
    (void)t;
    const double target = c->f[K] * c->f[U];
    c->f[Y] -= (target - c->f[Y]) * expm1(-h / c->f[TAU]);
    return 1;
}

const Model MODEL = {
    .identifier = MODEL_IDENTIFIER, .token = MODEL_TOKEN, .n = N_VARS, .variables = VARIABLES,
    .defaults = defaults, .initial_outputs = initial_outputs, .check = check, .step = step,
};
