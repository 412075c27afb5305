/* The back end of the Python FMUs on the one front (front/fmi2_backend.h): the slave object in the embedded
 * interpreter (python_slave.c, python_loader.c), and what keeps a host's calls from crossing into Python more
 * than once per step.
 *
 * The exchange block, shared with the slave (GuardedSlave._attach_cell reads its layout from the header):
 * while stepping, fmi2SetReal of inputs only stores them here (`pending`; the slave takes them at the start of
 * its next step, or they are passed on before any other call), and the slave publishes its Real outputs here
 * after every step, initialisation and restored state (`valid`; cleared before every call that can change them).
 * A failure the slave detects inside any call is written into the block's error cell (`flag`): the call is then
 * fmi2Error without one more call into Python.
 *
 * Compile-time definitions (fmu_src/build/python_binary.py): IPMC_ERROR_VR, the value reference of the slave's error flag
 * (Integer), or -1 for none; python_loader.c's.  Tables: python_vars.h (the exchange's and profile's slots).
 */
#define _GNU_SOURCE
#include <dirent.h>
#include <errno.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2_backend.h"
#include "fmi2_vars.h"
#include "python_loader.h"
#include "python_slave.h"

typedef struct {
    char profile_slot; /* 1 + index into the profile computed here, 0 for the others */
    char in_slot;      /* 1 + index into the exchange's inputs (Real inputs), 0 for the others */
    char out_slot;     /* 1 + index into the exchange's outputs (Real outputs the slave publishes), 0 for the others */
} Slots;
#include "python_vars.h"

#define FLAG_ACK 0x1acc /* written by the slave into the error cell when it holds the cell's address */

typedef struct {
    volatile int32_t flag;    /* the slave's error cell: set by GuardedSlave._fail during any call */
    volatile int32_t valid;   /* out[] holds the slave's current outputs */
    volatile int32_t pending; /* in[] holds inputs the slave has not taken yet */
    volatile int32_t hold;    /* set by the slave: its inputs' setters cannot fail, they may be held */
    volatile int32_t mode;    /* set by the slave after fmi2SetFMUstate: the restored state's mode (0..3) */
    int32_t n_in, n_out, off_vr_in, off_vr_out, off_in, off_out; /* the layout, for the slave */
    uint32_t vr_in[PY_N_IN + 1], vr_out[PY_N_OUT + 1];
    double in[PY_N_IN + 1], out[PY_N_OUT + 1];
} Exchange;

typedef struct {
    Front* front;
    PySlave* slave;
    Exchange x;
    int attached; /* the slave writes into x (else the fmu_error variable is polled, no values held) */
} Py;

static void slave_log(void* ctx, int status, const char* category, const char* msg)
{
    front_log((Front*)ctx, status, category, "%s", msg);
}

/* ---------------- instantiation: the resources the slave needs, as Python can read them ---------------- */

/* A folder whose path is not ASCII reaches Python as an ASCII alias: an embedded interpreter in a host left in
 * the C locale cannot encode such a path (its file-system encoding is ASCII), and imports from it fail.  The
 * alias is a symbolic link in a private folder (mkdtemp) made once per process and removed at exit. */
static char alias_root[4096] = "";
static int alias_count = 0;

static int is_ascii(const char* p)
{
    for (; *p; ++p)
        if ((unsigned char)*p >= 128) return 0;
    return 1;
}

static void remove_aliases(void)
{
    DIR* d = opendir(alias_root);
    if (d == NULL) return;
    char path[4400];
    for (struct dirent* e = readdir(d); e != NULL; e = readdir(d)) {
        if (e->d_name[0] == '.') continue;
        snprintf(path, sizeof path, "%s/%s", alias_root, e->d_name);
        unlink(path);
    }
    closedir(d);
    rmdir(alias_root);
}

