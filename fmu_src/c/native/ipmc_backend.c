/* IPMC_native's back end on the one front (front/fmi2_backend.h): the IPMC plant in C, with no Python on the
 * target.
 *
 * Every formula is in ipmcn_model.c, generated at build time by casadi from the `models` package
 * (fmu_src/build/plant_codegen.py); the model's tables (parameter defaults and limits, the variants, what each value
 * reference is) are in ipmcn_vars.h, generated from IPMC.fmu's own modelDescription.xml and models.parameters
 * (described by fmu_src/build/ipmc_native.py, written by fmu_src/build/front_tables.py).  The front has checked every
 * argument (value references, types, causalities, NaN, the call order) before a call gets here; this file checks
 * what only the model knows: the parameter set at initialisation, |V| against V_max, the state after a step, and
 * the bytes of a serialised state.
 */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_backend.h"
#include "ipmcn_model.h"
#include "ipmcn_setup.h"

/* what a variable of the table is; the generated table below refers to these */
enum Kind {
    K_INPUT_V, K_OUTPUT, K_V_APPLIED, K_V_SHUNT, K_PROFILE, K_SLOPE, K_OVERVOLTAGE,
    K_PARAM, K_SPECIMEN, K_VARIANT, K_FMU_ERROR, K_X_PROFILE, K_F_MODE, K_STATE, K_DERIVATIVE
};
typedef struct { int kind; int index; } VarInfo; /* by value reference; names and types: fmi2_vars.h */
typedef int (*casadi_fn)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);
typedef int (*casadi_work_fn)(casadi_int*, casadi_int*, casadi_int*, casadi_int*);

#include "ipmcn_vars.h"

#define MAGIC_STATE 0x53544154u /* "STAT" */
#define N_X 6
#define N_PROF (N_PROFILE + 1)
#define MAX_IN 8
#define MAX_OUT 4

/* the call order as the model keeps it (a state records it; the front's MODE_* is 1 << Mode) */
typedef enum { M_INSTANTIATED, M_INIT, M_STEP, M_TERMINATED } Mode;

/* Everything a get/set FMU state must restore: plain values only, so that it can be copied and
 * serialised as bytes. */
typedef struct {
    uint32_t magic;
    int32_t mode;
    int32_t specimen, variant, specimen_set, variant_set;
    int32_t over, t_free;
    unsigned char pset_flag[N_PARAMS];
    double pset[N_PARAMS];
    double p[N_PARAMS];
    double x[N_X], yqs;
    double vx[MAX_VARIANT_STATES], vy;
    double V, V_applied;
    double t_start, t;
} State;

typedef struct {
    Front* front;
    State s;
    double vparams[MAX_VARIANT_PARAMS];
    double out[N_OUTPUTS], prof[N_PROF], fixed[N_PROFILE + 1];
    int prof_valid;
    double coeff_h, coeff[N_COEFFS];
    int coeff_valid;
    double vmodel_dt, vmodel[MAX_VARIANT_MODEL];
    int vmodel_valid;
    int fmu_error; /* the fmu_error output: the last initialisation or step failed */
    int me;        /* instantiated for Model Exchange: the host integrates x */
    int dirty;     /* Model Exchange: V or x changed since the outputs were computed */
    double V_event; /* Model Exchange: V_applied and the sign of m_r at the last event (be_me_restart) */
    int m_r_sign;
    casadi_int* iw;
    casadi_real* w;
} Ipmc;

/* log an error: 0 (for the model's helpers), and the fmu_error output set */
static int ipmc_fail(Ipmc* c, const char* fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    front_vlog(c->front, BE_ERROR, NULL, fmt, ap);
    va_end(ap);
    c->fmu_error = 1;
    return 0;
}

/* shortest decimal that reads back as the same double (Python's repr) */
static void repr(double v, char* out, size_t n)
{
    if (isnan(v)) { snprintf(out, n, "nan"); return; }
    if (isinf(v)) { snprintf(out, n, v > 0 ? "inf" : "-inf"); return; }
    for (int prec = 1; prec <= 17; ++prec) {
        snprintf(out, n, "%.*g", prec, v);
        if (strtod(out, NULL) == v) break;
    }
    if (!strpbrk(out, ".eEn")) strncat(out, ".0", n - strlen(out) - 1);
}

/* ---------------- generated functions ---------------- */

