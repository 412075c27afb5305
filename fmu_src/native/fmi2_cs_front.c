/* The FMI 2.0 co-simulation front of IPMC_MPC.fmu, VoltageDriver_native.fmu and LaserSensor_native.fmu.
 *
 * One table-driven front (fmi2_cs_vars.h, written from the FMU's variable list by fmu_src/native_fmu.py) with a
 * back end per FMU (fmi2_cs_backend.h).  Every argument is checked here before a back end sees it: the call
 * sequence, value references, types and causalities, NaN and infinity, every parameter against its range at the
 * end of initialisation.  Every failed call returns fmi2Error with a logged message and leaves the instance
 * usable; a refused set changes nothing.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi2_cs_backend.h"
#include "fmi2_cs_vars.h"

#define FRONT_LAST_TIME(c) ((c)->s->t)
#define MAGIC_LIVE 0x43534654u /* "CSFT" */
#define MAGIC_DEAD 0xdeadbeefu
#define MAGIC_STATE 0x43535354u

typedef enum { M_INSTANTIATED, M_INIT, M_STEP, M_TERMINATED } Mode;

typedef struct {
    uint32_t magic;
    int32_t mode, t_free;
    double v[N_VARS]; /* every variable by value reference */
    double t_start, t;
    double backend[]; /* the back end's bytes (backend_size()), double-aligned */
} State;

typedef struct {
    uint32_t magic;
    fmi2CallbackFunctions cb;
    char name[128];
    int log_warnings, log_all;
    int stop_defined; /* fmi2SetupExperiment's stop time (an experiment setting, not part of the FMU state) */
    double t_stop;
    State* s;
} Instance;

static size_t state_size(void) { return sizeof(State) + backend_size(); }

#define FRONT_ON_ENTER(c) ((void)(c))
#define FRONT_ON_FAIL(c) ((void)(c))
#include "fmi2_front.h"

static void defaults(State* s)
{
    memset(s, 0, state_size());
    s->magic = MAGIC_STATE;
    s->mode = M_INSTANTIATED;
    memcpy(s->v, VAR_START, sizeof s->v);
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions* cb, fmi2Boolean visible, fmi2Boolean loggingOn)
{
    (void)location; (void)visible;
    Instance tmp;
    memset(&tmp, 0, sizeof tmp);
    if (cb) tmp.cb = *cb;
    snprintf(tmp.name, sizeof tmp.name, "%s", name ? name : FRONT_NAME);
    tmp.log_warnings = 1;
    if (type != fmi2CoSimulation) {
        logmsg(&tmp, fmi2Error, "logStatusError", "%s supports co-simulation only (fmuType = %d)", FRONT_NAME,
               (int)type);
        return NULL;
    }
    if (!guid || strcmp(guid, FRONT_GUID) != 0) {
        logmsg(&tmp, fmi2Error, "logStatusError", "GUID %s does not match this FMU's %s", guid ? guid : "(null)",
               FRONT_GUID);
        return NULL;
    }
    const char* why = backend_check();
    if (why) {
        logmsg(&tmp, fmi2Error, "logStatusError", "%s", why);
        return NULL;
    }
    Instance* c = (Instance*)calloc(1, sizeof(Instance));
    State* s = (State*)calloc(1, state_size());
    if (!c || !s) {
        free(c); free(s);
        logmsg(&tmp, fmi2Error, "logStatusError", "out of memory");
        return NULL;
    }
    *c = tmp;
    c->log_all = loggingOn ? 1 : 0;
    c->s = s;
    defaults(s);
    c->magic = MAGIC_LIVE;
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    Instance* c = live(comp);
    if (!c) return;
    *(volatile uint32_t*)&c->magic = MAGIC_DEAD; /* volatile: not a dead store before free() */
    free(c->s);
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDefined, fmi2Real t1)
{
    ENTER("fmi2SetupExperiment");
    (void)tolDefined; (void)tol;
    if (c->s->mode != M_INSTANTIATED) return fail(c, "fmi2SetupExperiment is allowed only after fmi2Instantiate");
    if (!isfinite(t0)) return fail(c, "fmi2SetupExperiment: start time %g s is not finite", t0);
    if (stopDefined && !(t1 >= t0))
        return fail(c, "fmi2SetupExperiment: stop time %g s is before the start time %g s (or not a number)", t1, t0);
    c->s->t_start = t0;
    c->stop_defined = stopDefined ? 1 : 0;
    c->t_stop = t1;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    ENTER("fmi2EnterInitializationMode");
    if (c->s->mode != M_INSTANTIATED) return fail(c, "fmi2EnterInitializationMode called twice or after initialisation");
    c->s->mode = M_INIT;
    return fmi2OK;
}