static int ascii_alias(Front* f, const char* folder, char* alias, size_t size)
{
    if (alias_root[0] == '\0') {
        const char* tmp = getenv("TMPDIR");
        if (tmp == NULL || tmp[0] == '\0' || !is_ascii(tmp)) tmp = "/tmp";
        snprintf(alias_root, sizeof alias_root, "%s/ipmc-fmu-XXXXXX", tmp);
        if (mkdtemp(alias_root) == NULL) {
            front_log(f, BE_ERROR, NULL, "fmi2Instantiate: the FMU's path '%.900s' is not ASCII and no ASCII alias "
                      "could be made in %s (%s)", folder, tmp, strerror(errno));
            alias_root[0] = '\0';
            return 0;
        }
        atexit(remove_aliases);
    }
    /* one alias per folder, named by its hash: every instance of that folder reuses it, so that neither the
     * aliases nor sys.path grow with the number of instances */
    uint64_t h = 1469598103934665603ull;
    for (const unsigned char* b = (const unsigned char*)folder; *b; ++b) h = (h ^ *b) * 1099511628211ull;
    snprintf(alias, size, "%s/resources-%016llx", alias_root, (unsigned long long)h);
    char target[4096];
    ssize_t n = readlink(alias, target, sizeof target - 1);
    if (n >= 0) {
        target[n] = '\0';
        if (strcmp(target, folder) == 0) return 1; /* made by an earlier instance */
        snprintf(alias, size, "%s/resources-%016llx-%d", alias_root, (unsigned long long)h, alias_count++);
    }
    if (symlink(folder, alias) != 0) {
        front_log(f, BE_ERROR, NULL, "fmi2Instantiate: the FMU's path '%.900s' is not ASCII and the alias %.900s "
                  "could not be made (%s)", folder, alias, strerror(errno));
        return 0;
    }
    return 1;
}

/* resources/slavemodule.txt names the slave's module: 1 if it names a module whose .py file is there */
static int slave_module_ok(Front* f, const char* folder)
{
    char path[4200], name[256] = "";
    snprintf(path, sizeof path, "%s/slavemodule.txt", folder);
    FILE* file = fopen(path, "rb");
    size_t n = file ? fread(name, 1, sizeof name - 1, file) : 0;
    if (file) fclose(file);
    name[n] = 0;
    while (n > 0 && (name[n - 1] == '\n' || name[n - 1] == '\r' || name[n - 1] == ' ')) name[--n] = 0;
    int ok = n > 0 && (isalpha((unsigned char)name[0]) || name[0] == '_');
    for (size_t k = 0; ok && k < n; ++k) ok = isalnum((unsigned char)name[k]) || name[k] == '_';
    if (ok) {
        snprintf(path, sizeof path, "%s/%s.py", folder, name);
        file = fopen(path, "rb");
        ok = file != NULL;
        if (file) fclose(file);
    }
    if (!ok)
        front_log(f, BE_ERROR, NULL, "fmi2Instantiate: %s/slavemodule.txt is missing or does not name the slave's "
                  "module (a .py file beside it): the FMU's resources are incomplete or damaged; extract the FMU "
                  "again", folder);
    return ok;
}

/* Hand the slave the address of the exchange (two 32-bit halves through the fmu_error setter). */
static void attach(Py* p)
{
#if IPMC_ERROR_VR >= 0
    Exchange* x = &p->x;
    x->valid = x->pending = x->hold = 0;
    x->n_in = PY_N_IN;
    x->n_out = PY_N_OUT;
    x->off_vr_in = (int32_t)offsetof(Exchange, vr_in);
    x->off_vr_out = (int32_t)offsetof(Exchange, vr_out);
    x->off_in = (int32_t)offsetof(Exchange, in);
    x->off_out = (int32_t)offsetof(Exchange, out);
    for (int k = 0; k < PY_N_IN; ++k) x->vr_in[k] = PY_IN_VRS[k];
    for (int k = 0; k < PY_N_OUT; ++k) x->vr_out[k] = PY_OUT_VRS[k];
    uintptr_t a = (uintptr_t)x;
    unsigned vr[2] = {IPMC_ERROR_VR, IPMC_ERROR_VR};
    int parts[2] = {(int)(uint32_t)(a & 0xffffffffu), (int)(uint32_t)((uint64_t)a >> 32)};
    x->flag = 0;
    pyslave_set_integer(p->slave, vr, 2, parts);
    p->attached = (x->flag == FLAG_ACK);
    x->flag = 0;
#else
    (void)p;
#endif
}

