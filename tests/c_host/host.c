/* A minimal FMI 2.0 co-simulation host that is not Python: loads
 * <fmu_dir>/binaries/linux64/<id>.so (or, built with MinGW for Windows, binaries/win64/<id>.dll),
 * instantiates, steps and prints outputs.
 * usage: host FMU_DIR ID GUID VR_IN VALUE DT STEPS VR_OUT [VR_OUT...]
 * prints one line per 1/10 of the run: t out1 out2 ..., then "ns_per_step N".
 * HOST_READ_EVERY_STEP=1 in the environment reads the outputs after every step (recording cost).
 * HOST_PRINT_MAPS=name prints (stderr) the mapped files whose path contains name, at the end.
 * HOST_CYCLES=N first runs N instantiate .. free cycles and prints the RSS growth after the first 50.
 * HOST_FMU_TYPE, HOST_INSTANCE_NAME: see the main fmi2Instantiate below. */
#define _GNU_SOURCE
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#ifdef _WIN32
#include <windows.h>
#define dlsym(h, name) ((void*)GetProcAddress((HMODULE)(h), name))
#ifndef PLATFORM
#define PLATFORM "win64"
#endif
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
#define PLATFORM "linux64"
#endif
#define LIBEXT ".so"
static double now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e9 + t.tv_nsec;
}
#endif

static long rss_kb(void) /* resident set size, from /proc (0 where there is none) */
{
    long kb = 0;
    FILE* f = fopen("/proc/self/status", "r");
    if (!f) return 0;
    char line[256];
    while (fgets(line, sizeof line, f))
        if (strncmp(line, "VmRSS:", 6) == 0) kb = atol(line + 6);
    fclose(f);
    return kb;
}

typedef void* fmi2Component;
typedef int fmi2Status;
typedef void (*logger_t)(void*, const char*, int, const char*, const char*, ...);
typedef struct {
    logger_t logger;
    void* (*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void*);
    void (*stepFinished)(void*, int);
    void* env;
} callbacks_t;

static void logger(void* env, const char* name, int status, const char* cat, const char* msg, ...)
{
    va_list ap;
    (void)env;
    va_start(ap, msg);
    fprintf(stderr, "[%s:%d:%s] ", name, status, cat);
    vfprintf(stderr, msg, ap);
    fputc('\n', stderr);
    va_end(ap);
}

typedef fmi2Component (*fmi2Instantiate_t)(const char*, int, const char*, const char*, const callbacks_t*, int, int);
typedef fmi2Status (*fmi2SetupExperiment_t)(fmi2Component, int, double, double, int, double);
typedef fmi2Status (*fmi2EnterInitializationMode_t)(fmi2Component);
typedef fmi2Status (*fmi2ExitInitializationMode_t)(fmi2Component);
typedef fmi2Status (*fmi2SetReal_t)(fmi2Component, const unsigned*, size_t, const double*);
typedef fmi2Status (*fmi2GetReal_t)(fmi2Component, const unsigned*, size_t, double*);
typedef fmi2Status (*fmi2DoStep_t)(fmi2Component, double, double, int);
typedef fmi2Status (*fmi2Terminate_t)(fmi2Component);
typedef void (*fmi2FreeInstance_t)(fmi2Component);

typedef struct {
    fmi2Instantiate_t fmi2Instantiate;
    fmi2SetupExperiment_t fmi2SetupExperiment;
    fmi2EnterInitializationMode_t fmi2EnterInitializationMode;
    fmi2ExitInitializationMode_t fmi2ExitInitializationMode;
    fmi2SetReal_t fmi2SetReal;
    fmi2GetReal_t fmi2GetReal;
    fmi2DoStep_t fmi2DoStep;
    fmi2Terminate_t fmi2Terminate;
    fmi2FreeInstance_t fmi2FreeInstance;
} Api;

