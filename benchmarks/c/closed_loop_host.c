/* A C master for benchmarks/bench_controller.py: FMI 2.0 co-simulation FMUs stepped Gauss-Seidel at 1 ms, in the
 * order given, each one's connected inputs set from the newest outputs before it steps (the master of
 * `ipmc control`).  For the bench: IPMC_MPC, VoltageDriver_native, IPMC_native, LaserSensor_native.
 *
 * usage: closed_loop_host SECONDS SAMPLE_STEPS N_FMUS {DIR IDENT GUID N_STARTS {VR R|I VALUE}...}...
 *                         N_LINKS {SRC VR DST VR}... TIMED REC REC_VR
 * Prints per controller sample (every SAMPLE_STEPS steps) "sample <ns of TIMED's sampling fmi2DoStep> <ns of the
 * whole sample's steps>", per step "y <REC's REC_VR>", and at the end "total_s <wall> simulated_s <s>".
 */
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

#define MAX_FMUS 8
#define MAX_LINKS 16

typedef struct {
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

static void* sym(void* h, const char* name)
{
    void* p = dlsym(h, name);
    if (!p) { fprintf(stderr, "missing %s\n", name); exit(2); }
    return p;
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int g_argc, g_arg = 1;
static char** g_argv;

static const char* next_arg(void) /* the next command-line argument; the usage and exit 2 when there is none */
{
    if (g_arg < g_argc) return g_argv[g_arg++];
    fprintf(stderr, "usage: see closed_loop_host.c\n");
    exit(2);
}

static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};

/* DIR IDENT GUID N_STARTS {VR R|I VALUE}...: load, instantiate, set the starts and initialise one FMU (0 on success) */
static int load_fmu(F* f, double stop)
{
    const char *dir = next_arg(), *ident = next_arg(), *guid = next_arg();
    char path[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, ident);
    void* lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    fmi2InstantiateTYPE* inst = (fmi2InstantiateTYPE*)sym(lib, "fmi2Instantiate");
    f->step = (fmi2DoStepTYPE*)sym(lib, "fmi2DoStep");
    f->get = (fmi2GetRealTYPE*)sym(lib, "fmi2GetReal");
    f->set = (fmi2SetRealTYPE*)sym(lib, "fmi2SetReal");
    f->seti = (fmi2SetIntegerTYPE*)sym(lib, "fmi2SetInteger");
    f->free_ = (fmi2FreeInstanceTYPE*)sym(lib, "fmi2FreeInstance");
    snprintf(path, sizeof path, "file://%s/resources", dir);
    f->c = inst(ident, fmi2CoSimulation, guid, path, &cb, fmi2False, fmi2False);
    if (!f->c) { fprintf(stderr, "instantiate %s failed\n", ident); return 2; }
    ((fmi2SetupExperimentTYPE*)sym(lib, "fmi2SetupExperiment"))(f->c, fmi2False, 0.0, 0.0, fmi2True, stop);
    ((fmi2EnterInitializationModeTYPE*)sym(lib, "fmi2EnterInitializationMode"))(f->c);
    for (int s = atoi(next_arg()); s > 0; --s) {
        fmi2ValueReference vr = (fmi2ValueReference)atoi(next_arg());
        const char* type = next_arg();
        double value = atof(next_arg());
        fmi2Integer iv = (fmi2Integer)value;
        fmi2Status st = type[0] == 'I' ? f->seti(f->c, &vr, 1, &iv) : f->set(f->c, &vr, 1, &value);
        if (st != fmi2OK) return 3;
    }
    if (((fmi2ExitInitializationModeTYPE*)sym(lib, "fmi2ExitInitializationMode"))(f->c) != fmi2OK) return 3;
    return 0;
}

typedef struct {
    int n, src[MAX_LINKS], dst[MAX_LINKS];
    fmi2ValueReference svr[MAX_LINKS], dvr[MAX_LINKS];
} Links;

/* n steps of h, Gauss-Seidel: the times of TIMED's sampling steps and of each sample's steps, REC's REC_VR */
static int run(F* f, int n_fmus, const Links* L, double h, long n, int every, int timed, int rec,
               fmi2ValueReference rec_vr, double* ctl_s, double* loop_s, double* ys)
{
    double block = now();
    for (long k = 0; k < n; ++k) {
        double t = k * h;
        for (int j = 0; j < n_fmus; ++j) {
            for (int l = 0; l < L->n; ++l)
                if (L->dst[l] == j) {
                    double x;
                    f[L->src[l]].get(f[L->src[l]].c, &L->svr[l], 1, &x);
                    f[j].set(f[j].c, &L->dvr[l], 1, &x);
                }
            double a0 = now();
            if (f[j].step(f[j].c, t, h, fmi2True) != fmi2OK) return 3;
            if (j == timed && k % every == 0) ctl_s[k / every] = now() - a0;
        }
        f[rec].get(f[rec].c, &rec_vr, 1, &ys[k]);
        if ((k + 1) % every == 0 || k + 1 == n) {
            double e = now();
            loop_s[k / every] = e - block;
            block = e;
        }
    }
    return 0;
}

int main(int argc, char** argv)
{
    g_argc = argc;
    g_argv = argv;
    double stop = atof(next_arg()), h = 1e-3;
    int every = atoi(next_arg()), n_fmus = atoi(next_arg());
    if (n_fmus < 1 || n_fmus > MAX_FMUS || every < 1) return 2;
    F f[MAX_FMUS];
    for (int j = 0; j < n_fmus; ++j) {
        int rc = load_fmu(&f[j], stop);
        if (rc) return rc;
    }
    Links L;
    L.n = atoi(next_arg());
    if (L.n < 0 || L.n > MAX_LINKS) return 2;
    for (int l = 0; l < L.n; ++l) {
        L.src[l] = atoi(next_arg()); L.svr[l] = (fmi2ValueReference)atoi(next_arg());
        L.dst[l] = atoi(next_arg()); L.dvr[l] = (fmi2ValueReference)atoi(next_arg());
    }
    int timed = atoi(next_arg()), rec = atoi(next_arg());
    fmi2ValueReference rec_vr = (fmi2ValueReference)atoi(next_arg());
    long n = (long)(stop / h + 0.5), n_samples = (n + every - 1) / every;
    double *ctl_s = malloc(sizeof(double) * (size_t)n_samples), *loop_s = malloc(sizeof(double) * (size_t)n_samples);
    double* ys = malloc(sizeof(double) * (size_t)n);
    double t0 = now();
    int rc = run(f, n_fmus, &L, h, n, every, timed, rec, rec_vr, ctl_s, loop_s, ys);
    if (rc) return rc;
    double wall = now() - t0;
    for (long s = 0; s < n_samples; ++s) printf("sample %.0f %.0f\n", ctl_s[s] * 1e9, loop_s[s] * 1e9);
    for (long k = 0; k < n; ++k) printf("y %.17g\n", ys[k]);
    printf("total_s %.6f simulated_s %.3f\n", wall, stop);
    for (int j = 0; j < n_fmus; ++j) f[j].free_(f[j].c);
    return 0;
}