void* be_new(Front* f, const char* resources, const char* instance_name, int visible)
{
    char folder[4096], why[2048];
    snprintf(folder, sizeof folder, "%s", resources);
    if (!slave_module_ok(f, folder)) return NULL;
    if (!is_ascii(folder)) {
        char alias[4096];
        if (!ascii_alias(f, folder, alias, sizeof alias)) return NULL;
        snprintf(folder, sizeof folder, "%s", alias);
    }
    if (python_runtime(why, sizeof why) == NULL) {
        front_log(f, BE_ERROR, NULL, "%s", why);
        return NULL;
    }
    Py* p = (Py*)calloc(1, sizeof *p);
    if (p == NULL) return NULL;
    p->front = f;
    p->slave = pyslave_new(folder, instance_name, visible, slave_log, f, why, sizeof why);
    if (p->slave == NULL) {
        char report[6000];
        python_diagnose(folder, report, sizeof report);
        front_log(f, BE_ERROR, NULL, "fmi2Instantiate: the Python FMU could not be created from '%.1000s' with "
                  "%.600s: %.1500s; %.4000s. Install numpy for that Python, or set IPMC_PYTHON to a Python %s "
                  "interpreter with numpy (.../bin/python3) or its prefix", folder, python_chosen(), why, report,
                  IPMC_PY_VERSION);
        free(p);
        return NULL;
    }
    attach(p);
    python_pin_thread();
    return p;
}

void be_free(void* b)
{
    Py* p = (Py*)b;
    pyslave_free(p->slave);
    free(p);
}

/* ---------------- every call into Python ---------------- */

/* The status of a call into the slave with what the slave flagged: the error cell, or (a Python without ctypes)
 * the fmu_error variable, polled only after the calls that reset it. */
static int flagged(Py* p, int st, int poll)
{
    (void)poll;
    if (st <= BE_WARNING && p->attached) return p->x.flag ? BE_ERROR : st;
#if IPMC_ERROR_VR >= 0
    if (st <= BE_WARNING && poll) {
        unsigned vr = IPMC_ERROR_VR;
        int flag = 0;
        if (pyslave_get_integer(p->slave, &vr, 1, &flag) <= BE_WARNING && flag != 0) return BE_ERROR;
    }
#endif
    return st;
}

/* Before a call reaches Python: the inputs held in the exchange go to the slave (SYNC_FLUSH), and the
 * published outputs stop being served if the call can change them (SYNC_STALE). */
enum { SYNC_FLUSH = 1, SYNC_STALE = 2, SYNC_ALL = 3 };

static int sync_exchange(Py* p, int how)
{
    p->x.flag = 0;
    if (how & SYNC_STALE) p->x.valid = 0;
    if (!(how & SYNC_FLUSH) || !p->x.pending) return BE_OK;
    p->x.pending = 0;
    int st = flagged(p, pyslave_set_real(p->slave, p->x.vr_in, PY_N_IN, p->x.in), 0);
    if (st > BE_WARNING) front_log(p->front, BE_ERROR, NULL, "the inputs set before this call could not be passed "
                                   "to the slave");
    return st;
}

#define PY(b) ((Py*)(b))
/* the slave's call `expr` after the exchange is synchronised (`how`), with what the slave flagged (`poll`) */
#define SLAVE_CALL(b, how, poll, expr)                                 \
    do {                                                               \
        if (sync_exchange(PY(b), (how)) > BE_WARNING) return BE_ERROR; \
        return flagged(PY(b), (expr), (poll));                         \
    } while (0)

int be_reset(void* b)
{
    Py* p = PY(b);
    if (sync_exchange(p, SYNC_STALE) > BE_WARNING) return BE_ERROR;
    p->x.pending = 0; /* inputs held for the old slave object do not reach the new one */
    int st = flagged(p, pyslave_reset(p->slave), 0);
    if (st <= BE_WARNING) attach(p); /* a new slave object */
    return st;
}

int be_setup(void* b, int tol_defined, double tol, double t0, int stop_defined, double t1)
{
    SLAVE_CALL(b, SYNC_ALL, 0, pyslave_setup(PY(b)->slave, tol_defined, tol, t0, stop_defined, t1));
}

int be_enter_init(void* b) { SLAVE_CALL(b, SYNC_ALL, 0, pyslave_enter_init(PY(b)->slave)); }
int be_exit_init(void* b, double t0)
{
    (void)t0;
    SLAVE_CALL(b, SYNC_ALL, 1, pyslave_exit_init(PY(b)->slave));
}
int be_terminate(void* b) { SLAVE_CALL(b, SYNC_ALL, 0, pyslave_terminate(PY(b)->slave)); }