static int call(Ipmc* c, casadi_fn f, const double* a0, const double* a1, const double* a2,
                const double* a3, const double* a4, const double* a5, double* r0, double* r1)
{
    const casadi_real* arg[MAX_IN] = {a0, a1, a2, a3, a4, a5, 0, 0};
    casadi_real* res[MAX_OUT] = {r0, r1, 0, 0};
    return f(arg, res, c->iw, c->w, 0);
}

static int all_finite(const double* v, int n)
{
    for (int k = 0; k < n; ++k)
        if (!isfinite(v[k])) return 0;
    return 1;
}

/* the parameter set in force before initialisation: specimen defaults, build defaults, then the host's */
static void effective_params(const Ipmc* c, double* p)
{
    int sel = (c->s.specimen >= 1 && c->s.specimen <= N_SPECIMENS) ? c->s.specimen : 1;
    for (int k = 0; k < N_PARAMS; ++k) {
        p[k] = SPECIMEN_DEFAULTS[sel - 1][k];
        if (BUILD_OVERRIDE[k]) p[k] = BUILD_VALUES[k];
        if (c->s.pset_flag[k]) p[k] = c->s.pset[k];
    }
}

static int param_in_range(int k, double x)
{
    return isfinite(x) && x <= P_HI[k] && (P_LO_OPEN[k] ? x > P_LO[k] : x >= P_LO[k]);
}


/* ---------------- instance life cycle ---------------- */

static void defaults(Ipmc* c)
{
    memset(&c->s, 0, sizeof c->s);
    c->s.magic = MAGIC_STATE;
    c->s.mode = M_INSTANTIATED;
    c->s.specimen = 1;
    c->s.variant = 0;
    c->prof_valid = c->coeff_valid = c->vmodel_valid = 0;
    c->fmu_error = 0;
}

void* be_new(Front* f, const char* resources, const char* instance_name, int visible)
{
    (void)resources; (void)instance_name; (void)visible; /* the native FMU needs no resources */
    Ipmc* c = (Ipmc*)calloc(1, sizeof(Ipmc));
    if (!c) {
        front_log(f, BE_ERROR, NULL, "fmi2Instantiate: out of memory");
        return NULL;
    }
    c->front = f;
    casadi_int sz_iw = 0, sz_w = 0;
    for (int k = 0; WORK_FNS[k]; ++k) {
        casadi_int a, r, iw, w;
        WORK_FNS[k](&a, &r, &iw, &w);
        if (a > MAX_IN || r > MAX_OUT) {
            front_log(f, BE_ERROR, NULL, "fmi2Instantiate: generated function %d needs %d arguments", k, (int)a);
            free(c);
            return NULL;
        }
        if (iw > sz_iw) sz_iw = iw;
        if (w > sz_w) sz_w = w;
    }
    c->iw = (casadi_int*)calloc((size_t)sz_iw + 1, sizeof(casadi_int));
    c->w = (casadi_real*)calloc((size_t)sz_w + 1, sizeof(casadi_real));
    if (!c->iw || !c->w) {
        free(c->iw); free(c->w); free(c);
        front_log(f, BE_ERROR, NULL, "fmi2Instantiate: out of memory");
        return NULL;
    }
    defaults(c);
    return c;
}

void be_free(void* b)
{
    Ipmc* c = (Ipmc*)b;
    free(c->iw);
    free(c->w);
    free(c);
}

int be_reset(void* b)
{
    defaults((Ipmc*)b);
    return BE_OK;
}

int be_setup(void* b, int tol_defined, double tol, double t0, int stop_defined, double t1)
{
    (void)tol_defined; (void)tol; (void)stop_defined; (void)t1;
    ((Ipmc*)b)->s.t_start = t0;
    return BE_OK;
}

int be_enter_init(void* b)
{
    ((Ipmc*)b)->s.mode = M_INIT;
    return BE_OK;
}

int be_terminate(void* b)
{
    ((Ipmc*)b)->s.mode = M_TERMINATED;
    return BE_OK;
}

