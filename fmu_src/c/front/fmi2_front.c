/* The one FMI 2.0 co-simulation front of this project's FMUs, organised as modelica/Reference-FMUs'
 * fmi2Functions.c: each call names the modes it is allowed in (a mask), one entry macro checks the instance and
 * the mode, and every argument a host passes is checked here, before the back end (fmi2_backend.h) sees it.
 *
 * The variable table (fmi2_vars.h) is generated from the FMU's model description by fmu_src/build/front_tables.py.
 * Every failed call returns fmi2Error with a logged message and leaves the instance as it was and usable.
 *
 * Compile-time options:
 *   FMI2_FUNCTION_PREFIX  rename every fmi2* function (fmi2_prefix.h): two FMUs' sources in one program
 */
#define _GNU_SOURCE
#include <dirent.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_prefix.h"
#include "fmi2_backend.h"
#include "fmi2_vars.h"

#define MAGIC_LIVE 0x46524e54u /* "FRNT" */
#define MAGIC_DEAD 0xdeadbeefu
#define ANY_MODE (MODE_INSTANTIATED | MODE_INIT | MODE_STEP | MODE_TERMINATED | MODE_EVENT | MODE_CONT)
#define RUNNING (MODE_STEP | MODE_EVENT | MODE_CONT) /* after initialisation, before fmi2Terminate */

struct Front {
    uint32_t magic; /* MAGIC_LIVE while the instance exists: a second fmi2FreeInstance is detected while the
                       memory is not reused (calls on a freed instance are undefined in FMI) */
    fmi2CallbackFunctions cb;
    char name[512];
    int log_warnings, log_all; /* errors are always logged */
    int mode;                  /* MODE_* */
    double t_start, t;         /* t: the next communication point fmi2DoStep expects */
    int t_free;                /* after a restored FMU state, any communication point is accepted */
    int stop_defined;          /* fmi2SetupExperiment's stop time: an experiment setting, not part of a state */
    double t_stop;
    int me;            /* instantiated for Model Exchange (FRONT_MODEL_EXCHANGE): modes MODE_EVENT, MODE_CONT */
    double t_event;    /* Model Exchange: the time of the last event; fmi2SetTime may not go before it */
    void* be;
};

int front_mode(const Front* f) { return f->mode; }
double front_time(const Front* f)
{
    return f->mode & (RUNNING | MODE_TERMINATED) ? f->t : f->t_start;
}

/* The host's logger with the formatted text.  The logger is printf-like, but many hosts print the format as it
 * is: the text goes as the format with every '%' doubled, so that both kinds of host show it right. */
static void emit(const fmi2CallbackFunctions* cb, const char* name, int status, const char* category,
                 const char* text)
{
    char esc[8192];
    size_t j = 0;
    if (cb == NULL || cb->logger == NULL) return;
    for (const char* p = text; *p && j + 2 < sizeof esc; ++p) {
        if (*p == '%') esc[j++] = '%';
        esc[j++] = *p;
    }
    esc[j] = 0;
    cb->logger(cb->componentEnvironment, name, (fmi2Status)status, category, esc);
}

void front_vlog(Front* f, int status, const char* category, const char* fmt, va_list ap)
{
    if (f == NULL) return;
    if (status < fmi2Error && !f->log_all && !(status == fmi2Warning && f->log_warnings)) return;
    char buf[4096];
    vsnprintf(buf, sizeof buf, fmt, ap);
    if (category == NULL) category = status >= fmi2Error ? "logStatusError" : status == fmi2Warning ?
                                                            "logStatusWarning" : "logAll";
    emit(&f->cb, f->name, status, category, buf);
}

void front_log(Front* f, int status, const char* category, const char* fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    front_vlog(f, status, category, fmt, ap);
    va_end(ap);
}

/* log an error and return fmi2Error */
static fmi2Status fail(Front* f, const char* fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    front_vlog(f, fmi2Error, "logStatusError", fmt, ap);
    va_end(ap);
    return fmi2Error;
}

