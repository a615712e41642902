/* BouncingBall: a ball dropped from h0 that bounces on the floor h = 0, events inside the steps.
 *
 *     dh/dt = v,   dv/dt = -g;   at h = 0 with v < 0:  v := -e v,  bounces := bounces + 1
 *
 * Between bounces the flight is integrated in closed form (h + v t - g t^2 / 2), so a step is exact
 * to rounding: each step finds the bounces inside it (the time of impact from the quadratic),
 * applies them there and flies on to the step's end. A ball that rebounds slower than v_min stays
 * at rest (h = v = 0): with e < 1 the bounces would otherwise pile up without end before
 * t0 + sqrt(2 h0 / g) (1 + e) / (1 - e). Starts at h = h0, v = 0, bounces = 0. With debug logging
 * on, each bounce and the rest are logged (logEvents).
 */
#include <math.h>

#include "slave.h"

enum { H, V, H0, E, G, V_MIN, N_REAL };
enum { BOUNCES, N_INTEGER };

static const Variable REALS[N_REAL] = {
    [H] = {"h", OUTPUT, CONTINUOUS, CALCULATED},
    [V] = {"v", OUTPUT, CONTINUOUS, CALCULATED},
    [H0] = {"h0", PARAMETER, FIXED, EXACT},
    [E] = {"e", PARAMETER, FIXED, EXACT},
    [G] = {"g", PARAMETER, FIXED, EXACT},
    [V_MIN] = {"v_min", PARAMETER, FIXED, EXACT},
};
static const Variable INTEGERS[N_INTEGER] = {
    [BOUNCES] = {"bounces", OUTPUT, DISCRETE, CALCULATED},
};

#define MAX_BOUNCES_PER_STEP 1000000

static void defaults(Instance *c) {
    c->r[H0] = 1.0;
    c->r[E] = 0.7;
    c->r[G] = 9.81;
    c->r[V_MIN] = 1e-3;
}

static int initial_outputs(Instance *c) {
    c->r[H] = c->r[H0];
    c->r[V] = 0.0;
    c->i[BOUNCES] = 0;
    return 1;
}

static int check(Instance *c) {
    const double h0 = c->r[H0], e = c->r[E], g = c->r[G], v_min = c->r[V_MIN];
    if (!(h0 >= 0)) { slave_error(c, "h0 = %g m is out of range: must be >= 0", h0); return 0; }
    if (!(e >= 0 && e <= 1)) { slave_error(c, "e = %g is out of range: must be in [0, 1]", e); return 0; }
    if (!(g > 0)) { slave_error(c, "g = %g m/s2 is out of range: must be > 0", g); return 0; }
    if (!(v_min > 0)) { slave_error(c, "v_min = %g m/s is out of range: must be > 0", v_min); return 0; }
    return 1;
}

static fmi2Status step(Instance *c, double t, double h) {
    const double g = c->r[G];
    double height = c->r[H], v = c->r[V], left = h;
    for (int n = 0; !(height == 0.0 && v == 0.0); n++) {
        if (n == MAX_BOUNCES_PER_STEP) {
            slave_error(c, "more than %d bounces in the step from t = %g s (h = %g s)", n, t, h);
            return fmi2Error;
        }
        const double impact = (v + sqrt(v * v + 2 * g * height)) / g;   /* s from now to h = 0 */
        if (impact > left) {
            height = fmax(0.0, height + v * left - 0.5 * g * left * left);
            v -= g * left;
            break;
        }
        left -= impact;
        v = c->r[E] * sqrt(v * v + 2 * g * height);                     /* rebound speed */
        height = 0.0;
        c->i[BOUNCES]++;
        slave_info(c, "bounce %d at t = %.17g s, rebound speed %g m/s", c->i[BOUNCES], t + h - left, v);
        if (v < c->r[V_MIN]) {
            v = 0.0;
            slave_info(c, "at rest from t = %.17g s (rebound speed below v_min = %g m/s)", t + h - left,
                       c->r[V_MIN]);
        }
    }
    c->r[H] = height;
    c->r[V] = v;
    return fmi2OK;
}

const Model MODEL = {
    .identifier = MODEL_IDENTIFIER, .guid = MODEL_GUID,
    .n_real = N_REAL, .n_integer = N_INTEGER, .reals = REALS, .integers = INTEGERS,
    .defaults = defaults, .initial_outputs = initial_outputs, .check = check, .step = step,
};
