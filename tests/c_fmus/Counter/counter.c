/* Counter: an Integer that counts periods of simulated time, and ends the simulation itself.
 *
 *     count(t) = start_count + floor((t - t_start) / period)      (t_start: fmi2SetupExperiment)
 *
 * (a count changes at t_start + n period, to 1e-9 of a period). The doStep that reaches t_end
 * stops there: count is its value at t_end, fmi2GetRealStatus(fmi2LastSuccessfulTime) gives t_end,
 * fmi2GetBooleanStatus(fmi2Terminated) gives fmi2True, the step returns fmi2Discard and the FMU
 * logs "terminated at t = ...". Parameters: period [s] > 0, t_end [s] after the start time.
 */
#include <limits.h>
#include <math.h>

#include "slave.h"

enum { PERIOD, T_END, N_REAL };          /* Real value references */
enum { COUNT, START_COUNT, N_INTEGER };  /* Integer value references */

static const Variable REALS[N_REAL] = {
    [PERIOD] = {"period", PARAMETER, FIXED, EXACT},
    [T_END] = {"t_end", PARAMETER, FIXED, EXACT},
};
static const Variable INTEGERS[N_INTEGER] = {
    [COUNT] = {"count", OUTPUT, DISCRETE, CALCULATED},
    [START_COUNT] = {"start_count", PARAMETER, FIXED, EXACT},
};

static void defaults(Instance *c) {
    c->r[PERIOD] = 1.0;
    c->r[T_END] = 9.0;
    c->i[START_COUNT] = 0;
}

static int count_at(Instance *c, double t) {
    double n = c->i[START_COUNT] + floor((t - c->start_time) / c->r[PERIOD] + 1e-9);
    if (n > INT_MAX || n < INT_MIN) {
        slave_error(c, "count = %.17g at t = %g s does not fit an fmi2Integer", n, t);
        return 0;
    }
    c->i[COUNT] = (int)n;
    return 1;
}

static int initial_outputs(Instance *c) { return count_at(c, c->start_time); }

static int check(Instance *c) {
    if (!(c->r[PERIOD] > 0)) {
        slave_error(c, "period = %g s is out of range: must be > 0", c->r[PERIOD]);
        return 0;
    }
    if (!(c->r[T_END] > c->start_time)) {
        slave_error(c, "t_end = %g s is out of range: must be after the start time %g s", c->r[T_END],
                    c->start_time);
        return 0;
    }
    return 1;
}

static fmi2Status step(Instance *c, double t, double h) {
    const double t_end = c->r[T_END];
    if (t + h < t_end - 1e-9 * fmax(1.0, fabs(t_end))) return count_at(c, t + h) ? fmi2OK : fmi2Error;
    if (!count_at(c, t_end)) return fmi2Error;
    c->time = t_end;
    c->terminated = 1;
    return fmi2Discard;
}

const Model MODEL = {
    .identifier = MODEL_IDENTIFIER, .guid = MODEL_GUID,
    .n_real = N_REAL, .n_integer = N_INTEGER, .reals = REALS, .integers = INTEGERS,
    .defaults = defaults, .initial_outputs = initial_outputs, .check = check, .step = step,
};
