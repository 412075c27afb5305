/* IPMC_native: the FMI 2.0 co-simulation wrapper of the IPMC plant, with no Python on the target.
 *
 * This file is the FMI wrapper only: instance data, the variable table, get/set, doStep calling
 * the generated sub-step, FMU state copy/serialise, logging and error states.  Every formula is
 * in ipmcn_model.c, generated at build time by casadi from the `models` package
 * (fmu_src/native_codegen.py); the variable table, parameter defaults and limits are in
 * ipmcn_vars.h, generated from IPMC.fmu's own modelDescription.xml and models.parameters.
 *
 * Contract with the host (docs: README "Which FMU?", documentation/index.html):
 * - every failed call returns fmi2Error with a logged message and leaves the instance usable;
 * - a NULL logger is tolerated (messages are then dropped);
 * - calling anything on a freed instance is undefined in FMI; this wrapper detects a second
 *   fmi2FreeInstance and calls on a freed instance while its memory is not reused (a magic tag),
 *   and otherwise cannot.
 */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "ipmcn_model.h"
#include "ipmcn_setup.h"

/* what a variable of the table is; the generated table below refers to these */
enum Kind {
    K_INPUT_V, K_OUTPUT, K_V_APPLIED, K_V_SHUNT, K_PROFILE, K_SLOPE, K_OVERVOLTAGE,
    K_PARAM, K_SPECIMEN, K_VARIANT, K_FMU_ERROR, K_X_PROFILE, K_F_MODE
};
typedef struct { const char* name; char type; int kind; int index; } VarInfo; /* type: 'R', 'I', 'B' */
typedef int (*casadi_fn)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);
typedef int (*casadi_work_fn)(casadi_int*, casadi_int*, casadi_int*, casadi_int*);

#include "ipmcn_vars.h"

#define FRONT_NAME "IPMC_native"
#define FRONT_LAST_TIME(c) ((c)->s.t)
#define MAGIC_LIVE 0x49504d43u  /* "IPMC" */
#define MAGIC_DEAD 0xdeadbeefu
#define MAGIC_STATE 0x53544154u /* "STAT" */
#define N_X 6
#define N_PROF (N_PROFILE + 1)
#define MAX_IN 8
#define MAX_OUT 4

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
    uint32_t magic;
    fmi2CallbackFunctions cb;
    char name[128];
    int log_warnings, log_all, log_errors;
    State s;
    double vparams[MAX_VARIANT_PARAMS];
    double out[N_OUTPUTS], prof[N_PROF], fixed[N_PROFILE + 1];
    int prof_valid;
    double coeff_h, coeff[N_COEFFS];
    int coeff_valid;
    double vmodel_dt, vmodel[MAX_VARIANT_MODEL];
    int vmodel_valid;
    int fmu_error;
    int stop_defined; /* fmi2SetupExperiment's stop time (an experiment setting, not part of the FMU state) */
    double t_stop;
    casadi_int* iw;
    casadi_real* w;
} Instance;

#define FRONT_ON_ENTER(c) ((c)->fmu_error = 0)
#define FRONT_ON_FAIL(c) ((c)->fmu_error = 1) /* the fmu_error output */
#include "fmi2_front.h"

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

