/* An FMI 2.0 co-simulation host that loads several FMUs into one process, as a C tool with many FMUs does.
 * usage: shared_host MODE STEPS DT SPEC [SPEC...]   with SPEC = FMU_DIR,ID,GUID,VR_IN,VALUE,VR_OUT
 *   MODE seq:  each FMU in turn: load, instantiate, run STEPS steps of DT, free, unload
 *   MODE sim:  every FMU loaded and instantiated first, then stepped in turn, then all freed
 *   MODE threads:N  N threads instantiate the first SPEC at the same moment (a barrier), run, free
 * prints one line per instance: "k VALUE" with the output after the last step (%.17g), or "k FAILED what".
 * Exit status 0 when every instance ran. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void* fmi2Component;
typedef int fmi2Status;
typedef void (*logger_t)(void*, const char*, int, const char*, const char*, ...);
typedef struct {
    logger_t logger;
    void* (*alloc)(size_t, size_t);
    void (*free)(void*);
    void* step_finished;
    void* env;
} Callbacks;
typedef fmi2Component (*inst_t)(const char*, int, const char*, const char*, const Callbacks*, int, int);
typedef fmi2Status (*setup_t)(fmi2Component, int, double, double, int, double);
typedef fmi2Status (*plain_t)(fmi2Component);
typedef fmi2Status (*reals_t)(fmi2Component, const unsigned*, size_t, double*);
typedef fmi2Status (*setreals_t)(fmi2Component, const unsigned*, size_t, const double*);
typedef fmi2Status (*step_t)(fmi2Component, double, double, int);
typedef void (*free_t)(fmi2Component);

typedef struct {
    char dir[2048], id[256], guid[256];
    unsigned vr_in, vr_out;
    double value;
} Spec;

typedef struct {
    void* lib;
    inst_t inst;
    setup_t setup;
    plain_t enter, leave;
    setreals_t set;
    reals_t get;
    step_t step;
    free_t release;
    fmi2Component c;
} Fmu;

static void logger(void* env, const char* name, int status, const char* category, const char* fmt, ...)
{
    (void)env;
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "[%s %d %s] ", name, status, category);
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}
static const Callbacks CALLBACKS = {logger, calloc, free, NULL, NULL};

static int parse(const char* text, Spec* s)
{
    char buf[3000];
    snprintf(buf, sizeof buf, "%s", text);
    char* f[6];
    char* save = NULL;
    for (int k = 0; k < 6; ++k)
        if ((f[k] = strtok_r(k == 0 ? buf : NULL, ",", &save)) == NULL) return 0;
    snprintf(s->dir, sizeof s->dir, "%s", f[0]);
    snprintf(s->id, sizeof s->id, "%s", f[1]);
    snprintf(s->guid, sizeof s->guid, "%s", f[2]);
    s->vr_in = (unsigned)strtoul(f[3], NULL, 10);
    s->value = strtod(f[4], NULL);
    s->vr_out = (unsigned)strtoul(f[5], NULL, 10);
    return 1;
}

/* the FMU's library and functions: 1, or 0 after saying why */
static int load(const Spec* s, Fmu* m)
{
    char path[2600];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", s->dir, s->id);
    memset(m, 0, sizeof *m);
    m->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (m->lib == NULL) {
        fprintf(stderr, "cannot load %s: %s\n", path, dlerror());
        return 0;
    }
    *(void**)&m->inst = dlsym(m->lib, "fmi2Instantiate");
    *(void**)&m->setup = dlsym(m->lib, "fmi2SetupExperiment");
    *(void**)&m->enter = dlsym(m->lib, "fmi2EnterInitializationMode");
    *(void**)&m->leave = dlsym(m->lib, "fmi2ExitInitializationMode");
    *(void**)&m->set = dlsym(m->lib, "fmi2SetReal");
    *(void**)&m->get = dlsym(m->lib, "fmi2GetReal");
    *(void**)&m->step = dlsym(m->lib, "fmi2DoStep");
    *(void**)&m->release = dlsym(m->lib, "fmi2FreeInstance");
    return m->inst && m->setup && m->enter && m->leave && m->set && m->get && m->step && m->release;
}

static int start(const Spec* s, Fmu* m, const char* name)
{
    char uri[2600];
    snprintf(uri, sizeof uri, "file://%s/resources", s->dir);
    m->c = m->inst(name, 1 /* fmi2CoSimulation */, s->guid, uri, &CALLBACKS, 0, 0);
    return m->c != NULL && m->setup(m->c, 0, 0.0, 0.0, 0, 0.0) == 0 && m->enter(m->c) == 0 && m->leave(m->c) == 0;
}

