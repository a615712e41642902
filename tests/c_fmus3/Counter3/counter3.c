/* Counter3: an Int32 that counts periods of simulated time, and ends the simulation itself.
 *
 *     count(t) = start_count + floor((t - t_start) / period)   (t_start: fmi3EnterInitializationMode)
 *
 * (a count changes at t_start + n period, to 1e-9 of a period). The fmi3DoStep that reaches t_end
 * stops there: count is its value at t_end, the step returns fmi3OK with terminateSimulation = true
 * and lastSuccessfulTime = t_end (earlyReturn = true if the host allowed early return and t_end is
 * before the end of the step), and the FMU logs "terminated at t = ..." (logEvents). Parameters:
 * period [s] > 0, t_end [s] after the start time, start_count.
 */
#include <math.h>

#include "slave3.h"

enum { TIME, COUNT, START_COUNT, PERIOD, T_END, N_VARS };

static const Variable VARIABLES[N_VARS] = {
    [TIME] = {"time", FLOAT64, INDEPENDENT, CONTINUOUS, CALCULATED},
    [COUNT] = {"count", INT32, OUTPUT, DISCRETE, CALCULATED},
    [START_COUNT] = {"start_count", INT32, PARAMETER, FIXED, EXACT},
    [PERIOD] = {"period", FLOAT64, PARAMETER, FIXED, EXACT},
    [T_END] = {"t_end", FLOAT64, PARAMETER, FIXED, EXACT},
};

static void defaults(Instance *c) {
    c->f[PERIOD] = 1.0;
    c->f[T_END] = 9.0;
}

static int count_at(Instance *c, double t) {
    double n = c->i32[START_COUNT] + floor((t - c->start_time) / c->f[PERIOD] + 1e-9);
    if (!(n <= INT32_MAX && n >= INT32_MIN)) {
        slave_error(c, "count = %.17g at t = %g s does not fit an fmi3Int32", n, t);
        return 0;
    }
    c->i32[COUNT] = (int32_t)n;
    return 1;
}

static int initial_outputs(Instance *c) {
    if (!(c->f[PERIOD] > 0)) {
        slave_error(c, "period = %g s is out of range: must be > 0", c->f[PERIOD]);
        return 0;
    }
    return count_at(c, c->start_time);
}

static int check(Instance *c) {
    if (!(c->f[T_END] > c->start_time)) {
        slave_error(c, "t_end = %g s is out of range: must be after the start time %g s", c->f[T_END], c->start_time);
        return 0;
    }
    return 1;
}

static int step(Instance *c, double t, double h) {
    const double t_end = c->f[T_END];
    if (t + h < t_end - 1e-9 * fmax(1.0, fabs(t_end))) return count_at(c, t + h);
    if (!count_at(c, t_end)) return 0;
    c->time = t_end;
    c->terminated = 1;
    slave_info(c, "terminated at t = %.17g s: the simulation ends here (terminateSimulation)", t_end);
    return 1;
}

const Model MODEL = {
    .identifier = MODEL_IDENTIFIER, .token = MODEL_TOKEN, .n = N_VARS, .variables = VARIABLES,
    .defaults = defaults, .initial_outputs = initial_outputs, .check = check, .step = step,
};