static int call(Instance* c, casadi_fn f, const double* a0, const double* a1, const double* a2,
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

/* ---------------- instance life cycle ---------------- */

static void defaults(Instance* c)
{
    memset(&c->s, 0, sizeof c->s);
    c->s.magic = MAGIC_STATE;
    c->s.mode = M_INSTANTIATED;
    c->s.specimen = 1;
    c->s.variant = 0;
    c->prof_valid = c->coeff_valid = c->vmodel_valid = 0;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions* cb, fmi2Boolean visible, fmi2Boolean loggingOn)
{
    (void)visible; (void)location; /* the native FMU needs no resources */
    Instance tmp;
    memset(&tmp, 0, sizeof tmp);
    if (cb) tmp.cb = *cb;
    snprintf(tmp.name, sizeof tmp.name, "%s", name ? name : "IPMC_native");
    tmp.log_warnings = 1;
    if (type != fmi2CoSimulation) {
        logmsg(&tmp, fmi2Error, "logStatusError", "IPMC_native supports co-simulation only (fmuType = %d)", (int)type);
        return NULL;
    }
    if (!guid || strcmp(guid, IPMCN_GUID) != 0) {
        logmsg(&tmp, fmi2Error, "logStatusError", "GUID %s does not match this FMU's %s (a modelDescription.xml of "
               "another build?)", guid ? guid : "(null)", IPMCN_GUID);
        return NULL;
    }
    Instance* c = (Instance*)calloc(1, sizeof(Instance));
    if (!c) {
        logmsg(&tmp, fmi2Error, "logStatusError", "out of memory");
        return NULL;
    }
    *c = tmp;
    c->log_all = loggingOn ? 1 : 0;
    casadi_int sz_iw = 0, sz_w = 0;
    for (int k = 0; WORK_FNS[k]; ++k) {
        casadi_int a, r, iw, w;
        WORK_FNS[k](&a, &r, &iw, &w);
        if (a > MAX_IN || r > MAX_OUT) {
            logmsg(&tmp, fmi2Error, "logStatusError", "generated function %d needs %d arguments", k, (int)a);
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
        logmsg(&tmp, fmi2Error, "logStatusError", "out of memory");
        return NULL;
    }
    defaults(c);
    c->magic = MAGIC_LIVE;
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    Instance* c = live(comp);
    if (!c) return; /* NULL, or freed before: ignored */
    /* volatile: a plain store to memory about to be freed is a dead store the compiler removes (it did, and a
     * second fmi2FreeInstance then passed the check and freed the work arrays twice) */
    *(volatile uint32_t*)&c->magic = MAGIC_DEAD;
    free(c->iw);
    free(c->w);
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDefined, fmi2Real t1)
{
    ENTER("fmi2SetupExperiment");
    (void)tolDefined; (void)tol;
    if (c->s.mode != M_INSTANTIATED) return fail(c, "fmi2SetupExperiment is allowed only after fmi2Instantiate");
    if (!isfinite(t0)) return fail(c, "fmi2SetupExperiment: start time %g s is not finite", t0);
    if (stopDefined && !(t1 >= t0))
        return fail(c, "fmi2SetupExperiment: stop time %g s is before the start time %g s (or not a number)", t1, t0);
    c->s.t_start = t0;
    c->stop_defined = stopDefined ? 1 : 0;
    c->t_stop = t1;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    ENTER("fmi2EnterInitializationMode");
    if (c->s.mode != M_INSTANTIATED) return fail(c, "fmi2EnterInitializationMode called twice or after initialisation");
    c->s.mode = M_INIT;
    return fmi2OK;
}

/* the parameter set in force before initialisation: specimen defaults, build defaults, then the host's */
static void effective_params(const Instance* c, double* p)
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

static fmi2Status check_params(Instance* c, const double* p)
{
    char v[40];
    if (c->s.specimen < 1 || c->s.specimen > N_SPECIMENS)
        return fail(c, "initialisation failed: parameter specimen = %d is outside the allowed range [1, %d]",
                    c->s.specimen, N_SPECIMENS);
    if (c->s.variant < 0 || c->s.variant > N_VARIANTS - 1)
        return fail(c, "initialisation failed: parameter variant = %d is outside the allowed range [0, %d]",
                    c->s.variant, N_VARIANTS - 1);
    for (int k = 0; k < N_PARAMS; ++k) {
        if (!P_CHECKED[k]) continue;
        double x = p[k];
        if (!param_in_range(k, x)) {
            repr(x, v, sizeof v);
            return fail(c, "initialisation failed: parameter %s = %s %s is outside the allowed range %s",
                        PARAM_NAMES[k], v, P_UNIT[k], P_RANGE[k]);
        }
    }
    return fmi2OK;
}

static void limit(Instance* c, double V, double* applied, int* over)
{
    double vmax = c->s.p[P_V_MAX];
    *over = fabs(V) > vmax;
    *applied = *over ? copysign(vmax, V) : V;
    if (*over && !c->s.over) {
        char a[40], b[40], d[40];
        repr(V, a, sizeof a); repr(vmax, b, sizeof b); repr(*applied, d, sizeof d);
        logmsg(c, fmi2Warning, "logStatusWarning", "input V = %s V exceeds V_max = %s V; %s V is applied", a, b, d);
    }
}

static void refresh(Instance* c)
{
    call(c, ipmcn_outputs, c->s.x, &c->s.V_applied, c->s.p, 0, 0, 0, c->out, 0);
    if (c->s.variant) c->out[OUT_Y_TIP] = c->s.vy;
    c->prof_valid = 0;
}

static void load_variant(Instance* c)
{
    int v = c->s.variant, sel = c->s.specimen;
    for (int k = 0; k < MAX_VARIANT_PARAMS; ++k) c->vparams[k] = v ? VARIANT_PARAMS[sel - 1][v][k] : 0.0;
    c->vmodel_valid = 0;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    ENTER("fmi2ExitInitializationMode");
    if (c->s.mode != M_INIT) return fail(c, "fmi2ExitInitializationMode without fmi2EnterInitializationMode");
    double p[N_PARAMS];
    effective_params(c, p);
    if (check_params(c, p) != fmi2OK) return fmi2Error; /* stays in initialisation mode: fix and retry */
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
        return fail(c, "initialisation failed: the parameter set gives non-finite outputs at rest (over- or "
                    "underflow); check for extreme values");
    }
    c->s.t = c->s.t_start;
    c->s.t_free = 0;
    c->s.mode = M_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    ENTER("fmi2Terminate");
    if (c->s.mode != M_STEP) return fail(c, "fmi2Terminate is allowed only after initialisation");
    c->s.mode = M_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    ENTER("fmi2Reset");
    defaults(c);
    c->stop_defined = 0;
    return fmi2OK;
}

/* ---------------- stepping ---------------- */

/* n sub-steps of length h; keep: cache the coefficients (ordinary steps repeat their length, within the last bits
 * with a host's accumulated times: models.stepper.COEFF_REUSE, Decision N6) */
static int run_substeps(Instance* c, double V, long n, double h, int keep, double* x, double* y)
{
    double scratch[N_COEFFS], xn[N_X];
    const double* cf = c->coeff;
    if (!(c->coeff_valid && fabs(c->coeff_h - h) <= COEFF_REUSE * h)) {
        call(c, ipmcn_coeffs, c->s.p, &h, 0, 0, 0, 0, scratch, 0);
        if (!all_finite(scratch, N_COEFFS)) {
            char hs[40];
            repr(h, hs, sizeof hs);
            fail(c, "fmi2DoStep failed: the bending mode (%.3g Hz, zeta = %g) cannot be discretised over %s s; use a "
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
static int advance_plant(Instance* c, double V, double dt, double* x, double* yqs)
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

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    ENTER("fmi2DoStep");
    (void)noSetPrior;
    char ts[40], hs[40];
    if (c->s.mode == M_TERMINATED) return fail(c, "fmi2DoStep called after fmi2Terminate");
    if (c->s.mode != M_STEP) return fail(c, "fmi2DoStep called before the FMU was initialised successfully");
    if (!(h > 0.0) || !isfinite(h)) {
        repr(h, hs, sizeof hs);
        return fail(c, "fmi2DoStep: step size dt = %s s must be finite and > 0", hs);
    }
    if (!isfinite(t)) return fail(c, "fmi2DoStep: communication point t = %g s is not finite", t);
    if (!c->s.t_free && fabs(t - c->s.t) > 1e-9 * fmax(1.0, fabs(c->s.t))) {
        repr(t, ts, sizeof ts); repr(c->s.t, hs, sizeof hs);
        return fail(c, "fmi2DoStep: communication point t = %s s does not continue from the end of the previous "
                    "step, %s s (restore an FMU state to go back in time)", ts, hs);
    }
    if (front_past_stop(t, h, c->stop_defined, c->t_stop)) return fail(c, FRONT_PAST_STOP_MESSAGE, t, h, c->t_stop);
    double V, x[N_X], yqs = c->s.yqs;
    int over;
    limit(c, c->s.V, &V, &over);
    memcpy(x, c->s.x, sizeof x);
    if (!advance_plant(c, V, h, x, &yqs)) return fmi2Error;
    if (!all_finite(x, N_X) || !isfinite(yqs)) {
        repr(h, hs, sizeof hs); repr(V, ts, sizeof ts);
        return fail(c, "fmi2DoStep failed: the state became non-finite stepping %s s at V = %s V; the parameters are "
                    "outside the range the integrator can resolve", hs, ts);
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
            if (!c->vmodel_valid) return fail(c, "fmi2DoStep failed: the tip model %s cannot be discretised over %g s",
                                              VARIANT_NAMES[v], h);
        }
        call(c, VSTEP_FNS[v], c->s.vx, &V, &out[OUT_I], &h, c->vmodel, 0, vx, &vy);
        if (!all_finite(vx, VARIANT_STATES[v]) || !isfinite(vy))
            return fail(c, "fmi2DoStep failed: the tip model %s became non-finite", VARIANT_NAMES[v]);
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
    return fmi2OK;
}

/* ---------------- get / set ---------------- */

static const VarInfo* var(Instance* c, fmi2ValueReference vr, char type, const char* fn)
{
    if (vr >= N_VARS) {
        fail(c, "%s: unknown value reference %u", fn, (unsigned)vr);
        return NULL;
    }
    if (VARS[vr].type != type) {
        fail(c, "%s: value reference %u is %s, not of this type", fn, (unsigned)vr, VARS[vr].name);
        return NULL;
    }
    return &VARS[vr];
}

#define CHECK_ARRAYS(vr, n, v)                                                        \
    if (n > 0 && (!vr || !v)) return fail(c, "%s: NULL array for %zu values", fn_name, n);

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Real value[])
{
    ENTER("fmi2GetReal");
    CHECK_ARRAYS(vr, n, value);
    double p[N_PARAMS];
    const double* pp = c->s.p;
    if (c->s.mode == M_INSTANTIATED || c->s.mode == M_INIT) {
        effective_params(c, p);
        pp = p;
    }
    for (size_t k = 0; k < n; ++k) {
        const VarInfo* vi = var(c, vr[k], 'R', fn_name);
        if (!vi) return fmi2Error;
        switch (vi->kind) {
        case K_INPUT_V: value[k] = c->s.V; break;
        case K_OUTPUT: value[k] = c->out[vi->index]; break;
        case K_V_APPLIED: value[k] = c->s.V_applied; break;
        case K_V_SHUNT: value[k] = c->out[OUT_I] * c->s.p[P_R_SERIES]; break;
        case K_PROFILE:
        case K_SLOPE:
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
        default: return fail(c, "%s: value reference %u cannot be read as Real", fn_name, (unsigned)vr[k]);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Integer value[])
{
    ENTER("fmi2GetInteger");
    CHECK_ARRAYS(vr, n, value);
    for (size_t k = 0; k < n; ++k) {
        const VarInfo* vi = var(c, vr[k], 'I', fn_name);
        if (!vi) return fmi2Error;
        value[k] = vi->kind == K_SPECIMEN ? c->s.specimen : vi->kind == K_VARIANT ? c->s.variant : c->fmu_error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[])
{
    ENTER("fmi2GetBoolean");
    CHECK_ARRAYS(vr, n, value);
    double p[N_PARAMS];
    effective_params(c, p);
    for (size_t k = 0; k < n; ++k) {
        const VarInfo* vi = var(c, vr[k], 'B', fn_name);
        if (!vi) return fmi2Error;
        if (vi->kind == K_OVERVOLTAGE) value[k] = c->s.over ? fmi2True : fmi2False;
        else value[k] = ((c->s.mode == M_STEP || c->s.mode == M_TERMINATED) ? c->s.p[vi->index] : p[vi->index]) != 0.0;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2String value[])
{
    ENTER("fmi2GetString");
    (void)vr; (void)value;
    if (n == 0) return fmi2OK;
    return fail(c, "fmi2GetString: IPMC_native has no String variables (value reference %u)", vr ? (unsigned)vr[0] : 0u);
}

static fmi2Status set_param(Instance* c, const VarInfo* vi, double v, const char* fn)
{
    if (c->s.mode != M_INSTANTIATED && c->s.mode != M_INIT)
        return fail(c, "%s: parameter %s is fixed after initialisation", fn, vi->name);
    if (vi->kind == K_PARAM) {
        c->s.pset[vi->index] = v;
        c->s.pset_flag[vi->index] = 1;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Real value[])
{
    ENTER("fmi2SetReal");
    CHECK_ARRAYS(vr, n, value);
    for (size_t k = 0; k < n; ++k) { /* check all before changing any */
        const VarInfo* vi = var(c, vr[k], 'R', fn_name);
        if (!vi) return fmi2Error;
        if (vi->kind == K_INPUT_V) {
            if (c->s.mode == M_TERMINATED) return fail(c, "fmi2SetReal: V cannot be set after fmi2Terminate");
            if (!isfinite(value[k])) {
                char v[40];
                repr(value[k], v, sizeof v);
                return fail(c, "fmi2SetReal failed: input V = %s V is not finite; a finite voltage in V is required", v);
            }
        } else if (vi->kind == K_PARAM) {
            if (c->s.mode != M_INSTANTIATED && c->s.mode != M_INIT)
                return fail(c, "fmi2SetReal: parameter %s is fixed after initialisation", vi->name);
        } else {
            return fail(c, "fmi2SetReal: %s is not an input or a parameter; it cannot be set", vi->name);
        }
    }
    for (size_t k = 0; k < n; ++k) {
        const VarInfo* vi = &VARS[vr[k]];
        if (vi->kind == K_INPUT_V) c->s.V = value[k];
        else set_param(c, vi, value[k], fn_name);
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[])
{
    ENTER("fmi2SetInteger");
    CHECK_ARRAYS(vr, n, value);
    for (size_t k = 0; k < n; ++k) {
        const VarInfo* vi = var(c, vr[k], 'I', fn_name);
        if (!vi) return fmi2Error;
        if (vi->kind == K_FMU_ERROR) return fail(c, "fmi2SetInteger: fmu_error cannot be set");
        if (c->s.mode != M_INSTANTIATED && c->s.mode != M_INIT)
            return fail(c, "fmi2SetInteger: parameter %s is fixed after initialisation", vi->name);
    }
    for (size_t k = 0; k < n; ++k) {
        if (VARS[vr[k]].kind == K_SPECIMEN) c->s.specimen = value[k];
        else c->s.variant = value[k];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[])
{
    ENTER("fmi2SetBoolean");
    CHECK_ARRAYS(vr, n, value);
    for (size_t k = 0; k < n; ++k) {
        const VarInfo* vi = var(c, vr[k], 'B', fn_name);
        if (!vi) return fmi2Error;
        if (vi->kind != K_PARAM) return fail(c, "fmi2SetBoolean: %s is an output; it cannot be set", vi->name);
        if (c->s.mode != M_INSTANTIATED && c->s.mode != M_INIT)
            return fail(c, "fmi2SetBoolean: parameter %s is fixed after initialisation", vi->name);
    }
    for (size_t k = 0; k < n; ++k) {
        c->s.pset[VARS[vr[k]].index] = value[k] ? 1.0 : 0.0;
        c->s.pset_flag[VARS[vr[k]].index] = 1;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2String value[])
{
    ENTER("fmi2SetString");
    (void)value;
    if (n == 0) return fmi2OK;
    return fail(c, "fmi2SetString: IPMC_native has no String variables (value reference %u)", vr ? (unsigned)vr[0] : 0u);
}

/* ---------------- FMU state ---------------- */

/* |x| of any state of this model in SI units is far below this (charges in C, migration states ~1, the
 * conductance change in V/Ohm, m, m/s): a larger value is not a state of the plant, whatever its checksum */
#define STATE_BOUND 1e30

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

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate* out)
{
    ENTER("fmi2GetFMUstate");
    const char* err = front_copy_state(out, &c->s, sizeof(State), MAGIC_STATE);
    return err ? fail(c, "fmi2GetFMUstate: %s", err) : fmi2OK;
}

static void apply_state(Instance* c, const State* s)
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

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state)
{
    ENTER("fmi2SetFMUstate");
    const State* s = (const State*)state;
    if (!s) return fail(c, "fmi2SetFMUstate: the state is NULL");
    if (!state_valid(s)) return fail(c, "fmi2SetFMUstate: not a valid state of this FMU; the instance is unchanged");
    if (s->mode == M_STEP || s->mode == M_TERMINATED) {
        double out[N_OUTPUTS];
        call(c, ipmcn_outputs, s->x, &s->V_applied, s->p, 0, 0, 0, out, 0);
        if (!all_finite(out, N_OUTPUTS))
            return fail(c, "fmi2SetFMUstate: the state's outputs are not finite (its states lie outside the model's "
                        "range); the instance is unchanged");
    }
    apply_state(c, s);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate* state)
{
    ENTER("fmi2FreeFMUstate");
    const char* err = front_free_state(state, MAGIC_STATE);
    return err ? fail(c, "fmi2FreeFMUstate: %s", err) : fmi2OK;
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

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t* size)
{
    ENTER("fmi2SerializedFMUstateSize");
    if (!size) return fail(c, "fmi2SerializedFMUstateSize: NULL size pointer");
    if (!state || ((State*)state)->magic != MAGIC_STATE) return fail(c, "fmi2SerializedFMUstateSize: not a state of this FMU");
    *size = SER_SIZE;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte bytes[], size_t size)
{
    ENTER("fmi2SerializeFMUstate");
    if (!state || ((State*)state)->magic != MAGIC_STATE) return fail(c, "fmi2SerializeFMUstate: not a state of this FMU");
    if (!bytes || size < SER_SIZE) return fail(c, "fmi2SerializeFMUstate: buffer of %zu bytes, %zu needed", size, (size_t)SER_SIZE);
    unsigned char* b = (unsigned char*)bytes;
    uint32_t payload = (uint32_t)sizeof(State);
    memcpy(b, SER_MAGIC, 7);
    b[7] = SER_VERSION;
    memcpy(b + 8, &payload, 4);
    memcpy(b + SER_HEADER, state, sizeof(State));
    uint64_t h = fnv1a(b, SER_HEADER + sizeof(State));
    memcpy(b + SER_HEADER + sizeof(State), &h, 8);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte bytes[], size_t size, fmi2FMUstate* out)
{
    ENTER("fmi2DeSerializeFMUstate");
    const unsigned char* b = (const unsigned char*)bytes;
    if (!out) return fail(c, "fmi2DeSerializeFMUstate: NULL pointer for the state");
    if (!b || size != SER_SIZE)
        return fail(c, "fmi2DeSerializeFMUstate: %zu bytes, a serialised state of this FMU has %zu", size, (size_t)SER_SIZE);
    uint32_t payload;
    memcpy(&payload, b + 8, 4);
    if (memcmp(b, SER_MAGIC, 7) != 0 || b[7] != SER_VERSION || payload != sizeof(State))
        return fail(c, "fmi2DeSerializeFMUstate: not a serialised state of this FMU version (tag or size differ)");
    uint64_t h, expect = fnv1a(b, SER_HEADER + sizeof(State));
    memcpy(&h, b + SER_HEADER + sizeof(State), 8);
    if (h != expect) return fail(c, "fmi2DeSerializeFMUstate: checksum mismatch (the bytes were altered)");
    State tmp;
    memcpy(&tmp, b + SER_HEADER, sizeof(State));
    if (!state_valid(&tmp))
        return fail(c, "fmi2DeSerializeFMUstate: the state holds invalid values (a mode, specimen or variant out of "
                    "range, a non-finite value, a parameter outside its range or a state beyond %g)", STATE_BOUND);
    State* s = (State*)malloc(sizeof(State));
    if (!s) return fail(c, "fmi2DeSerializeFMUstate: out of memory");
    *s = tmp;
    *out = s;
    return fmi2OK;
}

/* the calls not supported in co-simulation of this FMU: fmi2_front.h */

