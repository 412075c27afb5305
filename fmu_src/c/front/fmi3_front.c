/* FMI 3.0 co-simulation front over an FMI 2.0 co-simulation implementation linked into the same library.
 *
 * IPMC3.fmu is IPMC_native's C (the one front, fmi2_front.c, with ipmc_backend.c and its generated model), FMI2_FUNCTION_PREFIX =
 * FMI3_INNER_PREFIX (fmi3_inner.c), so that its fmi2* functions are internal, and this front, which exports the
 * fmi3* functions only.  Every FMI 3.0 call maps onto the FMI 2.0 call that does the same work, so the two FMUs
 * give the same numbers by construction; what FMI 3.0 adds is here: arrays (the deflection profile and its
 * abscissae as one variable each, fmi3_vars.h), the independent variable `time`, fmi3Boolean <-> fmi2Boolean,
 * and the checks of the arguments FMI 3.0 adds (value counts, output pointers of fmi3DoStep).  Model Exchange
 * (fmi3InstantiateModelExchange) maps onto the FMI 2.0 side's Model Exchange calls the same way.  The calls an
 * FMU without clocks, co-simulation event mode or derivatives does not serve are in fmi3_unsupported.c
 * (generated from the standard's header): each returns fmi3Error with a message.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmi3_inner.h" /* the FMI 2.0 implementation under its prefix */
#include "fmi3_vars.h"  /* F3_VARS: value reference, type, first FMI 2.0 value reference, count; F3_TIME_VR */

#define MAGIC 0x1f3a3e01u

typedef struct {
    unsigned magic;
    fmi2Component inner;
    fmi2CallbackFunctions cb; /* kept: the FMI 2.0 side may use it for as long as it lives */
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    double time;
    int me; /* made by fmi3InstantiateModelExchange */
} Front;

static fmi3Status status3(fmi2Status s) { return s == fmi2Pending ? fmi3Error : (fmi3Status)s; }

static void say(const Front* f, fmi3Status st, const char* fmt, ...)
{
    if (!f->log) return;
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    f->log(f->env, st, st >= fmi3Error ? "logStatusError" : "logStatusWarning", buf);
}

/* the FMI 3.0 name of the FMI 2.0 call a message of the FMI 2.0 side starts with */
static const char* RENAMED[][2] = {
    {"fmi2SetReal", "fmi3SetFloat64"}, {"fmi2GetReal", "fmi3GetFloat64"}, {"fmi2SetInteger", "fmi3SetInt32"},
    {"fmi2GetInteger", "fmi3GetInt32"}, {"fmi2SetupExperiment", "fmi3EnterInitializationMode"},
    {"fmi2GetFMUstate", "fmi3GetFMUState"}, {"fmi2SetFMUstate", "fmi3SetFMUState"},
    {"fmi2FreeFMUstate", "fmi3FreeFMUState"}, {"fmi2SerializedFMUstateSize", "fmi3SerializedFMUStateSize"},
    {"fmi2SerializeFMUstate", "fmi3SerializeFMUState"}, {"fmi2DeSerializeFMUstate", "fmi3DeserializeFMUState"},
    {"fmi2Instantiate", "fmi3InstantiateCoSimulation"}, {"fmi2NewDiscreteStates", "fmi3UpdateDiscreteStates"},
    {"fmi2GetDerivatives", "fmi3GetContinuousStateDerivatives"},
};

/* the FMI 2.0 side's messages (printf-like, as its hosts expect) to the FMI 3.0 callback (plain text), with
 * the FMI 3.0 name of the call */
static void inner_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status st, fmi2String category,
                         fmi2String fmt, ...)
{
    (void)name;
    const Front* f = (const Front*)env;
    if (!f || !f->log) return;
    char buf[1024], out[1100];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt ? fmt : "", ap);
    va_end(ap);
    /* every FMI 2.0 call the message names, wherever it stands, by its FMI 3.0 name */
    size_t o = 0;
    for (const char* p = buf; *p && o + 1 < sizeof out;) {
        if (strncmp(p, "fmi2", 4) != 0) { out[o++] = *p++; continue; }
        size_t n = strspn(p + 4, "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz") + 4;
        const char* to = NULL;
        for (size_t k = 0; k < sizeof RENAMED / sizeof RENAMED[0]; ++k)
            if (strlen(RENAMED[k][0]) == n && strncmp(p, RENAMED[k][0], n) == 0) to = RENAMED[k][1];
        if (f->me && to && strcmp(to, "fmi3InstantiateCoSimulation") == 0) to = "fmi3InstantiateModelExchange";
        int w = to ? snprintf(out + o, sizeof out - o, "%s", to)
                   : snprintf(out + o, sizeof out - o, "fmi3%.*s", (int)(n - 4), p + 4);
        o = w < 0 ? o : (o + (size_t)w < sizeof out ? o + (size_t)w : sizeof out - 1);
        p += n;
    }
    out[o] = 0;
    f->log(f->env, status3(st), category ? category : "", out);
}