static int check_params(Ipmc* c, const double* p)
{
    char v[40];
    if (c->s.specimen < 1 || c->s.specimen > N_SPECIMENS)
        return ipmc_fail(c, "initialisation failed: parameter specimen = %d is outside the allowed range [1, %d]",
                         c->s.specimen, N_SPECIMENS);
    if (c->s.variant < 0 || c->s.variant > N_VARIANTS - 1)
        return ipmc_fail(c, "initialisation failed: parameter variant = %d is outside the allowed range [0, %d]",
                         c->s.variant, N_VARIANTS - 1);
    for (int k = 0; k < N_PARAMS; ++k) {
        if (!P_CHECKED[k]) continue;
        double x = p[k];
        if (!param_in_range(k, x)) {
            repr(x, v, sizeof v);
            return ipmc_fail(c, "initialisation failed: parameter %s = %s %s is outside the allowed range %s",
                             PARAM_NAMES[k], v, P_UNIT[k], P_RANGE[k]);
        }
    }
    return 1;
}

static void limit(Ipmc* c, double V, double* applied, int* over)
{
    double vmax = c->s.p[P_V_MAX];
    *over = fabs(V) > vmax;
    *applied = *over ? copysign(vmax, V) : V;
    if (*over && !c->s.over) {
        char a[40], b[40], d[40];
        repr(V, a, sizeof a); repr(vmax, b, sizeof b); repr(*applied, d, sizeof d);
        front_log(c->front, BE_WARNING, "logStatusWarning", "input V = %s V exceeds V_max = %s V; %s V is applied",
                  a, b, d);
    }
}

static void refresh(Ipmc* c)
{
    call(c, ipmcn_outputs, c->s.x, &c->s.V_applied, c->s.p, 0, 0, 0, c->out, 0);
    if (c->s.variant) c->out[OUT_Y_TIP] = c->s.vy;
    c->prof_valid = 0;
}

static void load_variant(Ipmc* c)
{
    int v = c->s.variant, sel = c->s.specimen;
    for (int k = 0; k < MAX_VARIANT_PARAMS; ++k) c->vparams[k] = v ? VARIANT_PARAMS[sel - 1][v][k] : 0.0;
    c->vmodel_valid = 0;
}

int be_exit_init(void* b, double t0)
{
    Ipmc* c = (Ipmc*)b;
    c->fmu_error = 0;
    double p[N_PARAMS];
    effective_params(c, p);
    if (!check_params(c, p)) return BE_ERROR; /* stays in initialisation mode: fix and retry */
    if (c->me && c->s.variant != 0) {
        ipmc_fail(c, "fmi2ExitInitializationMode: variant = %d (%s): Model Exchange has the physics tip model "
                  "(variant = 0) only; the tip-model variants are discrete-time models, run them in co-simulation",
                  c->s.variant, c->s.variant > 0 && c->s.variant < N_VARIANTS ? VARIANT_NAMES[c->s.variant] : "?");
        return BE_ERROR;
    }
    State before = c->s;
    memcpy(c->s.p, p, sizeof p);
    memset(c->s.x, 0, sizeof c->s.x);
    memset(c->s.vx, 0, sizeof c->s.vx);
    c->s.vy = 0.0;
    c->s.over = 0;
    call(c, ipmcn_yqs, c->s.x, c->s.p, 0, 0, 0, 0, &c->s.yqs, 0);
    call(c, ipmcn_fixed, c->s.p, 0, 0, 0, 0, 0, c->fixed, 0);
    c->coeff_valid = 0;
    load_variant(c);
    limit(c, c->s.V, &c->s.V_applied, &c->s.over);
    refresh(c);
    if (!all_finite(c->out, N_OUTPUTS) || !isfinite(c->s.yqs)) {
        c->s = before;
        ipmc_fail(c, "initialisation failed: the parameter set gives non-finite outputs at rest (over- or "
                  "underflow); check for extreme values");
        return BE_ERROR;
    }
    c->s.t_start = c->s.t = t0;
    c->s.t_free = 0;
    c->s.mode = M_STEP;
    return BE_OK;
}

/* ---------------- stepping ---------------- */

/* n sub-steps of length h; keep: cache the coefficients (ordinary steps repeat their length, within the last bits
 * with a host's accumulated times: models.stepper.COEFF_REUSE, Decision N6) */
