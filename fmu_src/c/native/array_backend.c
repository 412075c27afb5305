/* The back end of the bench and controller FMUs on the one front (fmi2_backend.h): a model on a value array.
 *
 * IPMC_MPC.fmu, VoltageDriver_native.fmu and LaserSensor_native.fmu are C that computes on an array of every
 * variable by value reference (native/fmi2_cs_backend.h: backend_init, backend_step); this file keeps that array
 * and the model's bytes, checks every parameter against its range at the end of initialisation (the ranges are
 * in fmi2_cs_vars.h, which fmu_src/build/front_tables.py writes from the FMU's variable list), and copies FMU states.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_backend.h"
#include "fmi2_cs_backend.h"
#include "fmi2_cs_vars.h"

#define STATE_MAGIC 0x43535354u

typedef struct {
    uint32_t magic;
    int32_t mode;      /* the front's mode and time when the state was taken */
    double t;
    double v[N_VARS];  /* every variable by value reference */
    double backend[];  /* the model's bytes (backend_size()), double-aligned */
} State;

typedef struct {
    Front* front;
    State* s;
} Array;

static size_t state_size(void) { return sizeof(State) + backend_size(); }

static void defaults(State* s)
{
    memset(s, 0, state_size());
    s->magic = STATE_MAGIC;
    memcpy(s->v, VAR_START, sizeof s->v);
}

void* be_new(Front* f, const char* resources, const char* instance_name, int visible)
{
    (void)resources; (void)instance_name; (void)visible;
    const char* why = backend_check();
    if (why) {
        front_log(f, BE_ERROR, NULL, "fmi2Instantiate: %s", why);
        return NULL;
    }
    Array* a = (Array*)calloc(1, sizeof *a);
    State* s = (State*)calloc(1, state_size());
    if (!a || !s) {
        free(a);
        free(s);
        front_log(f, BE_ERROR, NULL, "fmi2Instantiate: out of memory");
        return NULL;
    }
    a->front = f;
    a->s = s;
    defaults(s);
    return a;
}

void be_free(void* b)
{
    Array* a = (Array*)b;
    free(a->s);
    free(a);
}

int be_reset(void* b)
{
    defaults(((Array*)b)->s);
    return BE_OK;
}

int be_setup(void* b, int tol_defined, double tol, double t0, int stop_defined, double t1)
{
    (void)b; (void)tol_defined; (void)tol; (void)t0; (void)stop_defined; (void)t1;
    return BE_OK;
}

int be_enter_init(void* b)
{
    (void)b;
    return BE_OK;
}

int be_terminate(void* b)
{
    (void)b;
    return BE_OK;
}

/* every parameter against its range: 1, or 0 after logging the first one outside */
static int check_parameters(Array* a)
{
    for (int vr = 0; vr < N_VARS; ++vr) {
        double x = a->s->v[vr];
        if (VAR_CAUSALITY[vr] != 'p' || VAR_TYPE[vr] == 'B') continue;
        int below = VAR_LO_OPEN[vr] ? !(x > VAR_LO[vr]) : !(x >= VAR_LO[vr]);
        if (below || !(x <= VAR_HI[vr]) || !isfinite(x)) {
            char hi[32];
            if (isinf(VAR_HI[vr])) snprintf(hi, sizeof hi, "inf)"); else snprintf(hi, sizeof hi, "%g]", VAR_HI[vr]);
            front_log(a->front, BE_ERROR, NULL, "initialisation failed: parameter %s = %g%s%s is outside the allowed "
                      "range %c%g, %s", VAR_NAME[vr], x, VAR_UNITS[vr][0] ? " " : "", VAR_UNITS[vr],
                      VAR_LO_OPEN[vr] ? '(' : '[', VAR_LO[vr], hi);
            return 0;
        }
    }
    return 1;
}

/* a model's answer as a back end's status, its message logged */
static int result(Array* a, int rc, const char* prefix, const char* msg)
{
    if (rc == BACKEND_ERROR) {
        front_log(a->front, BE_ERROR, NULL, "%s%s", prefix, msg);
        return BE_ERROR;
    }
    if (rc == BACKEND_WARNING) {
        front_log(a->front, BE_WARNING, NULL, "%s", msg);
        return BE_WARNING;
    }
    return BE_OK;
}

