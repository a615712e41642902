/* The stepping loop of cosim.master.Master in C (the native loop).
 *
 * Compiled on first use by cosim/master.py (_native_stepper) and called through ctypes.CDLL, so the
 * GIL is released while it runs; every FMU call goes through the function pointers fmpy loaded
 * from the FMU's binary (pythonfmu's export library takes the GIL itself at every call).
 *
 * cosim_run_rows steps from the step count *k to the rows row0 .. row1 - 1: row r is at step
 * min(r * every, n_steps), and after reaching it the recorded columns keep[0 .. n_keep - 1] of the
 * shared output buffer are copied into data[r * n_keep ...]. Before the step from step count k, the
 * input signals' values signals[k * n_signals ...] are copied to signal_slots[0 .. n_signals - 1] (the
 * buffer's last slots, which the inputs they feed read). Time is t = start_time + k * h, as
 * Python computes it. Gauss-Seidel steps each component in the plan's order (SetReal of its
 * inputs from the buffer, an input whose connection has a Linear transform as factor * value +
 * offset; DoStep; GetReal of its outputs into the buffer); Jacobi makes all SetReal calls, then
 * all DoStep calls, then all GetReal calls. The first status > fmi2Warning
 * stops the loop: *failure holds the component's index in the plan, the call and the status.
 * Returns the number of rows recorded; *k is the step count reached (the failing step's). */
#include <stddef.h>
#include <stdint.h>

typedef int (*cosim_set_real)(void *, const unsigned int *, size_t, const double *);
typedef int (*cosim_do_step)(void *, double, double, int);
typedef int (*cosim_get_real)(void *, const unsigned int *, size_t, double *);

typedef struct {
    void *handle;                 /* the fmi2Component */
    cosim_set_real set_real;
    cosim_do_step do_step;
    cosim_get_real get_real;
    const unsigned int *in_vr;    /* value references of the connected inputs */
    double *in_val;               /* their values, taken from the buffer before SetReal */
    const int64_t *in_src;        /* index in the buffer of each input's source */
    size_t n_in;
    const int64_t *scaled;        /* the inputs whose connection has a Linear transform */
    const double *scale;          /* their factor and offset, two per input */
    size_t n_scaled;
    const unsigned int *out_vr;   /* value references of the outputs read */
    double *out_val;              /* their slice of the buffer */
    size_t n_out;
} cosim_component;

typedef struct {
    int64_t component;            /* index in the plan */
    int64_t call;                 /* 0 fmi2SetReal, 1 fmi2DoStep, 2 fmi2GetReal */
    int64_t status;
} cosim_failure;

enum { SET = 0, STEP = 1, GET = 2 };

static int set_inputs(const cosim_component *c, const double *buf) {
    for (size_t j = 0; j < c->n_in; j++) c->in_val[j] = buf[c->in_src[j]];
    for (size_t i = 0; i < c->n_scaled; i++) {
        double *v = &c->in_val[c->scaled[i]];
        *v = c->scale[2 * i] * *v + c->scale[2 * i + 1];
    }
    return c->set_real(c->handle, c->in_vr, c->n_in, c->in_val);
}

/* One step from t; 0, or 1 after filling *failure. */
static int step(const cosim_component *plan, int64_t n, int jacobi, const double *buf, double t, double h,
                cosim_failure *failure) {
    int status;
#define FAIL(i, which) do { failure->component = (i); failure->call = (which); failure->status = status; \
                            return 1; } while (0)
    if (!jacobi) {
        for (int64_t i = 0; i < n; i++) {
            const cosim_component *c = &plan[i];
            if (c->n_in && (status = set_inputs(c, buf)) > 1) FAIL(i, SET);
            if ((status = c->do_step(c->handle, t, h, 1)) > 1) FAIL(i, STEP);
            if (c->n_out && (status = c->get_real(c->handle, c->out_vr, c->n_out, c->out_val)) > 1) FAIL(i, GET);
        }
        return 0;
    }
    for (int64_t i = 0; i < n; i++)
        if (plan[i].n_in && (status = set_inputs(&plan[i], buf)) > 1) FAIL(i, SET);
    for (int64_t i = 0; i < n; i++)
        if ((status = plan[i].do_step(plan[i].handle, t, h, 1)) > 1) FAIL(i, STEP);
    for (int64_t i = 0; i < n; i++)
        if (plan[i].n_out && (status = plan[i].get_real(plan[i].handle, plan[i].out_vr, plan[i].n_out,
                                                        plan[i].out_val)) > 1) FAIL(i, GET);
    return 0;
#undef FAIL
}

int64_t cosim_run_rows(const cosim_component *plan, int64_t n, int jacobi, double *buf,
                       double start_time, double h, int64_t *k, int64_t n_steps, int64_t every,
                       int64_t row0, int64_t row1, const int64_t *keep, int64_t n_keep, double *data,
                       const double *signals, int64_t n_signals, double *signal_slots, cosim_failure *failure) {
    int64_t kk = *k;
    for (int64_t row = row0; row < row1; row++) {
        int64_t end = row * every < n_steps ? row * every : n_steps;
        for (; kk < end; kk++) {
            volatile double kh = (double)kk * h;       /* rounded as Python rounds k * h, never fused */
            for (int64_t i = 0; i < n_signals; i++) signal_slots[i] = signals[kk * n_signals + i];
            if (step(plan, n, jacobi, buf, start_time + kh, h, failure)) {
                *k = kk;
                return row - row0;
            }
        }
        double *out = data + row * n_keep;
        for (int64_t j = 0; j < n_keep; j++) out[j] = buf[keep[j]];
    }
    *k = kk;
    return row1 - row0;
}