static int run_substeps(Ipmc* c, double V, long n, double h, int keep, double* x, double* y)
{
    double scratch[N_COEFFS], xn[N_X];
    const double* cf = c->coeff;
    if (!(c->coeff_valid && fabs(c->coeff_h - h) <= COEFF_REUSE * h)) {
        call(c, ipmcn_coeffs, c->s.p, &h, 0, 0, 0, 0, scratch, 0);
        if (!all_finite(scratch, N_COEFFS)) {
            char hs[40];
            repr(h, hs, sizeof hs);
            ipmc_fail(c, "fmi2DoStep failed: the bending mode (%.3g Hz, zeta = %g) cannot be discretised over %s s; use a "
                 "smaller step or beam = false", c->fixed[0], c->s.p[P_ZETA], hs);
            return 0;
        }
        cf = scratch;
        if (keep) {
            memcpy(c->coeff, scratch, sizeof scratch);
            c->coeff_h = h;
            c->coeff_valid = 1;
        }
    }
    for (long j = 0; j < n; ++j) {
        call(c, ipmcn_substep, x, y, &V, c->s.p, cf, &h, xn, y);
        memcpy(x, xn, sizeof xn);
    }
    return 1;
}

/* the sub-step plan of models.stepper.substep_plan: H_MAX sub-steps, then doubling ones past FINE_SPAN */
static int advance_plant(Ipmc* c, double V, double dt, double* x, double* yqs)
{
    double n_real = ceil(dt / H_MAX - 1e-9);
    if (n_real <= (double)N_FINE) {
        long n = n_real < 1.0 ? 1 : (long)n_real;
        return run_substeps(c, V, n, dt / (double)n, 1, x, yqs);
    }
    if (!run_substeps(c, V, N_FINE, H_MAX, 1, x, yqs)) return 0;
    double rest = dt - FINE_SPAN, h = 2.0 * H_MAX;
    while (rest > 2.0 * h) { /* at most ~1030 pieces for the largest double */
        if (!run_substeps(c, V, 1, h, 0, x, yqs)) return 0;
        rest -= h;
        h *= 2.0;
    }
    return run_substeps(c, V, 1, rest, 0, x, yqs);
}


int be_do_step(void* b, double t, double h)
{
    Ipmc* c = (Ipmc*)b;
    char ts[40], hs[40];
    c->fmu_error = 0;
    double V, x[N_X], yqs = c->s.yqs;
    int over;
    limit(c, c->s.V, &V, &over);
    memcpy(x, c->s.x, sizeof x);
    if (!advance_plant(c, V, h, x, &yqs)) return BE_ERROR;
    if (!all_finite(x, N_X) || !isfinite(yqs)) {
        repr(h, hs, sizeof hs); repr(V, ts, sizeof ts);
        ipmc_fail(c, "fmi2DoStep failed: the state became non-finite stepping %s s at V = %s V; the parameters are "
                  "outside the range the integrator can resolve", hs, ts);
        return BE_ERROR;
    }
    double vx[MAX_VARIANT_STATES], vy = c->s.vy;
    if (c->s.variant) {
        int v = c->s.variant;
        double out[N_OUTPUTS];
        call(c, ipmcn_outputs, x, &V, c->s.p, 0, 0, 0, out, 0); /* the current at the step's end drives Asaka */
        if (!c->vmodel_valid || c->vmodel_dt != h) {
            double L = c->s.p[P_L];
            call(c, VMODEL_FNS[v], c->vparams, &L, &h, 0, 0, 0, c->vmodel, 0);
            c->vmodel_dt = h;
            c->vmodel_valid = all_finite(c->vmodel, VARIANT_MODEL_SIZE[v]);
            if (!c->vmodel_valid) {
                ipmc_fail(c, "fmi2DoStep failed: the tip model %s cannot be discretised over %g s", VARIANT_NAMES[v],
                          h);
                return BE_ERROR;
            }
        }
        call(c, VSTEP_FNS[v], c->s.vx, &V, &out[OUT_I], &h, c->vmodel, 0, vx, &vy);
        if (!all_finite(vx, VARIANT_STATES[v]) || !isfinite(vy)) {
            ipmc_fail(c, "fmi2DoStep failed: the tip model %s became non-finite", VARIANT_NAMES[v]);
            return BE_ERROR;
        }
        memcpy(c->s.vx, vx, sizeof vx);
        c->s.vy = vy;
    }
    memcpy(c->s.x, x, sizeof x);
    c->s.yqs = yqs;
    c->s.V_applied = V;
    c->s.over = over;
    c->s.t = t + h; /* the host's clock: no drift between its time and ours */
    c->s.t_free = 0;
    refresh(c);
    return BE_OK;
}

/* ---------------- Model Exchange (the host integrates x; docs/model.md N8) ---------------- */

/* |x| of any state of this model in SI units is far below this (charges in C, migration states ~1, the
 * conductance change in V/Ohm, m, m/s): a larger value is not a state of the plant, whatever its checksum */