/* a back end's status as the host's: a discarded step is an error (these FMUs cannot discard) */
static fmi2Status status_of(int be_status) { return be_status == BE_OK ? fmi2OK : be_status == BE_WARNING ?
                                                    fmi2Warning : fmi2Error; }

static Front* live(fmi2Component comp)
{
    Front* f = (Front*)comp;
    return (f && f->magic == MAGIC_LIVE) ? f : NULL;
}

/* The first lines of every call on an instance: `f` and `fn_name`; a call outside its allowed modes is fmi2Error
 * with `rule`, the reason. */
#define BEGIN(name, mask, rule)                                                  \
    Front* f = live(comp);                                                       \
    if (f == NULL) return fmi2Error; /* NULL or freed instance: no logger */      \
    const char* fn_name = name;                                                  \
    if (!(f->mode & (mask))) return fail(f, "%s %s", fn_name, rule);

#ifndef FMI2_FUNCTION_PREFIX
#pragma GCC visibility push(default) /* the library's only exports (built with -fvisibility=hidden) */
#endif

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

/* ---------------- instantiation ---------------- */

/* the instance name as a copy of valid UTF-8 ("" for NULL, invalid bytes as '?'): it reaches Python and logs */
static void clean_name(const char* name, char* out, size_t size)
{
    size_t n = 0;
    const unsigned char* b = (const unsigned char*)(name ? name : "");
    while (*b && n + 1 < size) {
        int len = *b < 0x80 ? 1 : (*b >> 5) == 0x6 ? 2 : (*b >> 4) == 0xe ? 3 : (*b >> 3) == 0x1e ? 4 : 0;
        int ok = len > 0 && n + (size_t)len < size;
        for (int k = 1; ok && k < len; ++k) ok = (b[k] & 0xc0) == 0x80;
        if (ok && len == 2 && *b < 0xc2) ok = 0; /* overlong */
        if (!ok) { out[n++] = '?'; b++; continue; }
        for (int k = 0; k < len; ++k) out[n++] = (char)b[k];
        b += len;
    }
    out[n] = 0;
}

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* resourceLocation (file:///path, file://localhost/path or file:/path, percent-encoded as RFC 3986 asks)
 * -> the folder's path as UTF-8 bytes; 0 with a message in `why` if it is not a usable local folder. */
static int resource_folder(const char* uri, char* path, size_t size, char* why, size_t why_size)
{
    if (uri == NULL || uri[0] == '\0') {
        snprintf(why, why_size, "fmi2Instantiate: resourceLocation is empty; the FMU needs its resources/ folder");
        return 0;
    }
    const char* p = NULL;
    if (strncmp(uri, "file://localhost/", 17) == 0) p = uri + 16;
    else if (strncmp(uri, "file:///", 8) == 0) p = uri + 7;
    else if (strncmp(uri, "file:/", 6) == 0 && uri[6] != '/') p = uri + 5;
    if (p == NULL) {
        snprintf(why, why_size, "fmi2Instantiate: resourceLocation '%.900s' is not a local file: URI", uri);
        return 0;
    }
    size_t j = 0;
    for (size_t i = 0; p[i] != '\0'; ++i) {
        char c = p[i];
        if (c == '%' && hex_value(p[i + 1]) >= 0 && hex_value(p[i + 2]) >= 0) {
            c = (char)(hex_value(p[i + 1]) * 16 + hex_value(p[i + 2]));
            i += 2;
        }
        if (j + 1 >= size || c == '\0') {
            snprintf(why, why_size, "fmi2Instantiate: resourceLocation '%.900s' is too long or malformed", uri);
            return 0;
        }
        path[j++] = c;
    }
    path[j] = '\0';
    while (j > 1 && path[j - 1] == '/') path[--j] = '\0';
    DIR* dir = opendir(path); /* not stat(): its symbol is GLIBC_2.33 */
    if (dir != NULL) closedir(dir);
    if (dir == NULL) {
        snprintf(why, why_size, "fmi2Instantiate: the resources folder '%.900s' (from resourceLocation '%.900s') "
                 "does not exist; extract the whole FMU", path, uri);
        return 0;
    }
    return 1;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions* cb, fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Front tmp;
    memset(&tmp, 0, sizeof tmp);
    if (cb) tmp.cb = *cb;
    clean_name(name, tmp.name, sizeof tmp.name);
    tmp.log_warnings = 1; /* errors and warnings until the host says otherwise */
    tmp.log_all = loggingOn ? 1 : 0;
    tmp.mode = MODE_INSTANTIATED;
#ifdef FRONT_MODEL_EXCHANGE
    if (type != fmi2CoSimulation && type != fmi2ModelExchange) {
        fail(&tmp, "fmi2Instantiate: fmuType = %d is neither fmi2ModelExchange (0) nor fmi2CoSimulation (1)",
             (int)type);
        return NULL;
    }
    tmp.me = type == fmi2ModelExchange;
#else
    if (type != fmi2CoSimulation) {
        fail(&tmp, "fmi2Instantiate: %s supports co-simulation only (fmuType = %d)", FRONT_NAME, (int)type);
        return NULL;
    }
#endif
    if (!guid || strcmp(guid, FRONT_GUID) != 0) {
        fail(&tmp, "fmi2Instantiate: GUID %.200s does not match this FMU's %s (a modelDescription.xml of another "
             "build?)", guid ? guid : "(null)", FRONT_GUID);
        return NULL;
    }
    char folder[4096], why[2048];
    if (FRONT_RESOURCES && !resource_folder(location, folder, sizeof folder, why, sizeof why)) {
        fail(&tmp, "%s", why);
        return NULL;
    }
    Front* f = (Front*)calloc(1, sizeof *f);
    if (f == NULL) {
        fail(&tmp, "fmi2Instantiate: out of memory");
        return NULL;
    }
    *f = tmp;
    f->be = be_new(f, FRONT_RESOURCES ? folder : NULL, f->name, visible ? 1 : 0);
    if (f->be == NULL) {
        free(f);
        return NULL;
    }
#ifdef FRONT_MODEL_EXCHANGE
    if (f->me) be_me_instantiated(f->be);
#endif
    f->magic = MAGIC_LIVE;
    return f;
}

void fmi2FreeInstance(fmi2Component comp)
{
    Front* f = live(comp);
    if (f == NULL) return; /* NULL, or freed before */
    *(volatile uint32_t*)&f->magic = MAGIC_DEAD; /* volatile: not a dead store before free() */
    be_free(f->be);
    free(f);
}

/* errors are always logged; logStatusWarning adds warnings, logAll everything (the standard categories) */
fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean on, size_t n, const fmi2String cats[])
{
    BEGIN("fmi2SetDebugLogging", ANY_MODE, "");
    if (!on) { f->log_warnings = f->log_all = 0; return fmi2OK; }
    if (n == 0) { f->log_warnings = f->log_all = 1; return fmi2OK; }
    if (!cats) return fail(f, "fmi2SetDebugLogging: %zu categories but a NULL list", n);
    int warn = 0, all = 0;
    for (size_t k = 0; k < n; ++k) {
        if (!cats[k]) return fail(f, "fmi2SetDebugLogging: category %zu is NULL", k);
        if (!strcmp(cats[k], "logStatusWarning")) warn = 1;
        else if (!strcmp(cats[k], "logAll")) warn = all = 1;
        else if (strcmp(cats[k], "logStatusError") && strcmp(cats[k], "logStatusFatal") &&
                 strcmp(cats[k], "logStatusDiscard") && strcmp(cats[k], "logStatusPending"))
            return fail(f, "fmi2SetDebugLogging: unknown log category '%.200s'", cats[k]);
    }
    f->log_warnings = warn;
    f->log_all = all;
    return fmi2OK;
}

