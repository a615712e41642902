/* Sampler3: a discrete controller at a periodic input clock (FMI 3.0 Clock "tick").
 *
 * At each tick k = 0, 1, 2, ... of "tick" (at start + shift + k * interval) it samples its clocked input x
 * and sets its clocked outputs
 *
 *     u = K * x,     count = k + 1
 *
 * which hold until the next tick. x, u and count are clocked variables of "tick": a host sets x and
 * gets u and count in event mode while the clock is active (or in initialisation mode), never in
 * step mode. K is a fixed parameter. Its event handling can be made to ask more of a host (fixed
 * parameters): each event mode takes `iterations` calls of fmi3UpdateDiscreteStates, each tick
 * announces a time event `event_after` s later (nextEventTime; 0: none), and with `step_events` each
 * fmi3DoStep says eventHandlingNeeded, and tick `last_tick` (> 0; 0: none) ends the simulation
 * (terminateSimulation); the output `events` counts the event modes completed. The clock's intervalVariability is constant (interval 0.1 s
 * in modelDescription.xml, shift 0); compiled with FIXED_CLOCK (Sampler3Fixed) it is fixed, its
 * interval the fixed parameter "period" [s] and its shift the fixed parameter "delay" [s], which a
 * host reads with fmi3GetIntervalDecimal and fmi3GetShiftDecimal.
 */
#include "slave3.h"

#ifdef FIXED_CLOCK
enum { TIME, TICK, X, U, COUNT, K, ITERATIONS, EVENT_AFTER, STEP_EVENTS, EVENTS, LAST_TICK, PERIOD, DELAY, N_VARS };
#else
enum { TIME, TICK, X, U, COUNT, K, ITERATIONS, EVENT_AFTER, STEP_EVENTS, EVENTS, LAST_TICK, N_VARS };   /* vrs */
#define INTERVAL 0.1                                    /* s: the intervalDecimal of modelDescription.xml */
#endif

static const Variable VARIABLES[N_VARS] = {
    [TIME] = {"time", FLOAT64, INDEPENDENT, CONTINUOUS, CALCULATED},
    [TICK] = {"tick", CLOCK, INPUT, DISCRETE, EXACT},
#ifdef FIXED_CLOCK
    [PERIOD] = {"period", FLOAT64, PARAMETER, FIXED, EXACT},
    [DELAY] = {"delay", FLOAT64, PARAMETER, FIXED, EXACT},
#endif
    [X] = {"x", FLOAT64, INPUT, DISCRETE, EXACT, .clocked = 1},
    [U] = {"u", FLOAT64, OUTPUT, DISCRETE, EXACT, .clocked = 1},
    [COUNT] = {"count", INT32, OUTPUT, DISCRETE, EXACT, .clocked = 1},
    [K] = {"K", FLOAT64, PARAMETER, FIXED, EXACT},
    [ITERATIONS] = {"iterations", INT32, PARAMETER, FIXED, EXACT},
    [EVENT_AFTER] = {"event_after", FLOAT64, PARAMETER, FIXED, EXACT},
    [STEP_EVENTS] = {"step_events", BOOLEAN, PARAMETER, FIXED, EXACT},
    [EVENTS] = {"events", INT32, OUTPUT, DISCRETE, EXACT},
    [LAST_TICK] = {"last_tick", INT32, PARAMETER, FIXED, EXACT},
};

static double interval(const Instance *c) {
#ifdef FIXED_CLOCK
    return c->f[PERIOD];
#else
    (void)c;
    return INTERVAL;
#endif
}

static double shift(const Instance *c) {
#ifdef FIXED_CLOCK
    return c->f[DELAY];
#else
    (void)c;
    return 0.0;
#endif
}

static void outputs(Instance *c) {
    c->f[U] = c->f[K] * c->f[X];
    c->i32[COUNT] = (int32_t)(c->ticks + 1);
}

static int iterations(const Instance *c) { return c->i32[ITERATIONS]; }
static double event_after(const Instance *c) { return c->f[EVENT_AFTER]; }
static int step_events(const Instance *c) { return c->b[STEP_EVENTS]; }
static int ends(const Instance *c) { return c->i32[LAST_TICK] > 0 && c->ticks == c->i32[LAST_TICK] + 1; }

static const ClockInfo CLOCK_INFO = {
    .vr = TICK, .interval = interval, .shift = shift, .outputs = outputs, .iterations = iterations,
    .event_after = event_after, .step_events = step_events, .ends = ends, .events_vr = EVENTS,
#ifdef FIXED_CLOCK
    .fixed = 1,
#endif
};

static void defaults(Instance *c) {
    c->f[K] = 1.0;
    c->i32[ITERATIONS] = 1;
#ifdef FIXED_CLOCK
    c->f[PERIOD] = 0.1;
#endif
}

static int initial_outputs(Instance *c) {
    (void)c;                                            /* u and count keep their start values until tick 0 */
    return 1;
}

static int check(Instance *c) {
    if (!(interval(c) > 0)) {
        slave_error(c, "period = %g s is out of range: the interval of tick must be > 0", interval(c));
        return 0;
    }
    if (!(shift(c) >= 0)) {
        slave_error(c, "delay = %g s is out of range: the shift of tick must be >= 0", shift(c));
        return 0;
    }
    if (c->i32[ITERATIONS] < 1 || !(c->f[EVENT_AFTER] >= 0)) {
        slave_error(c, "iterations = %d, event_after = %g s: iterations must be >= 1, event_after >= 0",
                    (int)c->i32[ITERATIONS], c->f[EVENT_AFTER]);
        return 0;
    }
    return 1;
}

static int step(Instance *c, double t, double h) {
    (void)c;
    (void)t;
    (void)h;                                            /* nothing changes between ticks */
    return 1;
}

const Model MODEL = {
    .identifier = MODEL_IDENTIFIER, .token = MODEL_TOKEN, .n = N_VARS, .variables = VARIABLES,
    .defaults = defaults, .initial_outputs = initial_outputs, .check = check, .step = step, .clock = &CLOCK_INFO,
};