#define STATE_BOUND 1e30
static int bounded(const double* x, int n);

void be_me_instantiated(void* b) { ((Ipmc*)b)->me = 1; }

/* outputs, V_applied and the overvoltage flag at the host's x and V (after initialisation); 0 after logging why
 * if the outputs are not finite there */
static int me_refresh(Ipmc* c, const char* fn)
{
    if (!c->me || !c->dirty || !(c->s.mode == M_STEP || c->s.mode == M_TERMINATED)) return 1;
    limit(c, c->s.V, &c->s.V_applied, &c->s.over);
    refresh(c);
    if (!all_finite(c->out, N_OUTPUTS)) {
        char xs[6][40];
        for (int k = 0; k < N_X; ++k) repr(c->s.x[k], xs[k], sizeof xs[k]);
        ipmc_fail(c, "%s: the outputs are not finite at the states x = (%s, %s, %s, %s, %s, %s) the host set; they lie "
                  "outside the model's range", fn, xs[0], xs[1], xs[2], xs[3], xs[4], xs[5]);
        return 0;
    }
    c->dirty = 0;
    return 1;
}

int be_me_set_time(void* b, double t)
{
    ((Ipmc*)b)->s.t = t; /* the plant does not depend on time itself */
    return BE_OK;
}

int be_me_set_states(void* b, const double x[], size_t n)
{
    Ipmc* c = (Ipmc*)b;
    if (!bounded(x, (int)n)) {
        ipmc_fail(c, "fmi2SetContinuousStates: a state beyond %g in magnitude is not a state of this plant; nothing "
                  "was set", STATE_BOUND);
        return BE_ERROR;
    }
    memcpy(c->s.x, x, n * sizeof x[0]);
    c->dirty = 1;
    return BE_OK;
}

int be_me_get_states(void* b, double x[], size_t n)
{
    memcpy(x, ((Ipmc*)b)->s.x, n * sizeof x[0]);
    return BE_OK;
}

int be_me_derivatives(void* b, double dx[], size_t n)
{
    Ipmc* c = (Ipmc*)b;
    double d[N_X];
    if (!(c->s.mode == M_STEP || c->s.mode == M_TERMINATED)) { /* at rest under V = 0 before initialisation */
        for (size_t k = 0; k < n; ++k) dx[k] = 0.0;
        return BE_OK;
    }
    if (!me_refresh(c, "fmi2GetDerivatives")) return BE_ERROR;
    call(c, ipmcn_rhs, c->s.x, &c->s.V_applied, c->s.p, 0, 0, 0, d, 0); /* models.plant.rhs */
    if (!all_finite(d, N_X)) {
        char xs[6][40];
        for (int k = 0; k < N_X; ++k) repr(c->s.x[k], xs[k], sizeof xs[k]);
        ipmc_fail(c, "fmi2GetDerivatives: the derivatives are not finite at x = (%s, %s, %s, %s, %s, %s); the states "
                  "lie outside the model's range", xs[0], xs[1], xs[2], xs[3], xs[4], xs[5]);
        return BE_ERROR;
    }
    memcpy(dx, d, n * sizeof d[0]);
    return BE_OK;
}

/* 1 if the right-hand side jumped since the last event: V_applied changed (the host set another input) or m_r
 * changed sign (dw/dt's kink); the host's integrator must restart there (docs/model.md N8) */
int be_me_restart(void* b)
{
    Ipmc* c = (Ipmc*)b;
    if (!(c->s.mode == M_STEP || c->s.mode == M_TERMINATED)) return 0;
    limit(c, c->s.V, &c->s.V_applied, &c->s.over);
    const int sign = (c->s.x[1] > 0) - (c->s.x[1] < 0);
    const int jumped = c->s.V_applied != c->V_event || (sign != c->m_r_sign && sign != 0);
    c->V_event = c->s.V_applied;
    c->m_r_sign = sign != 0 ? sign : c->m_r_sign;
    return jumped;
}

int be_me_event_indicators(void* b, double z[], size_t n)
{
    if (n > 0) z[0] = ((Ipmc*)b)->s.x[1]; /* m_r: where d|m_r|/dt, and with it dw/dt, changes sign */
    return BE_OK;
}

