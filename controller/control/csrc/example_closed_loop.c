/* The controller closing the loop on the native plant's C code (IPMC_native.fmu's generated sources), with
 * ideal instruments: the thesis's 3 mm / 0.6 Hz sine for 20 s, plant steps of 1 ms, a sample every Ts.
 * Build: see README.txt.  Prints t, y_ref, y_tip, u every 0.5 s and the tracking RMS after the first second. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "ipmc_controller.h"
#include "ipmcctl_config.h"
#include "ipmcn_model.h"
#include "ipmcn_setup.h" /* ipmcn_coeffs */

#define H 1e-3 /* plant step (s) */

int main(void)
{
    const double* p = IPMCCTL_PLANT_PARAMS;
    double x[6] = {0}, xn[6], yqs = 0.0, coeff[64], out[16], h = H, V = 0.0, ref[IPMCCTL_N], sq = 0.0;
    const casadi_real* a[8] = {p, &h};
    casadi_real* r[8] = {coeff};
    ipmcn_coeffs(a, r, 0, 0, 0); /* the sub-step's coefficients for 1 ms (models.stepper) */
    ipmcctl* c = malloc(ipmcctl_size());
    ipmcctl_init(c);
    int every = (int)lround(ipmcctl_sample_time() / H), n = (int)lround(20.0 / H), counted = 0;
    for (int k = 0; k < n; ++k) {
        double t = k * H;
        const casadi_real* ao[3] = {x, &V, p};
        casadi_real* ro[1] = {out};
        ipmcn_outputs(ao, ro, 0, 0, 0); /* out[0] = i, out[1] = y_tip */
        if (k % every == 0) {
            ipmcctl_preview(2, IPMCCTL_SINE_AMPLITUDE, IPMCCTL_SINE_FREQUENCY, t, ref);
            ipmcctl_step(c, out[1], out[0], ref, &V);
        }
        V = ipmcctl_command(c, (k % every) * H); /* held, or the controller's staircase over the sample */
        const casadi_real* as[6] = {x, &yqs, &V, p, coeff, &h};
        casadi_real* rs[2] = {xn, &yqs};
        ipmcn_substep(as, rs, 0, 0, 0);
        for (int j = 0; j < 6; ++j) x[j] = xn[j];
        ipmcn_outputs(ao, ro, 0, 0, 0);
        double r_end = ipmcctl_reference(2, IPMCCTL_SINE_AMPLITUDE, IPMCCTL_SINE_FREQUENCY, t + H);
        double e = out[1] - r_end;
        if (t + H > 1.0) { sq += e * e; ++counted; }
        if ((k + 1) % 500 == 0) printf("%.3f %.6e %.6e %.6f\n", t + H, r_end, out[1], V);
    }
    long solves, constrained, failures, iters;
    ipmcctl_counters(c, &solves, &constrained, &failures, &iters);
    printf("rms_um %.4f solves %ld constrained %ld failures %ld\n", 1e6 * sqrt(sq / counted), solves, constrained, failures);
    free(c);
    return 0;
}