/* every parameter against its range (fmi2_cs_vars.h): 1, or 0 after logging the first one outside */
static int check_parameters(Instance* c)
{
    for (int vr = 0; vr < N_VARS; ++vr) {
        double x = c->s->v[vr];
        if (VAR_CAUSALITY[vr] != 'p' || VAR_TYPES[vr] == 'B') continue;
        int below = VAR_LO_OPEN[vr] ? !(x > VAR_LO[vr]) : !(x >= VAR_LO[vr]);
        if (below || !(x <= VAR_HI[vr]) || !isfinite(x)) {
            char hi[32];
            if (isinf(VAR_HI[vr])) snprintf(hi, sizeof hi, "inf)"); else snprintf(hi, sizeof hi, "%g]", VAR_HI[vr]);
            fail(c, "initialisation failed: parameter %s = %g%s%s is outside the allowed range %c%g, %s", VAR_NAMES[vr],
                 x, VAR_UNITS[vr][0] ? " " : "", VAR_UNITS[vr], VAR_LO_OPEN[vr] ? '(' : '[', VAR_LO[vr], hi);
            return 0;
        }
    }
    return 1;
}

static fmi2Status backend_result(Instance* c, int rc, const char* msg)
{
    if (rc == BACKEND_ERROR) return fail(c, "%s", msg);
    if (rc == BACKEND_WARNING) logmsg(c, fmi2Warning, "logStatusWarning", "%s", msg);
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    ENTER("fmi2ExitInitializationMode");
    State* s = c->s;
    if (s->mode != M_INIT) return fail(c, "fmi2ExitInitializationMode without fmi2EnterInitializationMode");
    if (!check_parameters(c)) return fmi2Error;
    char msg[512] = "";
    int rc = backend_init(s->backend, s->v, s->t_start, msg, sizeof msg);
    if (rc == BACKEND_ERROR) return fail(c, "initialisation failed: %s", msg);
    s->t = s->t_start;
    s->mode = M_STEP;
    return backend_result(c, rc, msg);
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    ENTER("fmi2Terminate");
    if (c->s->mode != M_STEP) return fail(c, "fmi2Terminate is allowed only after initialisation");
    c->s->mode = M_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    ENTER("fmi2Reset");
    defaults(c->s);
    c->stop_defined = 0;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    ENTER("fmi2DoStep");
    (void)noSetPrior;
    State* s = c->s;
    if (s->mode == M_TERMINATED) return fail(c, "fmi2DoStep called after fmi2Terminate");
    if (s->mode != M_STEP) return fail(c, "fmi2DoStep called before the FMU was initialised successfully");
    if (!(h > 0.0) || !isfinite(h)) return fail(c, "fmi2DoStep: step size %g s must be finite and > 0", h);
    if (!isfinite(t)) return fail(c, "fmi2DoStep: communication point t = %g s is not finite", t);
    if (!s->t_free && fabs(t - s->t) > 1e-9 * fmax(1.0, fabs(s->t)))
        return fail(c, "fmi2DoStep: communication point t = %.17g s does not continue from the end of the previous "
                    "step, %.17g s", t, s->t);
    if (front_past_stop(t, h, c->stop_defined, c->t_stop)) return fail(c, FRONT_PAST_STOP_MESSAGE, t, h, c->t_stop);
    char msg[512] = "";
    int rc = backend_step(s->backend, s->v, t, h, msg, sizeof msg);
    if (rc == BACKEND_ERROR) return fail(c, "fmi2DoStep at t = %g s: %s", t, msg);
    s->t = t + h;
    s->t_free = 0;
    return backend_result(c, rc, msg);
}

/* ---------------- get / set ---------------- */

static int check_vr(Instance* c, const fmi2ValueReference* vr, size_t n, const void* v, char type, const char* fn)
{
    if (n > 0 && (!vr || !v)) { fail(c, "%s: NULL array for %zu values", fn, n); return 0; }
    for (size_t k = 0; k < n; ++k) {
        if (vr[k] >= N_VARS) { fail(c, "%s: unknown value reference %u", fn, (unsigned)vr[k]); return 0; }
        if (VAR_TYPES[vr[k]] != type) {
            fail(c, "%s: value reference %u is %s, not of this type", fn, (unsigned)vr[k], VAR_NAMES[vr[k]]);
            return 0;
        }
    }
    return 1;
}

