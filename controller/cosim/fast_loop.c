/* The master's communication steps between two controller samples, in C (controller/cosim/fast_loop.py).
 *
 * The same step as controller/cosim/master.py's _Loop.step.  Gauss-Seidel: for each component in order, set
 * its connected inputs from the value table, fmi2DoStep(t, h), read its outputs into the value table; then
 * record.  Jacobi: first every component's inputs from the table as it was at t, then every step, then every
 * component's outputs.  It calls the FMI functions of the libraries fmpy loaded, through their addresses: it speaks FMI
 * and nothing else.  Compiled once into the user cache; without a compiler the Python loop runs instead.
 */
#include <stddef.h>

typedef int (*set_real_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_fn)(void *, const unsigned int *, size_t, double *);
typedef int (*do_step_fn)(void *, double, double, int);

typedef struct {
    void *component;
    set_real_fn set_real;
    get_real_fn get_real;
    do_step_fn do_step;
    size_t n_in;              /* connected inputs: value references and source slots */
    const unsigned int *in_vr;
    const int *in_src;
    double *in_buf;
    size_t n_out;             /* outputs read after the step: value references and slots */
    const unsigned int *out_vr;
    const int *out_slot;
    double *out_buf;
} ipmcloop_component;

enum { CALL_SET = 1, CALL_STEP = 2, CALL_GET = 3 };

static int set_inputs(const ipmcloop_component *p, const double *values) {
    if (!p->n_in) return 0;
    for (size_t j = 0; j < p->n_in; j++) p->in_buf[j] = values[p->in_src[j]];
    return p->set_real(p->component, p->in_vr, p->n_in, p->in_buf);
}

static int get_outputs(const ipmcloop_component *p, double *values) {
    if (!p->n_out) return 0;
    int st = p->get_real(p->component, p->out_vr, p->n_out, p->out_buf);
    if (st <= 1)
        for (size_t j = 0; j < p->n_out; j++) values[p->out_slot[j]] = p->out_buf[j];
    return st;
}

/* the call's status once; above fmi2Warning: report the component and the call, stop at step k */
#define CHECK(expr, c_, what) do { int st_ = (expr); \
    if (st_ > 1) { *failed = (c_); *call = (what); *status = st_; return k; } } while (0)

/* Steps k0 .. k1-1 of length h.  Returns k1, or the step that failed (then *failed = component index,
 * *call = CALL_*, *status = the FMI status above fmi2Warning).  rec: n_rec columns of n_rows each.
 * jacobi: 0 Gauss-Seidel in the order of comps, 1 Jacobi. */
long ipmcloop_run(const ipmcloop_component *comps, int n_comps, double *values, long k0, long k1, double h,
                  int n_rec, const int *rec_slots, double *rec, long n_rows, double *time_col,
                  int *failed, int *call, int *status, int jacobi) {
    /* Gauss-Seidel: groups of one component in order; Jacobi: one group of all */
    const int group = jacobi ? n_comps : 1;
    for (long k = k0; k < k1; k++) {
        const double t = (double)k * h;
        for (int c0 = 0; c0 < n_comps; c0 += group) {
            for (int c = c0; c < c0 + group; c++) CHECK(set_inputs(&comps[c], values), c, CALL_SET);
            for (int c = c0; c < c0 + group; c++) CHECK(comps[c].do_step(comps[c].component, t, h, 1), c, CALL_STEP);
            for (int c = c0; c < c0 + group; c++) CHECK(get_outputs(&comps[c], values), c, CALL_GET);
        }
        time_col[k] = t + h;
        for (int r = 0; r < n_rec; r++) rec[(long)r * n_rows + k] = values[rec_slots[r]];
    }
    return k1;
}