int be_me_nominals(void* b, double x[], size_t n)
{
    Ipmc* c = (Ipmc*)b;
    double p[N_PARAMS];
    effective_params(c, p);
    const double* pp = c->s.mode == M_STEP || c->s.mode == M_TERMINATED ? c->s.p : p;
    double nominal[N_X];
    call(c, ipmcn_nominals, pp, 0, 0, 0, 0, 0, nominal, 0); /* models.plant.state_nominals */
    for (size_t k = 0; k < n; ++k) x[k] = isfinite(nominal[k]) && nominal[k] > 0.0 ? nominal[k] : 1.0;
    return BE_OK;
}

/* ---------------- values ---------------- */

int be_get_real(void* b, const unsigned vr[], size_t n, double value[])
{
    Ipmc* c = (Ipmc*)b;
    double p[N_PARAMS], dx[N_X];
    const double* pp = c->s.p;
    if (c->s.mode == M_INSTANTIATED || c->s.mode == M_INIT) {
        effective_params(c, p);
        pp = p;
    }
    if (!me_refresh(c, "fmi2GetReal")) return BE_ERROR;
    for (size_t k = 0; k < n; ++k) {
        const VarInfo* vi = &VARS[vr[k]];
        switch (vi->kind) {
        case K_STATE: value[k] = c->s.x[vi->index]; break;
        case K_DERIVATIVE:
            if (pp != c->s.p) {
                value[k] = 0.0; /* at rest before initialisation */
            } else {
                if (be_me_derivatives(b, dx, N_X) != BE_OK) return BE_ERROR;
                value[k] = dx[vi->index];
            }
            break;
        case K_INPUT_V: value[k] = c->s.V; break;
        case K_OUTPUT: value[k] = c->out[vi->index]; break;
        case K_V_APPLIED: value[k] = c->s.V_applied; break;
        case K_V_SHUNT: value[k] = c->out[OUT_I] * c->s.p[P_R_SERIES]; break;
        case K_PROFILE:
        case K_SLOPE: /* only when read: a host that records i and y_tip pays nothing for the profile */
            if (!c->prof_valid) {
                double L = c->s.p[P_L];
                call(c, ipmcn_profile, &c->out[OUT_Y_TIP], &L, 0, 0, 0, 0, c->prof, 0);
                c->prof_valid = 1;
            }
            value[k] = c->prof[vi->kind == K_SLOPE ? N_PROFILE : vi->index];
            break;
        case K_PARAM: value[k] = pp[vi->index]; break;
        case K_X_PROFILE:
        case K_F_MODE:
            if (pp != c->s.p) { /* before initialisation: from the parameters as set so far */
                double fx[N_PROFILE + 1];
                call(c, ipmcn_fixed, pp, 0, 0, 0, 0, 0, fx, 0);
                value[k] = fx[vi->kind == K_F_MODE ? 0 : 1 + vi->index];
            } else {
                value[k] = c->fixed[vi->kind == K_F_MODE ? 0 : 1 + vi->index];
            }
            break;
        default:
            front_log(c->front, BE_ERROR, NULL, "fmi2GetReal: value reference %u cannot be read as Real", vr[k]);
            return BE_ERROR;
        }
    }
    return BE_OK;
}

int be_get_integer(void* b, const unsigned vr[], size_t n, int value[])
{
    Ipmc* c = (Ipmc*)b;
    for (size_t k = 0; k < n; ++k) {
        const VarInfo* vi = &VARS[vr[k]];
        value[k] = vi->kind == K_SPECIMEN ? c->s.specimen : vi->kind == K_VARIANT ? c->s.variant : c->fmu_error;
    }
    return BE_OK;
}

int be_get_boolean(void* b, const unsigned vr[], size_t n, int value[])
{
    Ipmc* c = (Ipmc*)b;
    if (!me_refresh(c, "fmi2GetBoolean")) return BE_ERROR;
    double p[N_PARAMS];
    effective_params(c, p);
    for (size_t k = 0; k < n; ++k) {
        const VarInfo* vi = &VARS[vr[k]];
        if (vi->kind == K_OVERVOLTAGE) value[k] = c->s.over ? 1 : 0;
        else value[k] = ((c->s.mode == M_STEP || c->s.mode == M_TERMINATED) ? c->s.p[vi->index] : p[vi->index]) != 0.0;
    }
    return BE_OK;
}

