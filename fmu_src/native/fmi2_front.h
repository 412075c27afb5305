/* What the native FMI 2.0 wrappers (ipmc_native.c, fmi2_cs_front.c) share: logging and failing,
 * fmi2SetDebugLogging, the live-instance check and entry macro, FMU-state copies, and the calls a synchronous
 * co-simulation FMU without derivatives answers with fmi2Error.
 *
 * Included after the wrapper's Instance type, which has the fields magic, cb, name, log_warnings and log_all; the
 * wrapper defines first: MAGIC_LIVE (the magic of a live instance), FRONT_NAME (its model identifier as a string),
 * FRONT_LAST_TIME(c) (the last successful time), FRONT_ON_ENTER(c) and FRONT_ON_FAIL(c) (what an entry and a
 * failure do to the instance besides the shared work).  It defines functions: each wrapper includes it once.
 */
#ifndef IPMC_FMI2_FRONT_H
#define IPMC_FMI2_FRONT_H

#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

/* The host's logger with the formatted text.  The logger is printf-like, but many hosts print the format as it
 * is: the text goes as the format with every '%' doubled, so that both kinds of host show it right. */
static void front_message(const fmi2CallbackFunctions* cb, const char* name, fmi2Status st, const char* category,
                          const char* fmt, va_list ap)
{
    char buf[1024], esc[2 * sizeof buf];
    vsnprintf(buf, sizeof buf, fmt, ap);
    size_t j = 0;
    for (const char* p = buf; *p && j + 2 < sizeof esc; ++p) {
        if (*p == '%') esc[j++] = '%';
        esc[j++] = *p;
    }
    esc[j] = 0;
    cb->logger(cb->componentEnvironment, name, st, category, esc);
}

/* fmi2GetFMUstate's work on a state of `size` plain bytes that starts with its uint32 magic: NULL, or what failed */
static const char* front_copy_state(fmi2FMUstate* out, const void* current, size_t size, uint32_t magic)
{
    if (!out) return "NULL pointer for the state";
    void* s = *out;
    if (!s) {
        s = malloc(size);
        if (!s) return "out of memory";
    } else if (*(const uint32_t*)s != magic) {
        return "*FMUstate is not NULL and not a state of this FMU";
    }
    memcpy(s, current, size);
    *out = s;
    return NULL;
}

/* fmi2FreeFMUstate's work: NULL, or what failed; *state is NULL afterwards */
static const char* front_free_state(fmi2FMUstate* state, uint32_t magic)
{
    if (!state) return "NULL pointer for the state";
    uint32_t* s = (uint32_t*)(*state);
    if (s) {
        if (*s != magic) return "not a state of this FMU";
        *(volatile uint32_t*)s = 0; /* volatile: not a dead store before free() */
        free(s);
    }
    *state = NULL;
    return NULL;
}

/* the message to the host's logger, unless the instance's log settings leave it out */
static void logmsg(Instance* c, fmi2Status st, const char* category, const char* fmt, ...)
{
    if (!c || !c->cb.logger) return;
    if (st == fmi2Warning && !c->log_warnings) return;
    if (st == fmi2OK && !c->log_all) return;
    va_list ap;
    va_start(ap, fmt);
    front_message(&c->cb, c->name, st, category, fmt, ap);
    va_end(ap);
}

/* log an error and return fmi2Error */
static fmi2Status fail(Instance* c, const char* fmt, ...)
{
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    FRONT_ON_FAIL(c);
    logmsg(c, fmi2Error, "logStatusError", "%s", buf);
    return fmi2Error;
}

/* FMI 2.0 (fmi2SetupExperiment): with a stop time defined, a step past it is fmi2Error.  A host's last step may end
 * past it by rounding (fmpy's isclose, relative 1e-9): that much is accepted. */
static int front_past_stop(double t, double h, int stop_defined, double t_stop)
{
    return stop_defined && t + h > t_stop + 1e-9 * fmax(1.0, fabs(t_stop));
}