/* ---------------- the call sequence ---------------- */

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDefined, fmi2Real t1)
{
    BEGIN("fmi2SetupExperiment", MODE_INSTANTIATED, "is allowed only after fmi2Instantiate or fmi2Reset");
    if (!isfinite(t0)) return fail(f, "fmi2SetupExperiment: start time %g s is not finite", t0);
    if (stopDefined && !(t1 >= t0))
        return fail(f, "fmi2SetupExperiment: stop time %g s is before the start time %g s (or not a number)", t1, t0);
    int st = be_setup(f->be, tolDefined ? 1 : 0, tol, t0, stopDefined ? 1 : 0, t1);
    if (st >= BE_DISCARD) return fmi2Error;
    f->t_start = t0;
    f->stop_defined = stopDefined ? 1 : 0;
    f->t_stop = t1;
    return status_of(st);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    BEGIN("fmi2EnterInitializationMode", MODE_INSTANTIATED, "called twice or after initialisation");
    int st = be_enter_init(f->be);
    if (st < BE_DISCARD) f->mode = MODE_INIT;
    return status_of(st);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    BEGIN("fmi2ExitInitializationMode", MODE_INIT, "without fmi2EnterInitializationMode, or twice");
    int st = be_exit_init(f->be, f->t_start);
    if (st < BE_DISCARD) { /* a failed initialisation stays in initialisation mode: fix the parameters, retry */
        f->mode = f->me ? MODE_EVENT : MODE_STEP; /* Model Exchange starts in event mode */
        f->t = f->t_event = f->t_start;
        f->t_free = 0;
    }
    return status_of(st);
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    BEGIN("fmi2Terminate", RUNNING, "is allowed only after initialisation");
    int st = be_terminate(f->be);
    if (st < BE_DISCARD) f->mode = MODE_TERMINATED;
    return status_of(st);
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    BEGIN("fmi2Reset", ANY_MODE, "");
    int st = be_reset(f->be);
    if (st < BE_DISCARD) {
        f->mode = MODE_INSTANTIATED;
        f->t_start = f->t = 0.0;
        f->t_free = 0;
        f->stop_defined = 0;
    }
    return status_of(st);
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    BEGIN("fmi2DoStep", ANY_MODE, "");
    (void)noSetPrior;
    if (f->me) return fail(f, "fmi2DoStep: the instance was made for Model Exchange (fmuType = fmi2ModelExchange); "
                           "the host integrates it");
    if (f->mode == MODE_TERMINATED) return fail(f, "fmi2DoStep called after fmi2Terminate");
    if (f->mode != MODE_STEP) return fail(f, "fmi2DoStep called before the FMU was initialised successfully");
    if (!(h > 0.0) || !isfinite(h)) return fail(f, "fmi2DoStep: step size %.17g s must be finite and > 0", h);
    if (!isfinite(t)) return fail(f, "fmi2DoStep: communication point t = %g s is not finite", t);
    if (!f->t_free && fabs(t - f->t) > 1e-9 * fmax(1.0, fabs(f->t)))
        return fail(f, "fmi2DoStep: communication point t = %.17g s does not continue from the end of the previous "
                    "step, %.17g s (restore an FMU state to go back in time)", t, f->t);
    /* FMI 2.0: no step past the stop time; a host's last step may end past it by rounding (fmpy's isclose) */
    if (f->stop_defined && t + h > f->t_stop + 1e-9 * fmax(1.0, fabs(f->t_stop)))
        return fail(f, "fmi2DoStep: the step from t = %.17g s by %.17g s ends after the stop time %.17g s set by "
                    "fmi2SetupExperiment; the instance is unchanged", t, h, f->t_stop);
    int st = be_do_step(f->be, t, h);
    if (st >= BE_DISCARD) return fmi2Error;
    f->t = t + h;
    f->t_free = 0;
    return status_of(st);
}

