/* SineSource: a Model Exchange FMU (FMI 2.0) with no states whose output is y = A sin(2 pi f t), continuous in
 * time, for hosts that pass an FMU's inputs only at their own steps (tests/test_omsimulator_me.py: OMSimulator's
 * strongly coupled system recomputes it at every right-hand side of its solver).  A test source, not part of the
 * product: value references 0 = y (output, V), 1 = A (parameter, V), 2 = f (parameter, Hz). */
#include <math.h>
#include <stdlib.h>

#include "fmi2Functions.h"

typedef struct {
    double t, A, f;
} Sine;

#define S ((Sine*)c)
#define UNUSED(x) (void)(x)

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{
    UNUSED(c); UNUSED(on); UNUSED(n); UNUSED(cat);
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions* cb, fmi2Boolean visible, fmi2Boolean logging)
{
    UNUSED(name); UNUSED(guid); UNUSED(res); UNUSED(cb); UNUSED(visible); UNUSED(logging);
    if (type != fmi2ModelExchange) return NULL;
    Sine* s = (Sine*)calloc(1, sizeof *s);
    if (s) s->A = 0.15, s->f = 0.6;
    return s;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stop_defined, fmi2Real stop)
{
    UNUSED(tol_defined); UNUSED(tol); UNUSED(stop_defined); UNUSED(stop);
    S->t = t0;
    return fmi2OK;
}

#define OK1(name)                                                                                              \
    fmi2Status name(fmi2Component c)                                                                           \
    {                                                                                                          \
        UNUSED(c);                                                                                             \
        return fmi2OK;                                                                                         \
    }
OK1(fmi2EnterInitializationMode)
OK1(fmi2ExitInitializationMode)
OK1(fmi2Terminate)
OK1(fmi2Reset)
OK1(fmi2EnterEventMode)
OK1(fmi2EnterContinuousTimeMode)

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    for (size_t k = 0; k < n; ++k) {
        if (vr[k] == 0) v[k] = S->A * sin(6.283185307179586 * S->f * S->t);
        else if (vr[k] == 1) v[k] = S->A;
        else if (vr[k] == 2) v[k] = S->f;
        else return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{
    for (size_t k = 0; k < n; ++k) {
        if (vr[k] == 1) S->A = v[k];
        else if (vr[k] == 2) S->f = v[k];
        else return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t)
{
    S->t = t;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo* info)
{
    UNUSED(c);
    info->newDiscreteStatesNeeded = info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean no_set, fmi2Boolean* event, fmi2Boolean* stop)
{
    UNUSED(c); UNUSED(no_set);
    *event = *stop = fmi2False;
    return fmi2OK;
}

/* no states, no event indicators: the arrays are empty */
#define EMPTY(name, T)                                                                                         \
    fmi2Status name(fmi2Component c, T x[], size_t n)                                                          \
    {                                                                                                          \
        UNUSED(c); UNUSED(x);                                                                                  \
        return n == 0 ? fmi2OK : fmi2Error;                                                                    \
    }
EMPTY(fmi2SetContinuousStates, const fmi2Real)
EMPTY(fmi2GetContinuousStates, fmi2Real)
EMPTY(fmi2GetDerivatives, fmi2Real)
EMPTY(fmi2GetEventIndicators, fmi2Real)
EMPTY(fmi2GetNominalsOfContinuousStates, fmi2Real)

/* what a signal source does not have: refused (whatever the arguments) */
#pragma GCC diagnostic ignored "-Wunused-parameter"
#define NONE(name, ...)                                                                                        \
    fmi2Status name(__VA_ARGS__) { return fmi2Error; }
NONE(fmi2GetInteger, fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
NONE(fmi2GetBoolean, fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
NONE(fmi2GetString, fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
NONE(fmi2SetInteger, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
NONE(fmi2SetBoolean, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
NONE(fmi2SetString, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
NONE(fmi2GetFMUstate, fmi2Component c, fmi2FMUstate* s)
NONE(fmi2SetFMUstate, fmi2Component c, fmi2FMUstate s)
NONE(fmi2FreeFMUstate, fmi2Component c, fmi2FMUstate* s)
NONE(fmi2SerializedFMUstateSize, fmi2Component c, fmi2FMUstate s, size_t* n)
NONE(fmi2SerializeFMUstate, fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
NONE(fmi2DeSerializeFMUstate, fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate* s)
NONE(fmi2GetDirectionalDerivative, fmi2Component c, const fmi2ValueReference u[], size_t nu,
     const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[])
NONE(fmi2SetRealInputDerivatives, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
     const fmi2Real v[])
NONE(fmi2GetRealOutputDerivatives, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
     fmi2Real v[])
NONE(fmi2DoStep, fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set)
NONE(fmi2CancelStep, fmi2Component c)
NONE(fmi2GetStatus, fmi2Component c, const fmi2StatusKind s, fmi2Status* v)
NONE(fmi2GetRealStatus, fmi2Component c, const fmi2StatusKind s, fmi2Real* v)
NONE(fmi2GetIntegerStatus, fmi2Component c, const fmi2StatusKind s, fmi2Integer* v)
NONE(fmi2GetBooleanStatus, fmi2Component c, const fmi2StatusKind s, fmi2Boolean* v)
NONE(fmi2GetStringStatus, fmi2Component c, const fmi2StatusKind s, fmi2String* v)