int be_exit_init(void* b, double t0)
{
    Array* a = (Array*)b;
    if (!check_parameters(a)) return BE_ERROR;
    char msg[512] = "";
    return result(a, backend_init(a->s->backend, a->s->v, t0, msg, sizeof msg), "initialisation failed: ", msg);
}

int be_do_step(void* b, double t, double h)
{
    Array* a = (Array*)b;
    char msg[512] = "", prefix[64];
    int rc = backend_step(a->s->backend, a->s->v, t, h, msg, sizeof msg);
    snprintf(prefix, sizeof prefix, "fmi2DoStep at t = %g s: ", t);
    return result(a, rc, prefix, msg);
}

/* ---------------- values: the array ---------------- */

int be_get_real(void* b, const unsigned vr[], size_t n, double v[])
{
    for (size_t k = 0; k < n; ++k) v[k] = ((Array*)b)->s->v[vr[k]];
    return BE_OK;
}

int be_set_real(void* b, const unsigned vr[], size_t n, const double v[])
{
    for (size_t k = 0; k < n; ++k) ((Array*)b)->s->v[vr[k]] = v[k];
    return BE_OK;
}

int be_get_integer(void* b, const unsigned vr[], size_t n, int v[])
{
    for (size_t k = 0; k < n; ++k) v[k] = (int)((Array*)b)->s->v[vr[k]];
    return BE_OK;
}

int be_set_integer(void* b, const unsigned vr[], size_t n, const int v[])
{
    for (size_t k = 0; k < n; ++k) ((Array*)b)->s->v[vr[k]] = (double)v[k];
    return BE_OK;
}

int be_get_boolean(void* b, const unsigned vr[], size_t n, int v[])
{
    for (size_t k = 0; k < n; ++k) v[k] = ((Array*)b)->s->v[vr[k]] != 0.0;
    return BE_OK;
}

int be_set_boolean(void* b, const unsigned vr[], size_t n, const int v[])
{
    for (size_t k = 0; k < n; ++k) ((Array*)b)->s->v[vr[k]] = v[k] ? 1.0 : 0.0;
    return BE_OK;
}

/* ---------------- FMU states: plain bytes (the model's state has no pointers) ---------------- */

int be_is_state(const void* state) { return state != NULL && ((const State*)state)->magic == STATE_MAGIC; }

int be_get_state(void* b, void** state)
{
    Array* a = (Array*)b;
    State* s = (State*)*state;
    if (s == NULL && (s = (State*)malloc(state_size())) == NULL) {
        front_log(a->front, BE_ERROR, NULL, "fmi2GetFMUstate: out of memory");
        return BE_ERROR;
    }
    memcpy(s, a->s, state_size());
    s->mode = front_mode(a->front);
    s->t = front_time(a->front);
    *state = s;
    return BE_OK;
}

int be_set_state(void* b, const void* state, int* mode, double* time)
{
    Array* a = (Array*)b;
    memcpy(a->s, state, state_size());
    *mode = a->s->mode;
    *time = a->s->t;
    return BE_OK;
}

void be_free_state(void* b, void* state)
{
    (void)b;
    *(volatile uint32_t*)state = 0; /* volatile: not a dead store before free() */
    free(state);
}

static int no_serialisation(void* b, const char* fn)
{
    front_log(((Array*)b)->front, BE_ERROR, NULL, "%s: not supported (canSerializeFMUstate = false)", fn);
    return BE_ERROR;
}

int be_state_size(void* b, const void* state, size_t* size)
{
    (void)state; (void)size;
    return no_serialisation(b, "fmi2SerializedFMUstateSize");
}

int be_serialize(void* b, const void* state, char bytes[], size_t size)
{
    (void)state; (void)bytes; (void)size;
    return no_serialisation(b, "fmi2SerializeFMUstate");
}

int be_deserialize(void* b, const char bytes[], size_t size, void** state)
{
    (void)bytes; (void)size; (void)state;
    return no_serialisation(b, "fmi2DeSerializeFMUstate");
}