static Front* live(fmi3Instance instance)
{
    Front* f = (Front*)instance;
    return f && f->magic == MAGIC ? f : NULL;
}

#define ENTER(name)                                                                                            \
    Front* f = live(instance);                                                                                 \
    if (!f) return fmi3Error; /* no instance to log through */                                                 \
    (void)f

const char* fmi3GetVersion(void) { return fmi3Version; }

/* an instance of either interface over an FMI 2.0 instance of the same type; NULL after a logged message */
static Front* instantiate(fmi3String instanceName, fmi3String instantiationToken, fmi2Type type, fmi3Boolean visible,
                          fmi3Boolean loggingOn, fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage)
{
    Front* f = (Front*)calloc(1, sizeof *f);
    if (!f) return NULL;
    f->env = env;
    f->log = logMessage;
    f->me = type == fmi2ModelExchange;
    f->cb.logger = inner_logger;
    f->cb.allocateMemory = calloc;
    f->cb.freeMemory = free;
    f->cb.componentEnvironment = f;
    f->inner = fmi2Instantiate(instanceName, type, instantiationToken, "", &f->cb, visible, loggingOn);
    if (!f->inner) {
        free(f);
        return NULL;
    }
    f->magic = MAGIC;
    return f;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)earlyReturnAllowed; (void)requiredIntermediateVariables; (void)intermediateUpdate;
    (void)resourcePath; /* the model needs no resources */
    (void)eventModeUsed; /* allowed: this FMU has no events in co-simulation, so the host never enters event mode */
    if (nRequiredIntermediateVariables > 0) {
        const Front tmp = {.env = instanceEnvironment, .log = logMessage};
        say(&tmp, fmi3Error, "fmi3InstantiateCoSimulation: " F3_NAME " provides no intermediate update "
            "(providesIntermediateUpdate = false); %zu variables were required", nRequiredIntermediateVariables);
        return NULL;
    }
    return instantiate(instanceName, instantiationToken, fmi2CoSimulation, visible, loggingOn, instanceEnvironment,
                       logMessage);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)resourcePath;
    return instantiate(instanceName, instantiationToken, fmi2ModelExchange, visible, loggingOn, instanceEnvironment,
                       logMessage);
}

void fmi3FreeInstance(fmi3Instance instance)
{
    Front* f = live(instance);
    if (!f) return;
    fmi2FreeInstance(f->inner);
    f->magic = 0;
    free(f);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    ENTER(fmi3SetDebugLogging);
    return status3(fmi2SetDebugLogging(f->inner, loggingOn, nCategories, categories));
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    ENTER(fmi3EnterInitializationMode);
    fmi2Status s = fmi2SetupExperiment(f->inner, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
    if (s > fmi2Warning) return status3(s);
    fmi2Status s2 = fmi2EnterInitializationMode(f->inner);
    if (s2 <= fmi2Warning) f->time = startTime;
    return status3(s2 > s ? s2 : s);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    ENTER(fmi3ExitInitializationMode);
    return status3(fmi2ExitInitializationMode(f->inner));
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    ENTER(fmi3Terminate);
    return status3(fmi2Terminate(f->inner));
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    ENTER(fmi3Reset);
    fmi2Status s = fmi2Reset(f->inner);
    if (s <= fmi2Warning) f->time = 0.0;
    return status3(s);
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean* eventHandlingNeeded, fmi3Boolean* terminateSimulation, fmi3Boolean* earlyReturn,
                      fmi3Float64* lastSuccessfulTime)
{
    ENTER(fmi3DoStep);
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        say(f, fmi3Error, "fmi3DoStep: NULL pointer for eventHandlingNeeded, terminateSimulation, earlyReturn or "
            "lastSuccessfulTime (all four are required)");
        return fmi3Error;
    }
    fmi2Status s = fmi2DoStep(f->inner, currentCommunicationPoint, communicationStepSize,
                              noSetFMUStatePriorToCurrentPoint);
    *eventHandlingNeeded = fmi3False;
    *earlyReturn = fmi3False;
    *terminateSimulation = s == fmi2Fatal ? fmi3True : fmi3False;
    if (s <= fmi2Warning) f->time = currentCommunicationPoint + communicationStepSize;
    *lastSuccessfulTime = f->time;
    return status3(s);
}

