/* IPMC_MPC's back end on the one front's value-array back end (native/array_backend.c): the controller library (ipmc_controller.h).
 *
 * ipmcctl_step runs at each sample instant t_start + k Ts, in the first fmi2DoStep that starts at or after it;
 * V_cmd holds between samples.  The reference over the horizon comes from `scenario`: generated inside
 * (1 step, 2 sine) or the input y_ref held (0).  With loop delays the plan, and so the generated reference,
 * starts delay_u after the sample, when the command reaches the plant.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_cs_backend.h"
#include "fmi2_cs_vars.h"
#include "ipmc_controller.h"

#define MAX_HORIZON 256

typedef struct {
    double t_start;
    long k_next; /* index of the next sample instant */
    int warned_long_step;
    double ref[MAX_HORIZON];
} Mpc; /* followed by the controller's bytes (ipmcctl_size()) */

static ipmcctl* controller(void* b) { return (ipmcctl*)((char*)b + sizeof(Mpc)); }

size_t backend_size(void) { return sizeof(Mpc) + ipmcctl_size(); }

const char* backend_check(void)
{
    return ipmcctl_horizon() > MAX_HORIZON ? "the controller's horizon is longer than the FMU's reference buffer"
                                           : NULL;
}

int backend_init(void* b, double* v, double t0, char* msg, size_t size)
{
    Mpc* m = (Mpc*)b;
    memset(m, 0, sizeof *m);
    ipmcctl_init(controller(b));
    if (ipmcctl_set_limits(controller(b), v[VR_V_MAX], v[VR_DU_MAX], v[VR_Y_MAX]) != IPMCCTL_OK) {
        snprintf(msg, size, "the limits V_max = %g V, du_max = %g V, y_max = %g m must be finite and > 0",
                 v[VR_V_MAX], v[VR_DU_MAX], v[VR_Y_MAX]);
        return BACKEND_ERROR;
    }
    if (ipmcctl_set_delays(controller(b), v[VR_DELAY_Y], v[VR_DELAY_I], v[VR_DELAY_U]) != IPMCCTL_OK) {
        snprintf(msg, size, "the loop delays delay_u + delay_y = %g s and delay_u + delay_i = %g s must not exceed "
                 "the sample time Ts = %g s", v[VR_DELAY_U] + v[VR_DELAY_Y], v[VR_DELAY_U] + v[VR_DELAY_I],
                 ipmcctl_sample_time());
        return BACKEND_ERROR;
    }
    v[VR_V_CMD] = v[VR_SOLVES] = v[VR_SOLVER_FAILURES] = 0.0;
    v[VR_T_SAMPLE] = 0.0; /* before the first sample */
    m->t_start = t0;
    return BACKEND_OK;
}

/* one sample at communication point t: read the inputs, compute and hold the command */
static int sample(Mpc* m, ipmcctl* ctl, double* v, double t, char* msg, size_t size)
{
    int N = ipmcctl_horizon(), sc = (int)v[VR_SCENARIO];
    double R = v[VR_R_SERIES], i = R > 0.0 ? v[VR_V_SHUNT] / R : v[VR_I], u = v[VR_V_CMD];
    if (sc == 0)
        for (int k = 0; k < N; ++k) m->ref[k] = v[VR_Y_REF];
    else
        ipmcctl_preview(sc, v[VR_AMPLITUDE], v[VR_FREQUENCY], t - m->t_start + v[VR_DELAY_U], m->ref);
    if (ipmcctl_step(ctl, v[VR_Y_MEAS], i, m->ref, &u) == IPMCCTL_BAD_INPUT) {
        snprintf(msg, size, "a non-finite measurement (y_meas = %g m, current = %g A) or reference", v[VR_Y_MEAS], i);
        return BACKEND_ERROR;
    }
    long solves, failures;
    ipmcctl_counters(ctl, &solves, NULL, &failures, NULL);
    v[VR_V_CMD] = u;
    v[VR_T_SAMPLE] = t;
    v[VR_SOLVES] = (double)solves;
    v[VR_SOLVER_FAILURES] = (double)failures;
    return BACKEND_OK;
}

int backend_step(void* b, double* v, double t, double h, char* msg, size_t size)
{
    Mpc* m = (Mpc*)b;
    double Ts = ipmcctl_sample_time(), eps = 1e-9 * Ts;
    if (t >= m->t_start + (double)m->k_next * Ts - eps) {
        int rc = sample(m, controller(b), v, t, msg, size);
        if (rc != BACKEND_OK) return rc;
        long k = (long)floor((t - m->t_start + eps) / Ts) + 1; /* the next instant after t */
        m->k_next = k > m->k_next + 1 ? k : m->k_next + 1;
    }
    if (h > Ts + eps && !m->warned_long_step) {
        m->warned_long_step = 1;
        snprintf(msg, size, "communication step %g s is longer than the sample time %g s: the controller samples "
                 "once per step", h, Ts);
        return BACKEND_WARNING;
    }
    return BACKEND_OK;
}