int be_do_step(void* b, double t, double h)
{
    /* SYNC_STALE only: the slave takes the held inputs itself, at the start of its step */
    SLAVE_CALL(b, SYNC_STALE, 1, pyslave_do_step(PY(b)->slave, t, h));
}

/* ---------------- values ---------------- */

/* the exchange may serve a set or get alone while stepping */
static int exchange_open(Py* p) { return p->attached && front_mode(p->front) == MODE_STEP; }

int be_set_real(void* b, const unsigned vr[], size_t n, const double v[])
{
    Py* p = PY(b);
    int held = exchange_open(p) && p->x.hold; /* a setter that may refuse must refuse in its own call */
    for (size_t k = 0; held && k < n; ++k) held = PY_SLOTS[vr[k]].in_slot != 0;
    if (held) {
        for (size_t k = 0; k < n; ++k) p->x.in[PY_SLOTS[vr[k]].in_slot - 1] = v[k];
        p->x.pending = 1;
        return BE_OK;
    }
    SLAVE_CALL(b, SYNC_ALL, 0, pyslave_set_real(p->slave, vr, n, v));
}

/* the slave reports a failed evaluation as NaN */
static int finite_reals(Py* p, const unsigned vr[], size_t n, const double v[])
{
    for (size_t k = 0; k < n; ++k) {
        if (!isfinite(v[k])) {
            front_log(p->front, BE_ERROR, NULL, "fmi2GetReal: %s (value reference %u) could not be evaluated",
                      vr[k] < N_VARS ? VAR_NAME[vr[k]] : "the strip length in force", vr[k]);
            return BE_ERROR;
        }
    }
    return BE_OK;
}

#if PY_PROFILE
/* y_profile[1..N] and slope_tip (the profile's slots) from y_tip and L, by the casadi-generated
 * models.mechanical.fixed_point_profile */
static void profile_of(double y_tip, double L, double prof[PY_N_PROFILE])
{
    double w[PY_PROFILE_SZ_W + 1];
    const double* arg[2] = {&y_tip, &L};
    double* res[1] = {prof};
    PY_PROFILE_FN(arg, res, NULL, w, 0);
}
#endif

/* Outputs the slave published after the last call that changed them: 1 if all of vr were served from there */
static int get_published(Py* p, const unsigned vr[], size_t n, double v[])
{
    if (!exchange_open(p) || !p->x.valid) return 0;
    int profile = 0;
    for (size_t k = 0; k < n; ++k) {
        const Slots* s = &PY_SLOTS[vr[k]];
        if (s->out_slot) {
            v[k] = p->x.out[s->out_slot - 1];
            if (!isfinite(v[k])) return 0; /* the slave's own path reports it */
        } else if (s->profile_slot) {
            profile = 1;
        } else {
            return 0;
        }
    }
#if PY_PROFILE
    if (profile) {
        double prof[PY_N_PROFILE], y_tip = p->x.out[PY_OUT_SLOT_Y_TIP], L = p->x.out[PY_OUT_SLOT_L];
        if (!isfinite(y_tip) || !isfinite(L)) return 0;
        profile_of(y_tip, L, prof);
        for (size_t k = 0; k < n; ++k)
            if (PY_SLOTS[vr[k]].profile_slot) v[k] = prof[PY_SLOTS[vr[k]].profile_slot - 1];
    }
#else
    (void)profile;
#endif
    return 1;
}