/* ---- variables: FMI 3.0 value references (scalars and arrays) onto the FMI 2.0 ones ---- */

static const F3Var* find(fmi3ValueReference vr)
{
    for (size_t k = 0; k < sizeof F3_VARS / sizeof F3_VARS[0]; ++k)
        if (F3_VARS[k].vr == vr) return &F3_VARS[k];
    return NULL;
}

/* the variables' total value count, or (size_t)-1 after a logged error (unknown reference, wrong type) */
static size_t count(Front* f, const char* fn, const fmi3ValueReference vr[], size_t nvr, char type, size_t nValues,
                    const void* values)
{
    if (nvr > 0 && !vr) {
        say(f, fmi3Error, "%s: NULL valueReferences with nValueReferences = %zu", fn, nvr);
        return (size_t)-1;
    }
    size_t n = 0;
    for (size_t k = 0; k < nvr; ++k) {
        const F3Var* v = find(vr[k]);
        if (!v || v->type != type) {
            say(f, fmi3Error, "%s: value reference %u is not a %s variable of " F3_NAME, fn, (unsigned)vr[k],
                type == 'R' ? "Float64" : type == 'I' ? "Int32" : "Boolean");
            return (size_t)-1;
        }
        n += v->count;
    }
    if (n != nValues) {
        say(f, fmi3Error, "%s: nValues = %zu, but the %zu value references hold %zu values", fn, nValues, nvr, n);
        return (size_t)-1;
    }
    if (n > 0 && !values) {
        say(f, fmi3Error, "%s: NULL values with nValues = %zu", fn, nValues);
        return (size_t)-1;
    }
    return n;
}

/* the FMI 2.0 value references of one variable (an array's elements are consecutive there) */
static void inner_refs(const F3Var* v, fmi2ValueReference* out)
{
    for (size_t j = 0; j < v->count; ++j) out[j] = v->vr2 + (fmi2ValueReference)j;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues)
{
    ENTER(fmi3GetFloat64);
    if (count(f, "fmi3GetFloat64", vr, nvr, 'R', nValues, values) == (size_t)-1) return fmi3Error;
    fmi2ValueReference refs[F3_MAX_COUNT];
    fmi3Status worst = fmi3OK;
    for (size_t k = 0, at = 0; k < nvr; ++k) {
        const F3Var* v = find(vr[k]);
        if (v->vr == F3_TIME_VR) {
            values[at++] = f->time;
            continue;
        }
        inner_refs(v, refs);
        fmi3Status s = status3(fmi2GetReal(f->inner, refs, v->count, values + at));
        if (s > fmi3Warning) return s;
        worst = s > worst ? s : worst;
        at += v->count;
    }
    return worst;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues)
{
    ENTER(fmi3SetFloat64);
    if (count(f, "fmi3SetFloat64", vr, nvr, 'R', nValues, values) == (size_t)-1) return fmi3Error;
    fmi2ValueReference refs[F3_MAX_COUNT];
    fmi3Status worst = fmi3OK;
    for (size_t k = 0, at = 0; k < nvr; ++k) {
        const F3Var* v = find(vr[k]);
        if (v->vr == F3_TIME_VR) {
            say(f, fmi3Error, "fmi3SetFloat64: time is the independent variable; it cannot be set");
            return fmi3Error;
        }
        inner_refs(v, refs);
        fmi3Status s = status3(fmi2SetReal(f->inner, refs, v->count, values + at));
        if (s > fmi3Warning) return s;
        worst = s > worst ? s : worst;
        at += v->count;
    }
    return worst;
}

/* Int32 and Boolean: the FMI 2.0 side's int (fmi2Integer and fmi2Boolean alike), converted value by value */
typedef fmi2Status (*get_int_fn)(fmi2Component, const fmi2ValueReference[], size_t, int[]);
typedef fmi2Status (*set_int_fn)(fmi2Component, const fmi2ValueReference[], size_t, const int[]);

static void put_int32(void* values, size_t at, int v) { ((fmi3Int32*)values)[at] = (fmi3Int32)v; }
static void put_bool(void* values, size_t at, int v) { ((fmi3Boolean*)values)[at] = v ? fmi3True : fmi3False; }
static int int32_at(const void* values, size_t at) { return (int)((const fmi3Int32*)values)[at]; }
static int bool_at(const void* values, size_t at) { return ((const fmi3Boolean*)values)[at] ? fmi2True : fmi2False; }

