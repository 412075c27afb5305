/* LaserSensor_native's back end on the co-simulation front: the stepping of models.laser_sensor.LaserSensor.
 *
 * The formulas (the lag over a step, the reading) are casadi's C of the models' functions (ipmcs_model.c); the
 * dead time keeps the inputs it still needs in a ring of IPMCS_HISTORY entries.  No noise generator: the Python
 * sensor's noise is numpy's PCG64 normal stream, which this back end does not reproduce, so noise_sigma must be 0.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_cs_backend.h"
#include "fmi2_cs_vars.h"
#include "ipmcs_model.h"
#include "ipmcs_model_config.h"
#include "bench_calls.h"

typedef struct {
    double t, z;         /* time since initialisation; lag state, or the delayed input */
    double p[4];         /* range, resolution, response_time, v_full */
    int lag;
    int head, count;     /* the dead time's history: (time the value started, value) */
    double hist_t[IPMCS_HISTORY], hist_y[IPMCS_HISTORY];
} Sensor;

size_t backend_size(void) { return sizeof(Sensor); }

const char* backend_check(void)
{
    if (!bench_fits(ipmcs_lag_work) || !bench_fits(ipmcs_read_work))
        return "the generated sensor functions need more work memory than the back end provides";
    return NULL;
}

static void reading(const Sensor* s, double* v)
{
    double in[5] = {s->z, 0.0, s->p[0], s->p[1], s->p[3]}, out[3];
    bench_call(ipmcs_read, in, 5, out, 3);
    v[VR_Y_MEAS] = out[0];
    v[VR_V_OUT] = out[1];
    v[VR_IN_RANGE] = out[2];
}

int backend_init(void* b, double* v, double t0, char* msg, size_t size)
{
    (void)t0;
    Sensor* s = (Sensor*)b;
    if (v[VR_NOISE_SIGMA] != 0.0) {
        snprintf(msg, size, "parameter noise_sigma = %g m: %s has no noise generator, it must be 0 here (LaserSensor.fmu "
                 "draws the noise)", v[VR_NOISE_SIGMA], FRONT_NAME);
        return BACKEND_ERROR;
    }
    memset(s, 0, sizeof *s);
    double p[4] = {v[VR_RANGE], v[VR_RESOLUTION], v[VR_RESPONSE_TIME], v[VR_V_FULL]};
    memcpy(s->p, p, sizeof p);
    s->lag = v[VR_RESPONSE_MODEL] == IPMCS_LAG;
    reading(s, v);
    return BACKEND_OK;
}

int backend_step(void* b, double* v, double t, double h, char* msg, size_t size)
{
    (void)t;
    Sensor* s = (Sensor*)b;
    double y = v[VR_Y];
    if (s->lag) {
        double in[4] = {s->z, y, h, s->p[2]};
        bench_call(ipmcs_lag, in, 4, &s->z, 1);
    } else {
        if (s->count == IPMCS_HISTORY) {
            snprintf(msg, size, "the dead time of %g s needs more than %d stored inputs at steps of %g s; take longer "
                     "steps or LaserSensor.fmu", s->p[2], IPMCS_HISTORY, h);
            return BACKEND_ERROR;
        }
        int tail = (s->head + s->count) % IPMCS_HISTORY;
        s->hist_t[tail] = s->t;
        s->hist_y[tail] = y;
        s->count += 1;
        double t_seen = s->t + h - s->p[2];
        while (s->count > 1 && s->hist_t[(s->head + 1) % IPMCS_HISTORY] <= t_seen + IPMCS_TIME_TOL) {
            s->head = (s->head + 1) % IPMCS_HISTORY;
            s->count -= 1;
        }
        s->z = s->hist_t[s->head] <= t_seen + IPMCS_TIME_TOL ? s->hist_y[s->head] : 0.0;
    }
    s->t += h;
    reading(s, v);
    return BACKEND_OK;
}