/* ---------------- get / set ---------------- */

static const char* type_name(char t)
{
    return t == 'R' ? "Real" : t == 'I' ? "Integer" : t == 'B' ? "Boolean" : "String";
}

/* every value reference of a get/set against the table: nothing reaches the back end unless all are valid */
static int check_refs(Front* f, const char* fn, char type, const fmi2ValueReference vr[], size_t n,
                      const void* values, int setting)
{
    if (n > 0 && (vr == NULL || values == NULL)) {
        fail(f, "%s: NULL array for %zu values", fn, n);
        return 0;
    }
    for (size_t k = 0; k < n; ++k) {
        if (vr[k] >= N_VARS || VAR_TYPE[vr[k]] == 0) {
            fail(f, "%s: value reference %u is not a variable of this FMU; nothing was %s", fn, (unsigned)vr[k],
                 setting ? "set" : "read");
            return 0;
        }
        if (VAR_TYPE[vr[k]] != type) {
            fail(f, "%s: value reference %u is %s, a%s %s variable; nothing was %s", fn, (unsigned)vr[k],
                 VAR_NAME[vr[k]], VAR_TYPE[vr[k]] == 'I' ? "n" : "", type_name(VAR_TYPE[vr[k]]),
                 setting ? "set" : "read");
            return 0;
        }
        if (!setting) continue;
        char cause = VAR_CAUSALITY[vr[k]];
        if (cause != 'p' && cause != 'i') {
            const char* what = cause == 'c' ? "a calculated parameter" : cause == 'o' ? "an output" :
                               cause == 'x' ? "the independent variable" : "a local variable";
            fail(f, "%s: %s (value reference %u) is %s; only inputs and parameters can be set; nothing was set", fn,
                 VAR_NAME[vr[k]], (unsigned)vr[k], what);
            return 0;
        }
        if (f->mode == MODE_TERMINATED) {
            fail(f, "%s: %s cannot be set after fmi2Terminate; nothing was set", fn, VAR_NAME[vr[k]]);
            return 0;
        }
        if (cause == 'p' && VAR_FIXED[vr[k]] && (f->mode & RUNNING)) {
            fail(f, "%s: parameter %s is fixed after initialisation (set it before fmi2ExitInitializationMode, or "
                 "fmi2Reset); nothing was set", fn, VAR_NAME[vr[k]]);
            return 0;
        }
    }
    return 1;
}