#define LOAD(name) \
    api->name = (name##_t)dlsym(h, #name); \
    if (!api->name) { fprintf(stderr, "missing %s\n", #name); return 0; }

static int load_api(void* h, Api* api) /* 0 (with a message) if a function is missing */
{
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2SetReal) LOAD(fmi2GetReal) LOAD(fmi2DoStep)
    LOAD(fmi2Terminate) LOAD(fmi2FreeInstance)
    return 1;
}

/* HOST_CYCLES=N: instantiate/initialise/step/terminate/free N times, printing the RSS growth after the first 50;
 * 0 or the host's exit status */
static int run_cycles(const Api* f, const char* guid, const char* uri, const callbacks_t* cb)
{
    const char* cycles_env = getenv("HOST_CYCLES");
    long cycles = cycles_env ? atol(cycles_env) : 0;
    long rss_after_warmup = 0;
    for (long n = 0; n < cycles; ++n) {
        fmi2Component k = f->fmi2Instantiate("cycle", 1, guid, uri, cb, 0, 0);
        if (!k) { fprintf(stderr, "instantiate failed in cycle %ld\n", n); return 4; }
        if (f->fmi2SetupExperiment(k, 0, 0.0, 0.0, 0, 0.0) > 1 || f->fmi2EnterInitializationMode(k) > 1 ||
            f->fmi2ExitInitializationMode(k) > 1 || f->fmi2DoStep(k, 0.0, 1e-3, 1) > 1 || f->fmi2Terminate(k) > 1) {
            fprintf(stderr, "cycle %ld failed\n", n);
            return 5;
        }
        f->fmi2FreeInstance(k);
        if (n == 49 || n == cycles - 1) {
            long rss = rss_kb();
            if (n == 49) rss_after_warmup = rss;
            else printf("rss_kb_growth %ld over %ld cycles\n", rss - rss_after_warmup, cycles - 50);
        }
    }
    return 0;
}

/* HOST_RESOURCE_URI=NULL passes a NULL resourceLocation; HOST_FMU_TYPE=N another fmuType (0: Model Exchange);
 * HOST_INSTANCE_NAME=NULL a NULL instanceName, =BAD one that is not UTF-8 */
static fmi2Component instantiate(const Api* f, const char* guid, const char* uri, const char* given_uri,
                                 const callbacks_t* cb)
{
    const char* type_env = getenv("HOST_FMU_TYPE");
    const char* name_env = getenv("HOST_INSTANCE_NAME");
    const char* name = !name_env ? "chost" : strcmp(name_env, "NULL") == 0 ? NULL
                     : strcmp(name_env, "BAD") == 0 ? "bad\xff\xfe\xc0name" : name_env;
    return f->fmi2Instantiate(name, type_env ? atoi(type_env) : 1, guid,
                              (given_uri && strcmp(given_uri, "NULL") == 0) ? NULL : uri, cb, 0, 0);
}

/* steps of dt, the outputs printed ten times; HOST_READ_EVERY_STEP=1 reads them after every step; HOST_ALTERNATE=K:
 * blocks of 1000 steps alternate between reading the first K outputs and reading all of them, and
 * ns_per_step_first / ns_per_step_all compare the two in one process, on one trajectory */
static int run_steps(const Api* f, fmi2Component c, double dt, long steps, const unsigned* vr_out, int nout,
                     double* out)
{
    const char* every_step = getenv("HOST_READ_EVERY_STEP");
    int read_all = every_step && every_step[0] == '1';
    const char* alt_env = getenv("HOST_ALTERNATE");
    int alt_k = alt_env ? atoi(alt_env) : 0;
    double block_ns[2] = {0.0, 0.0}, block_t0 = 0.0, t0 = now_ns();
    long block_steps[2] = {0, 0}, every = steps / 10 > 0 ? steps / 10 : 1;
    for (long n = 0; n < steps; ++n) {
        int block = (int)((n / 1000) % 2);
        size_t n_read = (alt_k > 0 && block == 0) ? (size_t)alt_k : (size_t)nout;
        if (alt_k > 0 && n % 1000 == 0) block_t0 = now_ns();
        fmi2Status st = f->fmi2DoStep(c, n * dt, dt, 1);
        if (st > 1) { fprintf(stderr, "fmi2DoStep returned %d at step %ld\n", st, n); return 6; }
        if ((read_all || alt_k > 0) && f->fmi2GetReal(c, vr_out, n_read, out) > 1) {
            fprintf(stderr, "fmi2GetReal failed\n");
            return 7;
        }
        if (alt_k > 0 && (n % 1000 == 999 || n == steps - 1)) {
            block_ns[block] += now_ns() - block_t0;
            block_steps[block] += n % 1000 + 1;
        }
        if ((n + 1) % every == 0) {
            f->fmi2GetReal(c, vr_out, nout, out);
            printf("%.17g", (n + 1) * dt);
            for (int k = 0; k < nout; ++k) printf(" %.17g", out[k]);
            printf("\n");
        }
    }
    printf("ns_per_step %.1f\n", (now_ns() - t0) / (double)steps);
    if (alt_k > 0 && block_steps[0] > 0 && block_steps[1] > 0)
        printf("ns_per_step_first %.2f\nns_per_step_all %.2f\n", block_ns[0] / block_steps[0], block_ns[1] / block_steps[1]);
    return 0;
}

static void print_maps(void) /* HOST_PRINT_MAPS=name: which files of that name the process has mapped */
{
    const char* maps_of = getenv("HOST_PRINT_MAPS");
    FILE* maps = maps_of ? fopen("/proc/self/maps", "r") : NULL;
    if (!maps) return;
    char line[4600];
    while (fgets(line, sizeof line, maps))
        if (strstr(line, maps_of)) fprintf(stderr, "mapped %s", strchr(line, '/') ? strchr(line, '/') : line);
    fclose(maps);
}

int main(int argc, char** argv)
{
    if (argc < 9) { fprintf(stderr, "usage: host FMU_DIR ID GUID VR_IN VALUE DT STEPS VR_OUT...\n"); return 2; }
    char lib[4096], uri[4200];
    snprintf(lib, sizeof lib, "%s/binaries/" PLATFORM "/%s" LIBEXT, argv[1], argv[2]);
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
    const char* given_uri = getenv("HOST_RESOURCE_URI"); /* a host's own spelling, e.g. percent-encoded */
    if (given_uri) snprintf(uri, sizeof uri, "%s", given_uri);
#ifdef _WIN32
    void* h = (void*)LoadLibraryA(lib);
    if (!h) { fprintf(stderr, "LoadLibrary failed: %s (error %lu)\n", lib, (unsigned long)GetLastError()); return 3; }
#else
    void* h = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!h) { fprintf(stderr, "dlopen failed: %s\n", dlerror()); return 3; }
#endif
    Api f;
    if (!load_api(h, &f)) return 2;
    callbacks_t cb = {logger, calloc, free, NULL, NULL};
    int rc = run_cycles(&f, argv[3], uri, &cb);
    if (rc) return rc;
    fmi2Component c = instantiate(&f, argv[3], uri, given_uri, &cb);
    if (!c) { fprintf(stderr, "instantiate failed\n"); return 4; }
    unsigned vr_in = (unsigned)atoi(argv[4]);
    double value = atof(argv[5]), dt = atof(argv[6]);
    int nout = argc - 8;
    unsigned* vr_out = malloc(sizeof(unsigned) * nout);
    double* out = malloc(sizeof(double) * nout);
    for (int k = 0; k < nout; ++k) vr_out[k] = (unsigned)atoi(argv[8 + k]);
    if (f.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) > 1 || f.fmi2EnterInitializationMode(c) > 1 ||
        f.fmi2SetReal(c, &vr_in, 1, &value) > 1 || f.fmi2ExitInitializationMode(c) > 1) {
        fprintf(stderr, "initialisation failed\n");
        return 5;
    }
    rc = run_steps(&f, c, dt, atol(argv[7]), vr_out, nout, out);
    if (rc) return rc;
    print_maps();
    f.fmi2Terminate(c);
    f.fmi2FreeInstance(c);
    return 0;
}