int be_set_real(void* b, const unsigned vr[], size_t n, const double value[])
{
    Ipmc* c = (Ipmc*)b;
    for (size_t k = 0; k < n; ++k) {
        const VarInfo* vi = &VARS[vr[k]];
        if (vi->kind == K_INPUT_V) {
            c->s.V = value[k];
            c->dirty = c->me; /* Model Exchange: the outputs follow the input at once */
        } else if (vi->kind == K_PARAM) {
            c->s.pset[vi->index] = value[k];
            c->s.pset_flag[vi->index] = 1;
        }
    }
    return BE_OK;
}

int be_set_integer(void* b, const unsigned vr[], size_t n, const int value[])
{
    Ipmc* c = (Ipmc*)b;
    for (size_t k = 0; k < n; ++k) {
        if (VARS[vr[k]].kind == K_SPECIMEN) c->s.specimen = value[k];
        else if (VARS[vr[k]].kind == K_VARIANT) c->s.variant = value[k];
    }
    return BE_OK;
}

int be_set_boolean(void* b, const unsigned vr[], size_t n, const int value[])
{
    Ipmc* c = (Ipmc*)b;
    for (size_t k = 0; k < n; ++k) {
        c->s.pset[VARS[vr[k]].index] = value[k] ? 1.0 : 0.0;
        c->s.pset_flag[VARS[vr[k]].index] = 1;
    }
    return BE_OK;
}

/* ---------------- FMU states ---------------- */


static int bounded(const double* x, int n)
{
    for (int k = 0; k < n; ++k)
        if (!(fabs(x[k]) <= STATE_BOUND)) return 0;
    return 1;
}

static int state_valid(const State* s)
{
    if (s->magic != MAGIC_STATE) return 0;
    if (s->mode < M_INSTANTIATED || s->mode > M_TERMINATED) return 0;
    if (s->specimen < 1 || s->specimen > N_SPECIMENS || s->variant < 0 || s->variant >= N_VARIANTS) return 0;
    if (!all_finite(s->p, N_PARAMS) || !all_finite(s->x, N_X) || !isfinite(s->yqs)) return 0;
    if (!all_finite(s->vx, MAX_VARIANT_STATES) || !isfinite(s->vy) || !isfinite(s->V) || !isfinite(s->V_applied))
        return 0;
    if (!isfinite(s->t) || !isfinite(s->t_start)) return 0;
    for (int k = 0; k < N_PARAMS; ++k)
        if (s->pset_flag[k] > 1 || (s->pset_flag[k] && isnan(s->pset[k]))) return 0;
    if (s->mode == M_STEP || s->mode == M_TERMINATED) { /* initialised: its parameters passed check_params */
        for (int k = 0; k < N_PARAMS; ++k)
            if (P_CHECKED[k] && !param_in_range(k, s->p[k])) return 0;
        if (!bounded(s->x, N_X) || !bounded(s->vx, MAX_VARIANT_STATES) || !(fabs(s->yqs) <= STATE_BOUND) ||
            !(fabs(s->vy) <= STATE_BOUND))
            return 0;
    }
    return 1;
}


int be_is_state(const void* state) { return state != NULL && ((const State*)state)->magic == MAGIC_STATE; }

int be_get_state(void* b, void** state)
{
    Ipmc* c = (Ipmc*)b;
    State* s = (State*)*state;
    if (s == NULL && (s = (State*)malloc(sizeof(State))) == NULL) {
        front_log(c->front, BE_ERROR, NULL, "fmi2GetFMUstate: out of memory");
        return BE_ERROR;
    }
    *s = c->s;
    *state = s;
    return BE_OK;
}

static void apply_state(Ipmc* c, const State* s)
{
    c->s = *s;
    c->s.t_free = 1; /* a restored state may continue from any communication point */
    c->coeff_valid = 0;
    if (c->s.mode == M_STEP || c->s.mode == M_TERMINATED) {
        call(c, ipmcn_fixed, c->s.p, 0, 0, 0, 0, 0, c->fixed, 0);
        load_variant(c);
        refresh(c);
    }
}