/* the values from the slave (the profile's from y_tip and L, which the same call fetches) */
static int get_from_slave(Py* p, const unsigned vr[], size_t n, double v[])
{
#if PY_PROFILE
    int profile = 0;
    for (size_t k = 0; k < n; ++k) profile |= PY_SLOTS[vr[k]].profile_slot != 0;
    if (profile) {
        unsigned small_vr[64];
        double small_v[64];
        unsigned* ivr = n + 2 > 64 ? (unsigned*)malloc((n + 2) * sizeof *ivr) : small_vr;
        double* iv = n + 2 > 64 ? (double*)malloc((n + 2) * sizeof *iv) : small_v;
        int st = BE_ERROR;
        if (ivr != NULL && iv != NULL) {
            size_t m = 0;
            for (size_t k = 0; k < n; ++k)
                if (!PY_SLOTS[vr[k]].profile_slot) ivr[m++] = vr[k];
            ivr[m] = PY_VR_Y_TIP;
            ivr[m + 1] = PY_VR_L;
            st = flagged(p, pyslave_get_real(p->slave, ivr, m + 2, iv), 0);
            if (st <= BE_WARNING && finite_reals(p, ivr, m + 2, iv) != BE_OK) st = BE_ERROR;
            if (st <= BE_WARNING) {
                double prof[PY_N_PROFILE];
                profile_of(iv[m], iv[m + 1], prof);
                for (size_t k = 0, j = 0; k < n; ++k) {
                    int slot = PY_SLOTS[vr[k]].profile_slot;
                    v[k] = slot ? prof[slot - 1] : iv[j++];
                }
            }
        } else {
            front_log(p->front, BE_ERROR, NULL, "fmi2GetReal: out of memory for %zu values", n);
        }
        if (ivr != small_vr) free(ivr);
        if (iv != small_v) free(iv);
        return st;
    }
#endif
    int st = flagged(p, pyslave_get_real(p->slave, vr, n, v), 0);
    if (st > BE_WARNING) return st;
    return finite_reals(p, vr, n, v) == BE_OK ? st : BE_ERROR;
}

int be_get_real(void* b, const unsigned vr[], size_t n, double v[])
{
    Py* p = PY(b);
    if (get_published(p, vr, n, v)) return BE_OK;
    if (sync_exchange(p, SYNC_FLUSH) > BE_WARNING) return BE_ERROR;
    return get_from_slave(p, vr, n, v);
}

int be_get_integer(void* b, const unsigned vr[], size_t n, int v[])
{
    SLAVE_CALL(b, SYNC_FLUSH, 0, pyslave_get_integer(PY(b)->slave, vr, n, v));
}
int be_set_integer(void* b, const unsigned vr[], size_t n, const int v[])
{
    SLAVE_CALL(b, SYNC_ALL, 0, pyslave_set_integer(PY(b)->slave, vr, n, v));
}
int be_get_boolean(void* b, const unsigned vr[], size_t n, int v[])
{
    SLAVE_CALL(b, SYNC_FLUSH, 0, pyslave_get_boolean(PY(b)->slave, vr, n, v));
}
int be_set_boolean(void* b, const unsigned vr[], size_t n, const int v[])
{
    SLAVE_CALL(b, SYNC_ALL, 0, pyslave_set_boolean(PY(b)->slave, vr, n, v));
}

/* ---------------- FMU states ---------------- */

int be_is_state(const void* state) { return pyslave_is_state(state); }
int be_get_state(void* b, void** state) { SLAVE_CALL(b, SYNC_ALL, 0, pyslave_get_state(PY(b)->slave, state)); }

int be_set_state(void* b, const void* state, int* mode, double* time)
{
    Py* p = PY(b);
    if (sync_exchange(p, SYNC_ALL) > BE_WARNING) return BE_ERROR;
    p->x.mode = -1;
    int st = flagged(p, pyslave_set_state(p->slave, state), 1);
    int m = p->x.mode; /* the slave's MODE_* of the state: 0 instantiated .. 3 terminated */
    *mode = p->attached && m >= 0 && m <= 3 ? 1 << m : 0;
    *time = NAN; /* the slave keeps its own clock: the front keeps its own */
    return st;
}

void be_free_state(void* b, void* state) { pyslave_free_state(PY(b)->slave, state); }
int be_state_size(void* b, const void* state, size_t* size)
{
    SLAVE_CALL(b, SYNC_ALL, 0, pyslave_state_size(PY(b)->slave, state, size));
}
int be_serialize(void* b, const void* state, char bytes[], size_t size)
{
    SLAVE_CALL(b, SYNC_ALL, 0, pyslave_serialize(PY(b)->slave, state, bytes, size));
}
int be_deserialize(void* b, const char bytes[], size_t size, void** state)
{
    SLAVE_CALL(b, SYNC_ALL, 0, pyslave_deserialize(PY(b)->slave, bytes, size, state));
}