/* a get or set of one type: the references checked, then the back end (a set of a real: finite values only) */
#define VALUES(name, T, type, setting, backend)                                                            \
    fmi2Status name(fmi2Component comp, const fmi2ValueReference vr[], size_t n, T value[])                \
    {                                                                                                       \
        BEGIN(#name, ANY_MODE, "");                                                                         \
        if (!check_refs(f, fn_name, type, vr, n, value, setting)) return fmi2Error;                         \
        if (type == 'R' && setting && !all_finite(f, vr, n, (const double*)value)) return fmi2Error;        \
        return n ? status_of(backend(f->be, vr, n, value)) : fmi2OK;                                        \
    }

/* 1, or 0 after logging the first value that is not finite */
static int all_finite(Front* f, const fmi2ValueReference vr[], size_t n, const double value[])
{
    for (size_t k = 0; k < n; ++k)
        if (!isfinite(value[k])) {
            fail(f, "fmi2SetReal: %s = %g is not finite (value reference %u); nothing was set", VAR_NAME[vr[k]],
                 value[k], (unsigned)vr[k]);
            return 0;
        }
    return 1;
}

VALUES(fmi2GetReal, fmi2Real, 'R', 0, be_get_real)
VALUES(fmi2SetReal, const fmi2Real, 'R', 1, be_set_real)
VALUES(fmi2GetInteger, fmi2Integer, 'I', 0, be_get_integer)
VALUES(fmi2SetInteger, const fmi2Integer, 'I', 1, be_set_integer)
VALUES(fmi2GetBoolean, fmi2Boolean, 'B', 0, be_get_boolean)
VALUES(fmi2SetBoolean, const fmi2Boolean, 'B', 1, be_set_boolean)

/* these FMUs have no String variables: any String access is the host's mistake */
fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2String value[])
{
    BEGIN("fmi2GetString", ANY_MODE, "");
    return check_refs(f, fn_name, 'S', vr, n, value, 0) ? fmi2OK : fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2String value[])
{
    BEGIN("fmi2SetString", ANY_MODE, "");
    return check_refs(f, fn_name, 'S', vr, n, value, 1) ? fmi2OK : fmi2Error;
}