int be_set_state(void* b, const void* state, int* mode, double* time)
{
    Ipmc* c = (Ipmc*)b;
    const State* s = (const State*)state;
    if (!state_valid(s)) {
        front_log(c->front, BE_ERROR, NULL, "fmi2SetFMUstate: not a valid state of this FMU; the instance is "
                  "unchanged");
        return BE_ERROR;
    }
    if (s->mode == M_STEP || s->mode == M_TERMINATED) {
        double out[N_OUTPUTS];
        call(c, ipmcn_outputs, s->x, &s->V_applied, s->p, 0, 0, 0, out, 0);
        if (!all_finite(out, N_OUTPUTS)) {
            front_log(c->front, BE_ERROR, NULL, "fmi2SetFMUstate: the state's outputs are not finite (its states lie "
                      "outside the model's range); the instance is unchanged");
            return BE_ERROR;
        }
    }
    apply_state(c, s);
    c->dirty = 1;
    *mode = 1 << c->s.mode;
    *time = c->s.mode == M_STEP || c->s.mode == M_TERMINATED ? c->s.t : NAN;
    return BE_OK;
}

void be_free_state(void* b, void* state)
{
    (void)b;
    *(volatile uint32_t*)state = 0; /* volatile: not a dead store before free() */
    free(state);
}

/* serialised layout: "IPMCNST" + version byte, u32 payload size, State bytes, u64 FNV-1a of all before */
#define SER_MAGIC "IPMCNST"
#define SER_VERSION 1
#define SER_HEADER 12
#define SER_SIZE (SER_HEADER + sizeof(State) + 8)

static uint64_t fnv1a(const unsigned char* b, size_t n)
{
    uint64_t h = 1469598103934665603ull;
    for (size_t k = 0; k < n; ++k) { h ^= b[k]; h *= 1099511628211ull; }
    return h;
}


int be_state_size(void* b, const void* state, size_t* size)
{
    (void)b; (void)state;
    *size = SER_SIZE;
    return BE_OK;
}

int be_serialize(void* b, const void* state, char bytes[], size_t size)
{
    Ipmc* c = (Ipmc*)b;
    if (size < SER_SIZE) {
        front_log(c->front, BE_ERROR, NULL, "fmi2SerializeFMUstate: buffer of %zu bytes, %zu needed", size,
                  (size_t)SER_SIZE);
        return BE_ERROR;
    }
    unsigned char* out = (unsigned char*)bytes;
    uint32_t payload = (uint32_t)sizeof(State);
    memcpy(out, SER_MAGIC, 7);
    out[7] = SER_VERSION;
    memcpy(out + 8, &payload, 4);
    memcpy(out + SER_HEADER, state, sizeof(State));
    uint64_t h = fnv1a(out, SER_HEADER + sizeof(State));
    memcpy(out + SER_HEADER + sizeof(State), &h, 8);
    return BE_OK;
}

int be_deserialize(void* b, const char bytes[], size_t size, void** state)
{
    Ipmc* c = (Ipmc*)b;
    const unsigned char* in = (const unsigned char*)bytes;
    if (size != SER_SIZE) {
        front_log(c->front, BE_ERROR, NULL, "fmi2DeSerializeFMUstate: %zu bytes, a serialised state of this FMU has "
                  "%zu", size, (size_t)SER_SIZE);
        return BE_ERROR;
    }
    uint32_t payload;
    memcpy(&payload, in + 8, 4);
    if (memcmp(in, SER_MAGIC, 7) != 0 || in[7] != SER_VERSION || payload != sizeof(State)) {
        front_log(c->front, BE_ERROR, NULL, "fmi2DeSerializeFMUstate: not a serialised state of this FMU version "
                  "(tag or size differ)");
        return BE_ERROR;
    }
    uint64_t h, expect = fnv1a(in, SER_HEADER + sizeof(State));
    memcpy(&h, in + SER_HEADER + sizeof(State), 8);
    if (h != expect) {
        front_log(c->front, BE_ERROR, NULL, "fmi2DeSerializeFMUstate: checksum mismatch (the bytes were altered)");
        return BE_ERROR;
    }
    State tmp;
    memcpy(&tmp, in + SER_HEADER, sizeof(State));
    if (!state_valid(&tmp)) {
        front_log(c->front, BE_ERROR, NULL, "fmi2DeSerializeFMUstate: the state holds invalid values (a mode, "
                  "specimen or variant out of range, a non-finite value, a parameter outside its range or a state "
                  "beyond %g)", STATE_BOUND);
        return BE_ERROR;
    }
    State* s = (State*)*state;
    if (s == NULL && (s = (State*)malloc(sizeof(State))) == NULL) {
        front_log(c->front, BE_ERROR, NULL, "fmi2DeSerializeFMUstate: out of memory");
        return BE_ERROR;
    }
    *s = tmp;
    *state = s;
    return BE_OK;
}
