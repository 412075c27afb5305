/* The IPMC tip-deflection controller as a C library: the extended Kalman filter and the real-time-iteration MPC
 * of ipmc-fmu (controller/control/estimator.py, mpc.py), plain C99 with libc and libm only.
 *
 * One sample:  ipmcctl_step(c, y_meas, i_meas, ref, &u)
 *   y_meas  the sensor reading of the tip deflection (m), i_meas the strip's current (A),
 *   ref     the reference over the horizon: ref[k] = y_ref(t + (k + 1) Ts), k = 0 .. ipmcctl_horizon() - 1 (m),
 *   u       the voltage to apply now and hold for one sample time (V), or, when ipmcctl_command_steps() > 1,
 *           the voltage the command reaches at the sample's end: apply ipmcctl_command(c, s) at s seconds after
 *           the sample (a staircase from the last command to u in ipmcctl_command_steps() equal steps).
 * With loop delays (ipmcctl_set_delays) u is the voltage for the sample starting when it reaches the plant.
 * Horizon, sample time, weights and the model's parameters are fixed when the sources are generated
 * (`ipmc build`, from the parameter set it was given); the limits can be changed between samples, and the series
 * resistance of the bench (shunt + contact, which the model predicts with) before the first.
 * Generated sources: ipmcctl_generated.c/.h (casadi, from the models/ equations), ipmcctl_config.h.
 */
#ifndef IPMC_CONTROLLER_H
#define IPMC_CONTROLLER_H

#include <stddef.h>

#define IPMCCTL_OK 0
#define IPMCCTL_SOLVER_FAILED 1 /* the shifted previous plan was applied (counted); the loop goes on */
#define IPMCCTL_BAD_INPUT 2     /* a non-finite measurement or reference: nothing changed, u not written */
#define IPMCCTL_SET_ASIDE 3     /* a reading beyond the bench's (IPMCCTL_IMPLAUSIBLE): the shifted plan (counted) */
#define IPMCCTL_BAD_LIMITS 3
#define IPMCCTL_BAD_DELAYS 4
#define IPMCCTL_BAD_SERIES 5
#define IPMCCTL_BAD_LEARNING 6
#define IPMCCTL_LEARN_MAX_HARMONICS 16

typedef struct ipmcctl ipmcctl;

size_t ipmcctl_size(void);                 /* bytes of a controller (plain values: memcpy copies its state) */
void ipmcctl_init(ipmcctl* c);             /* the filter's prior, a zero plan, the built-in limits */
int ipmcctl_set_limits(ipmcctl* c, double V_max, double du_max, double y_max); /* V, V per sample, m */
/* Loop delays (s), before the first step: d_y and d_i, how old y_meas and i_meas are at the sample; d_u, how
 * long after it the plant receives u.  All >= 0, d_u + d_y <= Ts, d_u + d_i <= Ts; 0 (the default) with a
 * Gauss-Seidel master.  The filter then predicts over them, and ref[k] must be y_ref(t + d_u + (k + 1) Ts). */
int ipmcctl_set_delays(ipmcctl* c, double d_y, double d_i, double d_u);
/* The series resistance R_series >= 0 (Ohm) between the driver and the strip, before the first step (default: the
 * parameter set's, IPMCCTL_R_SERIES): the model predicts the current and the terminal voltage through it. */
int ipmcctl_set_series_resistance(ipmcctl* c, double R_series);
int ipmcctl_step(ipmcctl* c, double y_meas, double i_meas, const double* ref, double* u);
/* The learning layer for a periodic reference (controller/control/learning.py, `ipmc control --learn on`), before
 * the first step: frequency > 0 (Hz, the reference's), harmonics the highest harmonic learned, 1 <= harmonics <=
 * 2 IPMCCTL_LEARN_MAX_HARMONICS - 1 (the odd ones up to it are learned), 0 < gain <= 1 (the build's defaults:
 * IPMCCTL_LEARN_HARMONICS, IPMCCTL_LEARN_GAIN).  Then one sample is
 *   ipmcctl_step_learning(c, t, ref_now, y_meas, i_meas, ref, &u)
 * with t the sample's time since the start (s) and ref_now = y_ref(t): the layer learns from the error
 * ref_now - y_meas, half period by half period, a correction in the reference's odd harmonics that it adds to
 * ref[k] before ipmcctl_step (the constraints hold: it only moves the reference).  Without ipmcctl_set_learning it
 * is ipmcctl_step. */
int ipmcctl_set_learning(ipmcctl* c, double frequency, int harmonics, double gain);
/* After ipmcctl_set_learning, before the first step: the reading's delay behind the tip (s, 0 <= lag <= a quarter of
 * the period; 0 if not called), e.g. the sensor's lag: the layer zeroes the tip's error, not the reading's. */
int ipmcctl_set_learning_lag(ipmcctl* c, double lag);
int ipmcctl_step_learning(ipmcctl* c, double t, double ref_now, double y_meas, double i_meas, const double* ref,
                          double* u);
/* periods seen and learned from, the last period's error RMS (m), the correction's norm (m) */
void ipmcctl_learning_state(const ipmcctl* c, long* periods, long* learned, double* error_rms, double* norm);
/* |theta_h| (m) of a learned harmonic h (odd, 1 .. harmonics; 0 for another) */
double ipmcctl_learning_amplitude(const ipmcctl* c, int harmonic);
/* the layer's estimate of the loop's response T(j h w) at a learned harmonic (NaN for another) */
void ipmcctl_learning_response(const ipmcctl* c, int harmonic, double* re, double* im);
int ipmcctl_learn_harmonics(void);         /* the build's defaults (learning.py HARMONICS, GAIN) */
double ipmcctl_learn_gain(void);

int ipmcctl_horizon(void);                 /* N samples */
/* how the command moves over a sample: 1 held; S > 1 from the last command to the new one in S equal steps */
int ipmcctl_command_steps(void);
/* the voltage to apply `since` s after the last sample (0 <= since < Ts): its step of the staircase (u when held) */
double ipmcctl_command(const ipmcctl* c, double since);
double ipmcctl_sample_time(void);          /* Ts (s) */
double ipmcctl_series_resistance(const ipmcctl* c); /* R_series (Ohm) the model predicts with */
int ipmcctl_state_size(void);              /* length of the filter's state z = [x, a, d] */
const double* ipmcctl_state(const ipmcctl* c);  /* the filter's estimate z */
const double* ipmcctl_plan(const ipmcctl* c);   /* the current plan U (horizon samples, V) */
void ipmcctl_counters(const ipmcctl* c, long* solves, long* constrained, long* failures, long* qp_iterations);
/* times the filter started again from the measurements (lost: IPMCCTL_RESTART_AFTER failed samples in a row, or a
 * non-finite estimate) */
long ipmcctl_restarts(const ipmcctl* c);
int ipmcctl_restart_after(void);
/* readings beyond this many y_max (or V_max / R_series for the current) are set aside */
double ipmcctl_implausible(void);

/* the built-in references: 1 = step of height a at t >= 0, 2 = sine a sin(2 pi f t) (thesis section 5.5) */
double ipmcctl_reference(int scenario, double a, double f, double t);
void ipmcctl_preview(int scenario, double a, double f, double t, double* ref); /* ref[k] at t + (k + 1) Ts */

#endif