/* ---------------- FMU states ---------------- */

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate* state)
{
    BEGIN("fmi2GetFMUstate", ANY_MODE, "");
    if (state == NULL) return fail(f, "fmi2GetFMUstate: NULL pointer for the state");
    if (*state != NULL && !be_is_state(*state))
        return fail(f, "fmi2GetFMUstate: *FMUstate is not NULL and not a state of this FMU");
    return status_of(be_get_state(f->be, state));
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state)
{
    BEGIN("fmi2SetFMUstate", ANY_MODE, "");
    if (!be_is_state(state))
        return fail(f, "fmi2SetFMUstate: the state is NULL or not a state of this FMU; the instance is unchanged");
    int mode = 0;
    double t = NAN;
    int st = be_set_state(f->be, state, &mode, &t);
    if (st >= BE_DISCARD) return fmi2Error;
    if (isfinite(t)) f->t = t;
    /* the call order goes on from the mode the state was taken in (Model Exchange: event mode, at its time) */
    f->mode = (mode & ANY_MODE) && !(mode & (mode - 1)) ? mode : MODE_STEP;
    if (f->me && f->mode == MODE_STEP) {
        f->mode = MODE_EVENT;
        f->t_event = f->t;
    }
    f->t_free = 1; /* a restored state may continue from any communication point */
    return status_of(st);
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate* state)
{
    BEGIN("fmi2FreeFMUstate", ANY_MODE, "");
    if (state == NULL) return fail(f, "fmi2FreeFMUstate: NULL pointer for the state");
    if (*state == NULL) return fmi2OK; /* nothing to free */
    if (!be_is_state(*state)) return fail(f, "fmi2FreeFMUstate: not a state of this FMU");
    be_free_state(f->be, *state);
    *state = NULL; /* FMI: the pointer is NULL afterwards */
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t* size)
{
    BEGIN("fmi2SerializedFMUstateSize", ANY_MODE, "");
    if (size == NULL || !be_is_state(state))
        return fail(f, "fmi2SerializedFMUstateSize: NULL size pointer, or NULL or not a state of this FMU");
    return status_of(be_state_size(f->be, state, size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte bytes[], size_t size)
{
    BEGIN("fmi2SerializeFMUstate", ANY_MODE, "");
    if (bytes == NULL || !be_is_state(state))
        return fail(f, "fmi2SerializeFMUstate: NULL buffer, or NULL or not a state of this FMU");
    return status_of(be_serialize(f->be, state, bytes, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte bytes[], size_t size, fmi2FMUstate* state)
{
    BEGIN("fmi2DeSerializeFMUstate", ANY_MODE, "");
    if (state == NULL || (bytes == NULL && size > 0))
        return fail(f, "fmi2DeSerializeFMUstate: NULL bytes or state pointer");
    if (*state != NULL && !be_is_state(*state))
        return fail(f, "fmi2DeSerializeFMUstate: *FMUstate is not NULL and not a state of this FMU");
    return status_of(be_deserialize(f->be, bytes ? bytes : "", size, state));
}

/* ---------------- what a synchronous co-simulation FMU without derivatives does not provide ---------------- */

fmi2Status fmi2CancelStep(fmi2Component comp)
{
    BEGIN("fmi2CancelStep", ANY_MODE, "");
    return fail(f, "fmi2CancelStep: %s steps synchronously (canRunAsynchronuously = false); there is no step to "
                "cancel", FRONT_NAME);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[])
{
    BEGIN("fmi2GetDirectionalDerivative", ANY_MODE, "");
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return fail(f, "fmi2GetDirectionalDerivative is not provided (providesDirectionalDerivative = false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    BEGIN("fmi2SetRealInputDerivatives", ANY_MODE, "");
    (void)vr; (void)n; (void)order; (void)value;
    return fail(f, "fmi2SetRealInputDerivatives is not supported (canInterpolateInputs = false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[])
{
    BEGIN("fmi2GetRealOutputDerivatives", ANY_MODE, "");
    (void)vr; (void)n; (void)order; (void)value;
    return fail(f, "fmi2GetRealOutputDerivatives is not supported (maxOutputDerivativeOrder = 0)");
}

/* status queries: steps are synchronous, so only fmi2LastSuccessfulTime has an answer */
fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real* value)
{
    BEGIN("fmi2GetRealStatus", ANY_MODE, "");
    if (value == NULL) return fail(f, "fmi2GetRealStatus: NULL value pointer");
    if (s != fmi2LastSuccessfulTime)
        return fail(f, "fmi2GetRealStatus: status kind %d is not available (steps are synchronous; "
                    "fmi2LastSuccessfulTime is)", (int)s);
    *value = front_time(f);
    return fmi2OK;
}

#define NO_STATUS(name, T)                                                                             \
    fmi2Status name(fmi2Component comp, const fmi2StatusKind s, T* value)                              \
    {                                                                                                  \
        BEGIN(#name, ANY_MODE, "");                                                                    \
        (void)s; (void)value;                                                                          \
        return fail(f, "%s: steps are synchronous; there is no pending status to query", fn_name);     \
    }
NO_STATUS(fmi2GetStatus, fmi2Status)
NO_STATUS(fmi2GetIntegerStatus, fmi2Integer)
NO_STATUS(fmi2GetBooleanStatus, fmi2Boolean)
NO_STATUS(fmi2GetStringStatus, fmi2String)


/* ---------------- Model Exchange (an FMU whose modelDescription declares it) ---------------- */

#ifdef FRONT_MODEL_EXCHANGE
#define ME_RUNNING (MODE_EVENT | MODE_CONT)
#define ME_READ (MODE_INIT | MODE_EVENT | MODE_CONT | MODE_TERMINATED)

/* the first lines of a Model Exchange call: as BEGIN, and refused on an instance made for co-simulation */
#define BEGIN_ME(name, mask, rule)                                                                        \
    BEGIN(name, ANY_MODE, "");                                                                            \
    if (!f->me) return fail(f, "%s: the instance was made for co-simulation (fmuType = fmi2CoSimulation); "   \
                            "Model Exchange calls need fmi2ModelExchange", fn_name);                      \
    if (!(f->mode & (mask))) return fail(f, "%s %s", fn_name, rule);

/* an array argument of the FMU's length n_fmu: 1, or 0 after logging why */
static int me_array(Front* f, const char* fn, const void* a, size_t n, size_t n_fmu, const char* what)
{
    if (n != n_fmu) {
        fail(f, "%s: %zu %s, but this FMU has %zu; nothing was done", fn, n, what, n_fmu);
        return 0;
    }
    if (n > 0 && a == NULL) {
        fail(f, "%s: NULL array for %zu %s", fn, n, what);
        return 0;
    }
    return 1;
}

fmi2Status fmi2EnterEventMode(fmi2Component comp)
{
    BEGIN_ME("fmi2EnterEventMode", ME_RUNNING, "is allowed only after initialisation, before fmi2Terminate");
    f->mode = MODE_EVENT;
    f->t_event = f->t;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo* info)
{
    BEGIN_ME("fmi2NewDiscreteStates", MODE_EVENT, "is allowed only in event mode");
    if (info == NULL) return fail(f, "fmi2NewDiscreteStates: NULL fmi2EventInfo pointer");
    /* the plant has no discrete states and no time events; where its right-hand side jumped (a new input, a kink)
     * the states keep their values, but the host's integrator must restart: FMI's one flag that says so */
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = be_me_restart(f->be) ? fmi2True : fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component comp)
{
    BEGIN_ME("fmi2EnterContinuousTimeMode", MODE_EVENT, "is allowed only in event mode");
    f->mode = MODE_CONT;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component comp, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean* enterEventMode, fmi2Boolean* terminateSimulation)
{
    BEGIN_ME("fmi2CompletedIntegratorStep", MODE_CONT, "is allowed only in continuous-time mode");
    (void)noSetFMUStatePriorToCurrentPoint;
    if (enterEventMode == NULL || terminateSimulation == NULL)
        return fail(f, "fmi2CompletedIntegratorStep: NULL enterEventMode or terminateSimulation pointer");
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real t)
{
    BEGIN_ME("fmi2SetTime", ME_RUNNING, "is allowed only after initialisation, before fmi2Terminate");
    if (!isfinite(t)) return fail(f, "fmi2SetTime: time %g s is not finite", t);
    if (t < f->t_event - 1e-9 * fmax(1.0, fabs(f->t_event)))
        return fail(f, "fmi2SetTime: time %.17g s goes back before the last event or the start, %.17g s (restore an "
                    "FMU state to go back in time); the instance is unchanged", t, f->t_event);
    int st = be_me_set_time(f->be, t);
    if (st < BE_DISCARD) f->t = t;
    return status_of(st);
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t nx)
{
    BEGIN_ME("fmi2SetContinuousStates", ME_RUNNING, "is allowed only after initialisation, before fmi2Terminate");
    if (!me_array(f, fn_name, x, nx, FRONT_N_STATES, "states")) return fmi2Error;
    for (size_t k = 0; k < nx; ++k)
        if (!isfinite(x[k]))
            return fail(f, "fmi2SetContinuousStates: state %zu = %g is not finite; nothing was set", k, x[k]);
    return status_of(be_me_set_states(f->be, x, nx));
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t nx)
{
    BEGIN_ME("fmi2GetContinuousStates", ME_READ, "is allowed only from initialisation on");
    if (!me_array(f, fn_name, x, nx, FRONT_N_STATES, "states")) return fmi2Error;
    return status_of(be_me_get_states(f->be, x, nx));
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real dx[], size_t nx)
{
    BEGIN_ME("fmi2GetDerivatives", ME_READ, "is allowed only from initialisation on");
    if (!me_array(f, fn_name, dx, nx, FRONT_N_STATES, "derivatives")) return fmi2Error;
    return status_of(be_me_derivatives(f->be, dx, nx));
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real z[], size_t ni)
{
    BEGIN_ME("fmi2GetEventIndicators", ME_READ, "is allowed only from initialisation on");
    if (!me_array(f, fn_name, z, ni, FRONT_N_EVENT_INDICATORS, "event indicators")) return fmi2Error;
    return status_of(be_me_event_indicators(f->be, z, ni));
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real x[], size_t nx)
{
    BEGIN_ME("fmi2GetNominalsOfContinuousStates", ANY_MODE, "");
    if (!me_array(f, fn_name, x, nx, FRONT_N_STATES, "nominals")) return fmi2Error;
    return status_of(be_me_nominals(f->be, x, nx));
}
#endif

#ifndef FMI2_FUNCTION_PREFIX
#pragma GCC visibility pop
#endif