static fmi3Status get_ints(Front* f, const char* fn, char type, const fmi3ValueReference vr[], size_t nvr,
                           void* values, size_t nValues, get_int_fn get2, void (*put)(void*, size_t, int))
{
    if (count(f, fn, vr, nvr, type, nValues, values) == (size_t)-1) return fmi3Error;
    fmi2ValueReference refs[F3_MAX_COUNT];
    int buf[F3_MAX_COUNT];
    for (size_t k = 0, at = 0; k < nvr; ++k) {
        const F3Var* v = find(vr[k]);
        inner_refs(v, refs);
        fmi2Status s = get2(f->inner, refs, v->count, buf);
        if (s > fmi2Warning) return status3(s);
        for (size_t j = 0; j < v->count; ++j) put(values, at++, buf[j]);
    }
    return fmi3OK;
}

static fmi3Status set_ints(Front* f, const char* fn, char type, const fmi3ValueReference vr[], size_t nvr,
                           const void* values, size_t nValues, set_int_fn set2, int (*at_fn)(const void*, size_t))
{
    if (count(f, fn, vr, nvr, type, nValues, values) == (size_t)-1) return fmi3Error;
    fmi2ValueReference refs[F3_MAX_COUNT];
    int buf[F3_MAX_COUNT];
    fmi3Status worst = fmi3OK;
    for (size_t k = 0, at = 0; k < nvr; ++k) {
        const F3Var* v = find(vr[k]);
        inner_refs(v, refs);
        for (size_t j = 0; j < v->count; ++j) buf[j] = at_fn(values, at++);
        fmi3Status s = status3(set2(f->inner, refs, v->count, buf));
        if (s > fmi3Warning) return s;
        worst = s > worst ? s : worst;
    }
    return worst;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                        size_t nValues)
{
    ENTER(fmi3GetInt32);
    return get_ints(f, "fmi3GetInt32", 'I', vr, nvr, values, nValues, fmi2GetInteger, put_int32);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 values[],
                        size_t nValues)
{
    ENTER(fmi3SetInt32);
    return set_ints(f, "fmi3SetInt32", 'I', vr, nvr, values, nValues, fmi2SetInteger, int32_at);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean values[],
                          size_t nValues)
{
    ENTER(fmi3GetBoolean);
    return get_ints(f, "fmi3GetBoolean", 'B', vr, nvr, values, nValues, fmi2GetBoolean, put_bool);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues)
{
    ENTER(fmi3SetBoolean);
    return set_ints(f, "fmi3SetBoolean", 'B', vr, nvr, values, nValues, fmi2SetBoolean, bool_at);
}

/* ---- Model Exchange: the FMI 2.0 side's calls, refused here on a co-simulation instance ---- */