static fmi2Status settable(Instance* c, fmi2ValueReference vr, const char* fn)
{
    char cause = VAR_CAUSALITY[vr];
    if (cause == 'i') {
        if (c->s->mode == M_TERMINATED) return fail(c, "%s: %s cannot be set after fmi2Terminate", fn, VAR_NAMES[vr]);
        return fmi2OK;
    }
    if (cause == 'p') {
        if (c->s->mode != M_INSTANTIATED && c->s->mode != M_INIT)
            return fail(c, "%s: parameter %s is fixed after initialisation", fn, VAR_NAMES[vr]);
        return fmi2OK;
    }
    return fail(c, "%s: %s is not an input or a parameter; it cannot be set", fn, VAR_NAMES[vr]);
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Real value[])
{
    ENTER("fmi2GetReal");
    if (!check_vr(c, vr, n, value, 'R', fn_name)) return fmi2Error;
    for (size_t k = 0; k < n; ++k) value[k] = c->s->v[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Integer value[])
{
    ENTER("fmi2GetInteger");
    if (!check_vr(c, vr, n, value, 'I', fn_name)) return fmi2Error;
    for (size_t k = 0; k < n; ++k) value[k] = (fmi2Integer)c->s->v[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[])
{
    ENTER("fmi2GetBoolean");
    if (!check_vr(c, vr, n, value, 'B', fn_name)) return fmi2Error;
    for (size_t k = 0; k < n; ++k) value[k] = c->s->v[vr[k]] != 0.0 ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Real value[])
{
    ENTER("fmi2SetReal");
    if (!check_vr(c, vr, n, value, 'R', fn_name)) return fmi2Error;
    for (size_t k = 0; k < n; ++k) { /* all checked before any is changed */
        if (settable(c, vr[k], fn_name) != fmi2OK) return fmi2Error;
        if (!isfinite(value[k]))
            return fail(c, "fmi2SetReal: %s = %g is not finite", VAR_NAMES[vr[k]], value[k]);
    }
    for (size_t k = 0; k < n; ++k) c->s->v[vr[k]] = value[k];
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[])
{
    ENTER("fmi2SetInteger");
    if (!check_vr(c, vr, n, value, 'I', fn_name)) return fmi2Error;
    for (size_t k = 0; k < n; ++k)
        if (settable(c, vr[k], fn_name) != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < n; ++k) c->s->v[vr[k]] = (double)value[k];
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[])
{
    ENTER("fmi2SetBoolean");
    if (!check_vr(c, vr, n, value, 'B', fn_name)) return fmi2Error;
    for (size_t k = 0; k < n; ++k)
        if (settable(c, vr[k], fn_name) != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < n; ++k) c->s->v[vr[k]] = value[k] ? 1.0 : 0.0;
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2String value[])
{
    ENTER("fmi2GetString");
    if (!check_vr(c, vr, n, value, 'S', fn_name)) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2String value[])
{
    ENTER("fmi2SetString");
    if (!check_vr(c, vr, n, value, 'S', fn_name)) return fmi2Error;
    return fmi2OK;
}

/* ---------------- FMU state (plain bytes: the back end's state has no pointers) ---------------- */

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate* out)
{
    ENTER("fmi2GetFMUstate");
    const char* err = front_copy_state(out, c->s, state_size(), MAGIC_STATE);
    return err ? fail(c, "fmi2GetFMUstate: %s", err) : fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state)
{
    ENTER("fmi2SetFMUstate");
    const State* s = (const State*)state;
    if (!s || s->magic != MAGIC_STATE) return fail(c, "fmi2SetFMUstate: not a state of this FMU; nothing changed");
    memcpy(c->s, s, state_size());
    c->s->t_free = 1; /* a restored state may continue from any communication point */
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate* state)
{
    ENTER("fmi2FreeFMUstate");
    const char* err = front_free_state(state, MAGIC_STATE);
    return err ? fail(c, "fmi2FreeFMUstate: %s", err) : fmi2OK;
}

#define UNSUPPORTED(fname, why) return fail(c, "%s: %s", fname, why)

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t* size)
{
    ENTER("fmi2SerializedFMUstateSize");
    (void)state; (void)size;
    UNSUPPORTED(fn_name, "not supported (canSerializeFMUstate = false)");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte bytes[], size_t size)
{
    ENTER("fmi2SerializeFMUstate");
    (void)state; (void)bytes; (void)size;
    UNSUPPORTED(fn_name, "not supported (canSerializeFMUstate = false)");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte bytes[], size_t size, fmi2FMUstate* out)
{
    ENTER("fmi2DeSerializeFMUstate");
    (void)bytes; (void)size; (void)out;
    UNSUPPORTED(fn_name, "not supported (canSerializeFMUstate = false)");
}
