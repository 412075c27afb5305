/* IPMC_MPC's back end on the one front's value-array back end (native/array_backend.c): the controller library (ipmc_controller.h).
 *
 * ipmcctl_step runs at each sample instant t_start + k Ts, in the first fmi2DoStep that starts at or after it;
 * V_cmd holds between samples (a controller built with command_steps > 1: its staircase, ipmcctl_command).  The reference over the horizon comes from `scenario`: generated inside
 * (1 step, 2 sine) or the input y_ref held (0).  With loop delays the plan, and so the generated reference,
 * starts delay_u after the sample, when the command reaches the plant.  With learn = 1 (the sine only) the
 * controller's learning layer moves it by what it learned of the error the loop leaves (ipmcctl_step_learning).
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
    int aside;   /* the last sample's reading was set aside */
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
    double R = v[VR_R_SERIES];
    if (R != 0.0 && !(R >= 1e-6)) { /* v_shunt / R would overflow on any measurement */
        snprintf(msg, size, "parameter R_series = %g Ohm: must be 0 (the current is the input i) or at least 1e-6 Ohm "
                 "(the current is v_shunt / R_series)", R);
        return BACKEND_ERROR;
    }
    if (ipmcctl_set_series_resistance(controller(b), R) != IPMCCTL_OK) {
        snprintf(msg, size, "parameter R_series = %g Ohm must be finite", R);
        return BACKEND_ERROR;
    }
    if (v[VR_LEARN] != 0.0) { /* the learning layer: a periodic reference of a known frequency */
        if ((int)v[VR_SCENARIO] != 2) {
            snprintf(msg, size, "learn = 1 learns a periodic reference: it needs scenario = 2 (the sine), not "
                     "scenario = %d", (int)v[VR_SCENARIO]);
            return BACKEND_ERROR;
        }
        if (ipmcctl_set_learning(controller(b), v[VR_FREQUENCY], ipmcctl_learn_harmonics(), ipmcctl_learn_gain()) !=
            IPMCCTL_OK) {
            snprintf(msg, size, "learn = 1 needs the sine's frequency > 0 Hz, not frequency = %g Hz", v[VR_FREQUENCY]);
            return BACKEND_ERROR;
        }
        if (ipmcctl_set_learning_lag(controller(b), v[VR_SENSOR_LAG]) != IPMCCTL_OK) {
            snprintf(msg, size, "parameter sensor_lag = %g s must be finite, >= 0 and at most a quarter of the sine's "
                     "period (%g s)", v[VR_SENSOR_LAG], 0.25 / v[VR_FREQUENCY]);
            return BACKEND_ERROR;
        }
    }
    v[VR_V_CMD] = v[VR_SOLVES] = v[VR_SOLVER_FAILURES] = v[VR_LEARNING_NORM] = 0.0;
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
    long restarts = ipmcctl_restarts(ctl);
    double ts = t - m->t_start;
    int rc = v[VR_LEARN] != 0.0 ? ipmcctl_step_learning(ctl, ts, ipmcctl_reference(sc, v[VR_AMPLITUDE], v[VR_FREQUENCY],
                                                                                   ts), v[VR_Y_MEAS], i, m->ref, &u)
                                : ipmcctl_step(ctl, v[VR_Y_MEAS], i, m->ref, &u);
    int was_aside = m->aside;
    m->aside = rc == IPMCCTL_SET_ASIDE;
    if (rc == IPMCCTL_BAD_INPUT) {
        snprintf(msg, size, "a non-finite measurement (y_meas = %g m, current = %g A) or reference", v[VR_Y_MEAS], i);
        return BACKEND_ERROR;
    }
    long solves, failures;
    ipmcctl_counters(ctl, &solves, NULL, &failures, NULL);
    v[VR_V_CMD] = ipmcctl_command(ctl, 0.0); /* u, or the first step of the staircase towards it */
    v[VR_T_SAMPLE] = t;
    v[VR_SOLVES] = (double)solves;
    v[VR_SOLVER_FAILURES] = (double)failures;
    ipmcctl_learning_state(ctl, NULL, NULL, NULL, &v[VR_LEARNING_NORM]);
    if (m->aside && !was_aside) { /* the first of a run of them */
        double f = ipmcctl_implausible();
        snprintf(msg, size, "at t = %g s the reading y_meas = %g m, current = %g A is beyond what the bench can give "
                 "(%g y_max = %g m, %g V_max / R_series): set aside while it lasts, the plan held (solver_failures "
                 "counts each sample)", t, v[VR_Y_MEAS], i, f, f * v[VR_Y_MAX], f);
        return BACKEND_WARNING;
    }
    if (ipmcctl_restarts(ctl) > restarts) {
        snprintf(msg, size, "at t = %g s the filter had lost the strip (its estimate non-finite, or no feasible plan in "
                 "%d samples: an absurd measurement?) and starts again from the measurements; solver_failures = %ld",
                 t, ipmcctl_restart_after(), failures);
        return BACKEND_WARNING;
    }
    return BACKEND_OK;
}

int backend_step(void* b, double* v, double t, double h, char* msg, size_t size)
{
    Mpc* m = (Mpc*)b;
    /* round-off of a host's clock: the front accepts a communication point within 1e-9 |t| of the last step's end,
     * and a host that adds up its steps (t += h) is that far from the sample instants after a long run */
    double Ts = ipmcctl_sample_time(), eps = 1e-9 * (Ts + fabs(t));
    if (h > Ts + eps) {
        snprintf(msg, size, "the communication step %g s is longer than IPMC_MPC's sample time Ts = %g s: it would "
                 "sample once per step, not every Ts; step by Ts or less (its DefaultExperiment's stepSize; fmpy "
                 "simulate: --output-interval %g)", h, Ts, Ts);
        return BACKEND_ERROR;
    }
    if (t >= m->t_start + (double)m->k_next * Ts - eps) {
        int rc = sample(m, controller(b), v, t, msg, size);
        if (rc == BACKEND_ERROR) return rc; /* nothing sampled: the next step tries again */
        long k = (long)floor((t - m->t_start + eps) / Ts) + 1; /* the next instant after t */
        m->k_next = k > m->k_next + 1 ? k : m->k_next + 1;
        return rc; /* a warning: sampled, and said */
    }
    if (m->k_next > 0) v[VR_V_CMD] = ipmcctl_command(controller(b), t - v[VR_T_SAMPLE]);
    return BACKEND_OK;
}
