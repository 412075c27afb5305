/* The floor of a native FMU built like IPMC_native: one state, one output, a casadi-generated step
 * (minn_step: first-order lag with input held) and a minimal FMI 2.0 wrapper.  Only what
 * tests/c_host/host.c calls is provided.  Used by benchmarks/bench_fmu.py. */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "minn_model.h"

typedef struct { double x, u, dt_cached, a; casadi_int iw[8]; casadi_real w[64]; } Minimal;

fmi2Component fmi2Instantiate(fmi2String n, fmi2Type t, fmi2String g, fmi2String r, const fmi2CallbackFunctions* cb,
                              fmi2Boolean v, fmi2Boolean l)
{
    (void)n; (void)t; (void)g; (void)r; (void)cb; (void)v; (void)l;
    return calloc(1, sizeof(Minimal));
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real d, fmi2Boolean e, fmi2Real f)
{
    (void)c; (void)a; (void)b; (void)d; (void)e; (void)f;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{
    for (size_t k = 0; k < n; ++k)
        if (vr[k] == 0) ((Minimal*)c)->u = v[k];
    return fmi2OK;
}
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    for (size_t k = 0; k < n; ++k) v[k] = vr[k] == 0 ? ((Minimal*)c)->u : ((Minimal*)c)->x;
    return fmi2OK;
}
fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean np)
{
    (void)t; (void)np;
    Minimal* c = (Minimal*)comp;
    const casadi_real* arg[3] = {&c->x, &c->u, &h};
    double next;
    casadi_real* res[1] = {&next};
    minn_step(arg, res, c->iw, c->w, 0);
    c->x = next;
    return fmi2OK;
}
