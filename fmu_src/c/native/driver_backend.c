/* VoltageDriver_native's back end on the co-simulation front: the stepping of models.voltage_driver.VoltageDriver.
 *
 * The formulas (waveform, the DAC code of a command, the slew) are casadi's C of the models' functions
 * (ipmcd_model.c); this file walks the DAC's update grid n / update_rate as VoltageDriver.step does.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_cs_backend.h"
#include "fmi2_cs_vars.h"
#include "ipmcd_model.h"
#include "ipmcd_model_config.h"
#include "bench_calls.h"

typedef struct {
    double t, held, V;  /* time since initialisation, the latched value, the analog output */
    long long n;        /* index of the next DAC update */
    double lsb, limit, period, rate, wave[5];
    long long settle;   /* updates the output needs to follow a latched value */
    int external;
} Driver;

size_t backend_size(void) { return sizeof(Driver); }

const char* backend_check(void)
{
    if (!bench_fits(ipmcd_waveform_work) || !bench_fits(ipmcd_latch_work) || !bench_fits(ipmcd_slew_work))
        return "the generated driver functions need more work memory than the back end provides";
    return NULL;
}

static double waveform_at(const Driver* d, double t, double V_cmd)
{
    double in[7] = {d->wave[0], d->wave[1], d->wave[2], d->wave[3], d->wave[4], t, V_cmd}, out;
    bench_call(ipmcd_waveform, in, 7, &out, 1);
    return out;
}

static double latch(const Driver* d, double cmd)
{
    double in[3] = {cmd, d->limit, d->lsb}, out;
    bench_call(ipmcd_latch, in, 3, &out, 1);
    return out;
}

static void slew(Driver* d, double span)
{
    double in[4] = {d->V, d->held, d->rate, span};
    bench_call(ipmcd_slew, in, 4, &d->V, 1);
}

int backend_init(void* b, double* v, double t0, char* msg, size_t size)
{
    (void)t0; (void)msg; (void)size;
    Driver* d = (Driver*)b;
    memset(d, 0, sizeof *d);
    d->lsb = 2.0 * v[VR_DAC_RANGE] / ldexp(1.0, (int)v[VR_BITS]);
    d->limit = fmin(v[VR_V_SAT], v[VR_DAC_RANGE]);
    d->period = 1.0 / v[VR_UPDATE_RATE];
    d->rate = v[VR_SLEW_RATE];
    /* updates to follow a full-scale change: capped (a slow slew), which changes nothing, as at most
     * IPMCD_MAX_UPDATES updates are stepped through */
    double settle = ceil(2.0 * d->limit / d->rate / d->period) + 2.0;
    d->settle = settle < 1e15 ? (long long)settle : (long long)1e15;
    d->external = v[VR_MODE] == IPMCD_EXTERNAL;
    double wave[5] = {v[VR_MODE], v[VR_AMPLITUDE], v[VR_FREQUENCY], v[VR_OFFSET], v[VR_START_TIME]};
    memcpy(d->wave, wave, sizeof wave);
    v[VR_V] = 0.0;
    return BACKEND_OK;
}

/* bounded time for any step: past IPMCD_MAX_UPDATES updates only the last ones are stepped through (the output
 * follows each latched value within `settle` updates, so the earlier ones leave no trace) */
static void skip_to_last_updates(Driver* d, double t_end, double eps)
{
    long long last = (long long)ceil((t_end - eps) / d->period) - 1, max_updates = IPMCD_MAX_UPDATES;
    if (last - d->n <= (max_updates > d->settle ? max_updates : d->settle)) return;
    long long first = last - (d->settle < max_updates ? d->settle : max_updates) + 1;
    d->t = fmax(d->t, (double)(first - 1) * d->period);
    if (!d->external) d->held = latch(d, waveform_at(d, (double)(first - 1) * d->period, 0.0));
    d->V = d->held;
    d->n = first;
}

int backend_step(void* b, double* v, double t, double h, char* msg, size_t size)
{
    (void)t; (void)msg; (void)size;
    Driver* d = (Driver*)b;
    double V_cmd = v[VR_V_CMD], t_end = d->t + h, eps = IPMCD_TIME_TOL * fmax(1.0, t_end);
    skip_to_last_updates(d, t_end, eps);
    for (;;) { /* every DAC update in [t, t_end) */
        double t_next = (double)d->n * d->period;
        if (t_next >= t_end - eps) break; /* an update at t_end belongs to the next step */
        slew(d, fmax(t_next - d->t, 0.0));
        d->t = fmax(d->t, t_next);
        d->held = latch(d, d->external ? V_cmd : waveform_at(d, t_next, V_cmd));
        d->n += 1;
        if (d->external) { /* the command is held over the step: later updates latch the same code */
            long long n_end = (long long)ceil((t_end - eps) / d->period);
            if (n_end > d->n) d->n = n_end;
            break;
        }
    }
    slew(d, t_end - d->t);
    d->t = t_end;
    v[VR_V] = d->V;
    return BACKEND_OK;
}