static int advance(const Spec* s, Fmu* m, int steps, double dt, double* out)
{
    for (int k = 0; k < steps; ++k) {
        if (m->set(m->c, &s->vr_in, 1, &s->value) != 0) return 0;
        if (m->step(m->c, k * dt, dt, 1) != 0) return 0;
    }
    return m->get(m->c, &s->vr_out, 1, out) == 0;
}

static void finish(Fmu* m)
{
    if (m->c) m->release(m->c);
    m->c = NULL;
    dlclose(m->lib);
}

typedef struct {
    const Spec* spec;
    int steps, index, ok;
    double dt, out;
    pthread_barrier_t* barrier;
} Job;

static void* threaded(void* arg)
{
    Job* j = (Job*)arg;
    Fmu m;
    char name[64];
    snprintf(name, sizeof name, "thread%d", j->index);
    if (!load(j->spec, &m)) return NULL;
    pthread_barrier_wait(j->barrier);
    j->ok = start(j->spec, &m, name) && advance(j->spec, &m, j->steps, j->dt, &j->out);
    finish(&m);
    return NULL;
}

static int run_threads(const Spec* s, int n, int steps, double dt)
{
    pthread_t t[64];
    Job jobs[64];
    pthread_barrier_t barrier;
    if (n < 1 || n > 64) return 2;
    pthread_barrier_init(&barrier, NULL, (unsigned)n);
    for (int k = 0; k < n; ++k) {
        jobs[k] = (Job){s, steps, k, 0, dt, 0.0, &barrier};
        pthread_create(&t[k], NULL, threaded, &jobs[k]);
    }
    int bad = 0;
    for (int k = 0; k < n; ++k) {
        pthread_join(t[k], NULL);
        if (jobs[k].ok) printf("%d %.17g\n", k, jobs[k].out);
        else printf("%d FAILED\n", k), bad = 1;
    }
    pthread_barrier_destroy(&barrier);
    return bad;
}

static int run_many(const char* mode, const Spec* s, int n, int steps, double dt)
{
    Fmu m[16];
    double out[16];
    int bad = 0, together = strcmp(mode, "sim") == 0;
    for (int k = 0; k < n; ++k) {
        char name[32];
        snprintf(name, sizeof name, "fmu%d", k);
        int ok = load(&s[k], &m[k]) && start(&s[k], &m[k], name);
        if (ok && !together) ok = advance(&s[k], &m[k], steps, dt, &out[k]);
        if (!together && m[k].lib) finish(&m[k]);
        if (!ok) printf("%d FAILED\n", k), bad = 1;
        else if (!together) printf("%d %.17g\n", k, out[k]);
        if (!ok) return 1;
    }
    if (!together) return bad;
    for (int step = 0; step < steps; ++step)
        for (int k = 0; k < n; ++k)
            if (m[k].set(m[k].c, &s[k].vr_in, 1, &s[k].value) != 0 || m[k].step(m[k].c, step * dt, dt, 1) != 0)
                return printf("%d FAILED at step %d\n", k, step), 1;
    for (int k = 0; k < n; ++k) {
        if (m[k].get(m[k].c, &s[k].vr_out, 1, &out[k]) != 0) printf("%d FAILED\n", k), bad = 1;
        else printf("%d %.17g\n", k, out[k]);
    }
    for (int k = 0; k < n; ++k) finish(&m[k]);
    return bad;
}

int main(int argc, char** argv)
{
    if (argc < 5) {
        fprintf(stderr, "usage: shared_host seq|sim|threads:N STEPS DT FMU_DIR,ID,GUID,VR_IN,VALUE,VR_OUT ...\n");
        return 2;
    }
    Spec specs[16];
    int n = argc - 4;
    if (n > 16) return 2;
    for (int k = 0; k < n; ++k)
        if (!parse(argv[4 + k], &specs[k])) return fprintf(stderr, "bad spec %s\n", argv[4 + k]), 2;
    int steps = atoi(argv[2]);
    double dt = strtod(argv[3], NULL);
    if (strncmp(argv[1], "threads:", 8) == 0) return run_threads(&specs[0], atoi(argv[1] + 8), steps, dt);
    return run_many(argv[1], specs, n, steps, dt);
}
