/* A minimal FMI 3.0 co-simulation host that is not Python, the FMI 3.0 twin of host.c: loads
 * <fmu_dir>/binaries/<PLATFORM>/<id>.so (or, built with MinGW, x86_64-windows/<id>.dll), instantiates, steps with one Float64 input held and prints outputs.
 * usage: host3 FMU_DIR ID TOKEN VR_IN VALUE DT STEPS VR_OUT [VR_OUT...]   (scalar Float64 outputs)
 * prints one line per 1/10 of the run: t out1 out2 ..., then "ns_per_step N". */
#define _GNU_SOURCE
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#ifdef _WIN32 /* built with MinGW-w64: binaries/x86_64-windows/<id>.dll */
#include <windows.h>
#define dlsym(h, name) ((void*)GetProcAddress((HMODULE)(h), name))
#define PLATFORM "x86_64-windows"
#define LIBEXT ".dll"
static double now_ns(void)
{
    LARGE_INTEGER f, c;
    QueryPerformanceFrequency(&f);
    QueryPerformanceCounter(&c);
    return (double)c.QuadPart * 1e9 / (double)f.QuadPart;
}
#else
#include <dlfcn.h>
#ifndef PLATFORM /* -DPLATFORM=\"aarch64-linux\" for that build */
#define PLATFORM "x86_64-linux"
#endif
#define LIBEXT ".so"
static double now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e9 + t.tv_nsec;
}
#endif

typedef void* inst_t;
typedef void (*log_t)(void*, int, const char*, const char*);
typedef inst_t (*instantiate_t)(const char*, const char*, const char*, bool, bool, bool, bool, const unsigned*, size_t,
                                void*, log_t, void*);
typedef int (*enter_init_t)(inst_t, bool, double, double, bool, double);
typedef int (*plain_t)(inst_t);
typedef int (*set_t)(inst_t, const unsigned*, size_t, const double*, size_t);
typedef int (*get_t)(inst_t, const unsigned*, size_t, double*, size_t);
typedef int (*step_t)(inst_t, double, double, bool, bool*, bool*, bool*, double*);
typedef void (*free_t)(inst_t);

static void logger(void* env, int status, const char* cat, const char* msg)
{
    (void)env;
    fprintf(stderr, "[%d:%s] %s\n", status, cat, msg);
}

#define LOAD(var, type, name) \
    type var = (type)dlsym(h, name); \
    if (!var) { fprintf(stderr, "missing %s\n", name); return 2; }

int main(int argc, char** argv)
{
    if (argc < 9) { fprintf(stderr, "usage: host3 FMU_DIR ID TOKEN VR_IN VALUE DT STEPS VR_OUT...\n"); return 2; }
    char lib[4096], res[4200];
    snprintf(lib, sizeof lib, "%s/binaries/" PLATFORM "/%s" LIBEXT, argv[1], argv[2]);
    snprintf(res, sizeof res, "%s/resources/", argv[1]);
#ifdef _WIN32
    void* h = (void*)LoadLibraryA(lib);
    if (!h) { fprintf(stderr, "LoadLibrary failed: %s (error %lu)\n", lib, (unsigned long)GetLastError()); return 3; }
#else
    void* h = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!h) { fprintf(stderr, "dlopen failed: %s\n", dlerror()); return 3; }
#endif
    LOAD(instantiate, instantiate_t, "fmi3InstantiateCoSimulation")
    LOAD(enter_init, enter_init_t, "fmi3EnterInitializationMode")
    LOAD(exit_init, plain_t, "fmi3ExitInitializationMode")
    LOAD(set, set_t, "fmi3SetFloat64")
    LOAD(get, get_t, "fmi3GetFloat64")
    LOAD(step, step_t, "fmi3DoStep")
    LOAD(terminate, plain_t, "fmi3Terminate")
    LOAD(free_instance, free_t, "fmi3FreeInstance")
    inst_t c = instantiate("chost", argv[3], res, false, false, false, false, NULL, 0, NULL, logger, NULL);
    if (!c) { fprintf(stderr, "instantiate failed\n"); return 4; }
    unsigned vr_in = (unsigned)atoi(argv[4]);
    double value = atof(argv[5]), dt = atof(argv[6]);
    long steps = atol(argv[7]);
    int nout = argc - 8;
    unsigned* vr_out = malloc(sizeof(unsigned) * nout);
    double* out = malloc(sizeof(double) * nout);
    for (int k = 0; k < nout; ++k) vr_out[k] = (unsigned)atoi(argv[8 + k]);
    if (enter_init(c, false, 0.0, 0.0, false, 0.0) > 1 || set(c, &vr_in, 1, &value, 1) > 1 || exit_init(c) > 1) {
        fprintf(stderr, "initialisation failed\n");
        return 5;
    }
    double t0 = now_ns();
    long every = steps / 10 > 0 ? steps / 10 : 1;
    for (long n = 0; n < steps; ++n) {
        bool event, stop, early;
        double last;
        int st = step(c, n * dt, dt, true, &event, &stop, &early, &last);
        if (st > 1) { fprintf(stderr, "fmi3DoStep returned %d at step %ld\n", st, n); return 6; }
        if ((n + 1) % every == 0) {
            if (get(c, vr_out, nout, out, nout) > 1) { fprintf(stderr, "fmi3GetFloat64 failed\n"); return 7; }
            printf("%.17g", (n + 1) * dt);
            for (int k = 0; k < nout; ++k) printf(" %.17g", out[k]);
            printf("\n");
        }
    }
    printf("ns_per_step %.1f\n", (now_ns() - t0) / (double)steps);
    terminate(c);
    free_instance(c);
    return 0;
}
