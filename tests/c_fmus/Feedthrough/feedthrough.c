/* Feedthrough: a Real output that depends directly on a Real input, also at initialisation.
 *
 *     y = k u + b
 *
 * In initialisation mode every get computes y from the u set so far, and so does
 * fmi2ExitInitializationMode (the t = 0 output follows the input set in initialisation mode);
 * after it y changes in fmi2DoStep only, from the u held over the step. Two of them connected
 * in a loop (u1 = y2, u2 = y1) form an algebraic loop at initialisation, solvable for |k1 k2| < 1.
 */
#include "slave.h"

enum { U, Y, K, B, N_REAL };

static const Variable REALS[N_REAL] = {
    [U] = {"u", INPUT, CONTINUOUS, EXACT},
    [Y] = {"y", OUTPUT, CONTINUOUS, CALCULATED},
    [K] = {"k", PARAMETER, FIXED, EXACT},
    [B] = {"b", PARAMETER, FIXED, EXACT},
};

static void defaults(Instance *c) { c->r[K] = 1.0; }

static int outputs(Instance *c) {
    c->r[Y] = c->r[K] * c->r[U] + c->r[B];
    return 1;
}

static fmi2Status step(Instance *c, double t, double h) {
    (void)t;
    (void)h;
    outputs(c);
    return fmi2OK;
}

const Model MODEL = {
    .identifier = MODEL_IDENTIFIER, .guid = MODEL_GUID,
    .n_real = N_REAL, .reals = REALS,
    .defaults = defaults, .initial_outputs = outputs, .step = step,
};