#define ENTER_ME(name)                                                                                         \
    ENTER(name);                                                                                               \
    if (!f->me) {                                                                                              \
        say(f, fmi3Error, #name ": the instance was made by fmi3InstantiateCoSimulation; Model Exchange calls "    \
            "need fmi3InstantiateModelExchange");                                                              \
        return fmi3Error;                                                                                      \
    }

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    ENTER(fmi3EnterEventMode);
    if (!f->me) { /* co-simulation: hasEventMode = false */
        say(f, fmi3Error, "fmi3EnterEventMode: " F3_NAME " has no event mode in co-simulation (hasEventMode = "
            "false)");
        return fmi3Error;
    }
    return status3(fmi2EnterEventMode(f->inner));
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate,
                                    fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged,
                                    fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined,
                                    fmi3Float64* nextEventTime)
{
    ENTER_ME(fmi3UpdateDiscreteStates);
    if (!discreteStatesNeedUpdate || !terminateSimulation || !nominalsOfContinuousStatesChanged ||
        !valuesOfContinuousStatesChanged || !nextEventTimeDefined || !nextEventTime) {
        say(f, fmi3Error, "fmi3UpdateDiscreteStates: a NULL output pointer (all six are required)");
        return fmi3Error;
    }
    fmi2EventInfo info;
    fmi2Status s = fmi2NewDiscreteStates(f->inner, &info);
    if (s > fmi2Warning) return status3(s);
    *discreteStatesNeedUpdate = info.newDiscreteStatesNeeded ? fmi3True : fmi3False;
    *terminateSimulation = info.terminateSimulation ? fmi3True : fmi3False;
    *nominalsOfContinuousStatesChanged = info.nominalsOfContinuousStatesChanged ? fmi3True : fmi3False;
    *valuesOfContinuousStatesChanged = info.valuesOfContinuousStatesChanged ? fmi3True : fmi3False;
    *nextEventTimeDefined = info.nextEventTimeDefined ? fmi3True : fmi3False;
    *nextEventTime = info.nextEventTime;
    return status3(s);
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    ENTER_ME(fmi3EnterContinuousTimeMode);
    return status3(fmi2EnterContinuousTimeMode(f->inner));
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation)
{
    ENTER_ME(fmi3CompletedIntegratorStep);
    if (!enterEventMode || !terminateSimulation) {
        say(f, fmi3Error, "fmi3CompletedIntegratorStep: NULL enterEventMode or terminateSimulation pointer");
        return fmi3Error;
    }
    fmi2Boolean event = fmi2False, stop = fmi2False;
    fmi2Status s = fmi2CompletedIntegratorStep(f->inner, noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False,
                                               &event, &stop);
    *enterEventMode = event ? fmi3True : fmi3False;
    *terminateSimulation = stop ? fmi3True : fmi3False;
    return status3(s);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    ENTER_ME(fmi3SetTime);
    fmi2Status s = fmi2SetTime(f->inner, time);
    if (s <= fmi2Warning) f->time = time;
    return status3(s);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    ENTER_ME(fmi3SetContinuousStates);
    return status3(fmi2SetContinuousStates(f->inner, continuousStates, nContinuousStates));
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates)
{
    ENTER_ME(fmi3GetContinuousStates);
    return status3(fmi2GetContinuousStates(f->inner, continuousStates, nContinuousStates));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    ENTER_ME(fmi3GetContinuousStateDerivatives);
    return status3(fmi2GetDerivatives(f->inner, derivatives, nContinuousStates));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators)
{
    ENTER_ME(fmi3GetEventIndicators);
    return status3(fmi2GetEventIndicators(f->inner, eventIndicators, nEventIndicators));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates)
{
    ENTER_ME(fmi3GetNominalsOfContinuousStates);
    return status3(fmi2GetNominalsOfContinuousStates(f->inner, nominals, nContinuousStates));
}

/* the sizes of the model description's ModelStructure (fmi3_vars.h) */
static fmi3Status number_of(Front* f, const char* fn, size_t* out, size_t n)
{
    if (!out) {
        say(f, fmi3Error, "%s: NULL output pointer", fn);
        return fmi3Error;
    }
    *out = n;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t* nContinuousStates)
{
    ENTER_ME(fmi3GetNumberOfContinuousStates);
    return number_of(f, "fmi3GetNumberOfContinuousStates", nContinuousStates, F3_N_STATES);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t* nEventIndicators)
{
    ENTER_ME(fmi3GetNumberOfEventIndicators);
    return number_of(f, "fmi3GetNumberOfEventIndicators", nEventIndicators, F3_N_EVENT_INDICATORS);
}

/* ---- FMU state: the FMI 2.0 side's, with the time of this front ---- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState* FMUState)
{
    ENTER(fmi3GetFMUState);
    return status3(fmi2GetFMUstate(f->inner, (fmi2FMUstate*)FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    ENTER(fmi3SetFMUState);
    fmi2Status s = fmi2SetFMUstate(f->inner, (fmi2FMUstate)FMUState);
    if (s <= fmi2Warning) { /* the state knows its time: the FMI 2.0 side's last successful time */
        fmi2Real t;
        if (fmi2GetRealStatus(f->inner, fmi2LastSuccessfulTime, &t) <= fmi2Warning) f->time = t;
    }
    return status3(s);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState* FMUState)
{
    ENTER(fmi3FreeFMUState);
    return status3(fmi2FreeFMUstate(f->inner, (fmi2FMUstate*)FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t* size)
{
    ENTER(fmi3SerializedFMUStateSize);
    return status3(fmi2SerializedFMUstateSize(f->inner, (fmi2FMUstate)FMUState, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size)
{
    ENTER(fmi3SerializeFMUState);
    return status3(fmi2SerializeFMUstate(f->inner, (fmi2FMUstate)FMUState, (fmi2Byte*)serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState* FMUState)
{
    ENTER(fmi3DeserializeFMUState);
    return status3(fmi2DeSerializeFMUstate(f->inner, (const fmi2Byte*)serializedState, size,
                                           (fmi2FMUstate*)FMUState));
}

/* for fmi3_unsupported.c: the message of a call this FMU does not serve */
void fmi3_front_refuse(fmi3Instance instance, const char* fn, const char* why)
{
    Front* f = live(instance);
    if (f) say(f, fmi3Error, "%s: %s", fn, why);
}
