/* A C master for benchmarks/bench_controller.py: IPMC_native.fmu and IPMC_MPC.fmu in one loop, plant steps of
 * 1 ms, the controller every 10 ms (its own sample time), ideal instruments (y_meas = y_tip, v_shunt).
 * Prints the per-sample time of the MPC FMU's fmi2DoStep (ns, one line per sample) after the loop, then the totals.
 * usage: closed_loop_host <plant dir> <plant guid> <mpc dir> <mpc guid> <seconds> <vr V> <vr y_tip> <vr v_shunt>
 *        <vr R_series> <vr y_meas> <vr mpc v_shunt> <vr V_cmd> <vr scenario> */
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

typedef struct {
    void* h;
    fmi2InstantiateTYPE* instantiate;
    fmi2SetupExperimentTYPE* setup;
    fmi2EnterInitializationModeTYPE* enter;
    fmi2ExitInitializationModeTYPE* exit_;
    fmi2DoStepTYPE* step;
    fmi2GetRealTYPE* get;
    fmi2SetRealTYPE* set;
    fmi2SetIntegerTYPE* seti;
    fmi2FreeInstanceTYPE* free_;
    fmi2Component c;
} F;

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String cat, fmi2String m, ...)
{
    (void)e; (void)cat;
    fprintf(stderr, "[%s %d] %s\n", n, (int)s, m);
}

static F load(const char* dir, const char* ident, const char* guid)
{
    char path[4096];
    F f;
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, ident);
    f.h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f.h) { fprintf(stderr, "%s\n", dlerror()); exit(2); }
    f.instantiate = (fmi2InstantiateTYPE*)dlsym(f.h, "fmi2Instantiate");
    f.setup = (fmi2SetupExperimentTYPE*)dlsym(f.h, "fmi2SetupExperiment");
    f.enter = (fmi2EnterInitializationModeTYPE*)dlsym(f.h, "fmi2EnterInitializationMode");
    f.exit_ = (fmi2ExitInitializationModeTYPE*)dlsym(f.h, "fmi2ExitInitializationMode");
    f.step = (fmi2DoStepTYPE*)dlsym(f.h, "fmi2DoStep");
    f.get = (fmi2GetRealTYPE*)dlsym(f.h, "fmi2GetReal");
    f.set = (fmi2SetRealTYPE*)dlsym(f.h, "fmi2SetReal");
    f.seti = (fmi2SetIntegerTYPE*)dlsym(f.h, "fmi2SetInteger");
    f.free_ = (fmi2FreeInstanceTYPE*)dlsym(f.h, "fmi2FreeInstance");
    static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    snprintf(path, sizeof path, "file://%s/resources", dir);
    f.c = f.instantiate(ident, fmi2CoSimulation, guid, path, &cb, fmi2False, fmi2False);
    if (!f.c) { fprintf(stderr, "instantiate %s failed\n", ident); exit(2); }
    return f;
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char** argv)
{
    if (argc != 14) { fprintf(stderr, "usage: see the header of closed_loop_host.c\n"); return 2; }
    F plant = load(argv[1], "IPMC_native", argv[2]), mpc = load(argv[3], "IPMC_MPC", argv[4]);
    double stop = atof(argv[5]), h = 1e-3;
    fmi2ValueReference vV = atoi(argv[6]), vY = atoi(argv[7]), vS = atoi(argv[8]), vR = atoi(argv[9]);
    fmi2ValueReference mY = atoi(argv[10]), mS = atoi(argv[11]), mU = atoi(argv[12]), mSc = atoi(argv[13]);
    double R = 10.0;
    fmi2Integer sine = 2;
    plant.setup(plant.c, fmi2False, 0.0, 0.0, fmi2True, stop);
    plant.enter(plant.c);
    plant.set(plant.c, &vR, 1, &R);
    plant.exit_(plant.c);
    mpc.setup(mpc.c, fmi2False, 0.0, 0.0, fmi2True, stop);
    mpc.enter(mpc.c);
    mpc.seti(mpc.c, &mSc, 1, &sine);
    mpc.exit_(mpc.c);
    long n = (long)(stop / h + 0.5), samples = 0;
    double* dt = malloc(sizeof(double) * (size_t)(n / 10 + 1));
    double y = 0.0, vs = 0.0, u = 0.0, t0 = now();
    for (long k = 0; k < n; ++k) {
        double t = k * h;
        if (k % 10 == 0) { /* the controller's sample: measure its step alone */
            mpc.set(mpc.c, &mY, 1, &y);
            mpc.set(mpc.c, &mS, 1, &vs);
            double a = now();
            if (mpc.step(mpc.c, t, h, fmi2True) != fmi2OK) return 3;
            dt[samples++] = now() - a;
            mpc.get(mpc.c, &mU, 1, &u);
        } else if (mpc.step(mpc.c, t, h, fmi2True) != fmi2OK) {
            return 3;
        }
        plant.set(plant.c, &vV, 1, &u);
        if (plant.step(plant.c, t, h, fmi2True) != fmi2OK) return 3;
        plant.get(plant.c, &vY, 1, &y);
        plant.get(plant.c, &vS, 1, &vs);
    }
    double wall = now() - t0;
    for (long k = 0; k < samples; ++k) printf("%.0f\n", dt[k] * 1e9);
    printf("total_s %.6f simulated_s %.3f samples %ld y_end %.9e\n", wall, stop, samples, y);
    mpc.free_(mpc.c);
    plant.free_(plant.c);
    return 0;
}
