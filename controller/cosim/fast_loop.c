/* The master's communication steps between two controller samples, in C (controller/cosim/fast_loop.py).
 *
 * The same Gauss-Seidel step as controller/cosim/master.py's _Loop.step: for each component in order, set
 * its connected inputs from the value table, fmi2DoStep(t, h), read its outputs into the value table; then
 * record.  It calls the FMI functions of the libraries fmpy loaded, through their addresses: it speaks FMI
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

/* Steps k0 .. k1-1 of length h.  Returns k1, or the step that failed (then *failed = component index,
 * *call = CALL_*, *status = the FMI status above fmi2Warning).  rec: n_rec columns of n_rows each. */
long ipmcloop_run(const ipmcloop_component *comps, int n_comps, double *values, long k0, long k1, double h,
                  int n_rec, const int *rec_slots, double *rec, long n_rows, double *time_col,
                  int *failed, int *call, int *status) {
    for (long k = k0; k < k1; k++) {
        const double t = (double)k * h;
        for (int c = 0; c < n_comps; c++) {
            const ipmcloop_component *p = &comps[c];
            int st;
            if (p->n_in) {
                for (size_t j = 0; j < p->n_in; j++) p->in_buf[j] = values[p->in_src[j]];
                st = p->set_real(p->component, p->in_vr, p->n_in, p->in_buf);
                if (st > 1) { *failed = c; *call = CALL_SET; *status = st; return k; }
            }
            st = p->do_step(p->component, t, h, 1);
            if (st > 1) { *failed = c; *call = CALL_STEP; *status = st; return k; }
            if (p->n_out) {
                st = p->get_real(p->component, p->out_vr, p->n_out, p->out_buf);
                if (st > 1) { *failed = c; *call = CALL_GET; *status = st; return k; }
                for (size_t j = 0; j < p->n_out; j++) values[p->out_slot[j]] = p->out_buf[j];
            }
        }
        time_col[k] = t + h;
        for (int r = 0; r < n_rec; r++) rec[(long)r * n_rows + k] = values[rec_slots[r]];
    }
    return k1;
}