#define FRONT_PAST_STOP_MESSAGE "fmi2DoStep: the step from t = %.17g s by %.17g s ends after the stop time %.17g s " \
                                "set by fmi2SetupExperiment; the instance is unchanged"

static Instance* live(fmi2Component comp)
{
    Instance* c = (Instance*)comp;
    return (c && c->magic == MAGIC_LIVE) ? c : NULL;
}

/* the first lines of every call on an instance: `c`, `fn_name` */
#define ENTER(name)                                                           \
    Instance* c = live(comp);                                                 \
    if (!c) return fmi2Error; /* NULL or freed instance: nothing to log to */ \
    FRONT_ON_ENTER(c);                                                        \
    const char* fn_name = name;                                               \
    (void)fn_name;

/* errors are always logged; logStatusWarning adds warnings, logAll everything (the standard categories) */
fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean on, size_t n, const fmi2String cats[])
{
    ENTER("fmi2SetDebugLogging");
    if (!on) { c->log_warnings = c->log_all = 0; return fmi2OK; }
    if (n == 0) { c->log_warnings = c->log_all = 1; return fmi2OK; }
    if (!cats) return fail(c, "fmi2SetDebugLogging: %zu categories but a NULL list", n);
    int warn = 0, all = 0;
    for (size_t k = 0; k < n; ++k) {
        if (!cats[k]) return fail(c, "fmi2SetDebugLogging: category %zu is NULL", k);
        if (!strcmp(cats[k], "logStatusWarning")) warn = 1;
        else if (!strcmp(cats[k], "logAll")) warn = all = 1;
        else if (strcmp(cats[k], "logStatusError") && strcmp(cats[k], "logStatusFatal") &&
                 strcmp(cats[k], "logStatusDiscard") && strcmp(cats[k], "logStatusPending"))
            return fail(c, "fmi2SetDebugLogging: unknown log category '%s'", cats[k]);
    }
    c->log_warnings = warn;
    c->log_all = all;
    return fmi2OK;
}

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

#define FRONT_NO_STATUS(name, T, why)                                        \
    fmi2Status name(fmi2Component comp, const fmi2StatusKind s, T* value)    \
    {                                                                        \
        ENTER(#name);                                                        \
        (void)s; (void)value;                                                \
        return fail(c, "%s: %s", fn_name, why);                              \
    }

/* ---- the calls this kind of FMU does not support ---- */

fmi2Status fmi2CancelStep(fmi2Component comp)
{
    ENTER("fmi2CancelStep");
    return fail(c, "fmi2CancelStep: " FRONT_NAME " steps synchronously; there is no step to cancel");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[])
{
    ENTER("fmi2GetDirectionalDerivative");
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return fail(c, "fmi2GetDirectionalDerivative is not provided (providesDirectionalDerivative = false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    ENTER("fmi2SetRealInputDerivatives");
    (void)vr; (void)n; (void)order; (void)value;
    return fail(c, "fmi2SetRealInputDerivatives is not supported (canInterpolateInputs = false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[])
{
    ENTER("fmi2GetRealOutputDerivatives");
    (void)vr; (void)n; (void)order; (void)value;
    return fail(c, "fmi2GetRealOutputDerivatives is not supported (maxOutputDerivativeOrder = 0)");
}

/* status queries: steps are synchronous, so only fmi2LastSuccessfulTime has an answer */
FRONT_NO_STATUS(fmi2GetStatus, fmi2Status, "steps are synchronous; no status to query")

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real* value)
{
    ENTER("fmi2GetRealStatus");
    if (s == fmi2LastSuccessfulTime && value) { *value = FRONT_LAST_TIME(c); return fmi2OK; }
    return fail(c, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is available");
}

FRONT_NO_STATUS(fmi2GetIntegerStatus, fmi2Integer, "no integer status")
FRONT_NO_STATUS(fmi2GetBooleanStatus, fmi2Boolean, "no boolean status")
FRONT_NO_STATUS(fmi2GetStringStatus, fmi2String, "no string status")

#endif
