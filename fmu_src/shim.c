/*
 * The front of a Python FMU: binaries/linux64/<id>.so.
 *
 * The host loads this library.  It checks every argument and the FMI call order in C, then calls the slave
 * object (a pythonfmu Fmi2Slave subclass) through the Python back end (python_backend.c), which runs in the
 * embedded interpreter (python_loader.c: the host's own Python, or a libpython loaded with RTLD_GLOBAL).
 * It maps the slave's failures onto FMI status codes:
 *   - a non-finite real passed to fmi2SetReal is refused with fmi2Error before it reaches Python (the state
 *     stays as it was);
 *   - a failed step (the Python slave returns False) is fmi2Error;
 *   - a failure the slave reports (its error cell, or the Integer variable with value reference SHIM_ERROR_VR)
 *     becomes fmi2Error;
 *   - a Python exception is fmi2Error with its message; the instance stays usable.
 *
 * Compile-time definitions (fmu_src/shim_build.py):
 *   SHIM_ERROR_VR    value reference of the error flag (Integer), or -1 for none
 *   SHIM_PY_VERSION  the embedded Python's "major.minor"
 * and python_loader.c's.
 */
#define _GNU_SOURCE
#include <dirent.h>
#include <dlfcn.h>
#include <math.h>
#include <unistd.h>
#include <errno.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <wchar.h>

#include "python_backend.h"
#include "python_loader.h"

#pragma GCC visibility push(default) /* the fmi2* functions: the library's only exports (-fvisibility=hidden) */

typedef void* fmi2Component;
typedef void* fmi2ComponentEnvironment;
typedef void* fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char* fmi2String;
typedef char fmi2Byte;
typedef int fmi2Status; /* 0 OK, 1 Warning, 2 Discard, 3 Error, 4 Fatal, 5 Pending */
typedef int fmi2Type;
typedef int fmi2StatusKind;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void* (*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void*);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

enum { OK = 0, WARNING = 1, DISCARD = 2, ERROR = 3, FATAL = 4 };

/* The variable table, generated from the model description (fmu_src/shim_build.py): the shim refuses
 * unknown value references, the wrong type, and sets of what cannot be set, before Python sees them. */
typedef struct {
    char type;         /* 'R', 'I', 'B', 'S'; 0: no variable has this value reference */
    char causality;    /* C_* below */
    char fixed;        /* variability fixed or constant: settable only before initialisation ends */
    char profile_slot; /* 1 + index into the profile the shim evaluates, 0 for the others */
    char in_slot;      /* 1 + index into the exchange's inputs (Real inputs), 0 for the others */
    char out_slot;     /* 1 + index into the exchange's outputs (Real outputs the slave publishes), 0 for the others */
    const char* name;
} ShimVar;
enum { C_PARAMETER, C_CALCULATED, C_INPUT, C_OUTPUT, C_LOCAL, C_INDEPENDENT };
#include "shim_vars.h"

#define SHIM_FLAG_ACK 0x1acc /* written by the slave into the error cell when it holds the cell's address */

/* The exchange block shared with the slave (GuardedSlave._attach_cell reads its layout from the header).
 * While stepping, fmi2SetReal of inputs only stores them here (`pending`; the slave takes them at the start
 * of its next step, or the shim forwards them before any other call), and the slave publishes its Real
 * outputs here after every step, initialisation and restored state (`valid`; cleared before every call
 * that can change them), so that a host's set / doStep / get crosses into Python once per step. */
typedef struct {
    volatile int32_t flag;    /* the slave's error cell: set by GuardedSlave._fail during any call */
    volatile int32_t valid;   /* out[] holds the slave's current outputs */
    volatile int32_t pending; /* in[] holds inputs the slave has not taken yet */
    volatile int32_t hold;    /* set by the slave: its inputs' setters cannot fail, they may be held */
    volatile int32_t mode;    /* set by the slave after fmi2SetFMUstate: the restored state's S_* mode */
    int32_t n_in, n_out, off_vr_in, off_vr_out, off_in, off_out; /* the layout, for the slave */
    uint32_t vr_in[SHIM_N_IN + 1], vr_out[SHIM_N_OUT + 1];
    double in[SHIM_N_IN + 1], out[SHIM_N_OUT + 1];
} Exchange;

/* The FMI call order, kept here (pythonfmu does not): a call out of order is fmi2Error with a message. */
enum { S_INSTANTIATED, S_INIT, S_STEP, S_TERMINATED };

#define SHIM_LIVE 0x53484d4cu /* "SHML" */
#define SHIM_FREED 0xdeadbeefu

typedef struct {
    unsigned magic; /* SHIM_LIVE while the instance exists: a second fmi2FreeInstance is detected, while the
                       memory is not reused (calls on a freed instance are undefined in FMI) */
    PySlave* inner;
    fmi2CallbackFunctions cb;
    char* name;
    int log_warnings, log_all; /* fmi2SetDebugLogging: errors are always logged */
    int mode;
    double t_start, t_next; /* the next communication point expected by fmi2DoStep */
    int t_free;             /* after a restored FMU state, any communication point is accepted */
    int stop_defined;       /* fmi2SetupExperiment's stop time: no step past it (FMI 2.0) */
    double t_stop;
    Exchange x;             /* the error cell, the inputs held and the outputs published (above) */
    int flag_attached;      /* the slave writes into x (else the fmu_error variable is polled, no values held) */
} Shim;

/* Hosts differ in whether they format the message (FMI says it is a format string):
 * pass a literal with every '%' doubled, so both kinds show the same text. */
static void escape_percent(const char* in, char* out, size_t size)
{
    size_t j = 0;
    for (size_t i = 0; in[i] != '\0' && j + 2 < size; ++i) {
        if (in[i] == '%') out[j++] = '%';
        out[j++] = in[i];
    }
    out[j] = '\0';
}

static void host_log(const fmi2CallbackFunctions* cb, fmi2String name, fmi2Status status, const char* msg)
{
    char escaped[16400];
    if (cb == NULL || cb->logger == NULL) return;
    escape_percent(msg, escaped, sizeof escaped);
    cb->logger(cb->componentEnvironment, name, status, status >= ERROR ? "logStatusError" : "logAll", escaped);
}

static void shim_log(Shim* s, fmi2Status status, const char* fmt, ...)
{
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    host_log(&s->cb, s->name, status, msg);
}

/* A call refused with its reason (what these FMUs do not provide, their model descriptions say so, or a bad
 * pointer): fmi2Error whatever logging the host switched on (pythonfmu's own messages are dropped unless it did). */
static fmi2Status unsupported(Shim* s, const char* what)
{
    shim_log(s, ERROR, "%s", what);
    return ERROR;
}

/* a message of the slave or the back end to the host's logger, unless the log settings leave it out */
static void slave_log(void* ctx, int status, const char* category, const char* msg)
{
    Shim* s = (Shim*)ctx;
    if (status < ERROR && !s->log_all && !(status == WARNING && s->log_warnings)) return;
    char escaped[16400];
    if (s->cb.logger == NULL) return;
    escape_percent(msg, escaped, sizeof escaped);
    s->cb.logger(s->cb.componentEnvironment, s->name, status, category ? category : "logAll", escaped);
}

const char* fmi2GetTypesPlatform(void) { return "default"; }
const char* fmi2GetVersion(void) { return "2.0"; }

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* resourceLocation (file:///path, file://localhost/path or file:/path, percent-encoded as RFC 3986 asks)
 * -> the folder's path as UTF-8 bytes; 0 with a message in `why` if it is not a usable local folder. */
static int resource_folder(const char* uri, char* path, size_t size, char* why, size_t why_size)
{
    if (uri == NULL || uri[0] == '\0') {
        snprintf(why, why_size, "fmi2Instantiate: resourceLocation is empty; the FMU needs its resources/ folder");
        return 0;
    }
    const char* p = NULL;
    if (strncmp(uri, "file://localhost/", 17) == 0) p = uri + 16;
    else if (strncmp(uri, "file:///", 8) == 0) p = uri + 7;
    else if (strncmp(uri, "file:/", 6) == 0 && uri[6] != '/') p = uri + 5;
    if (p == NULL) {
        snprintf(why, why_size, "fmi2Instantiate: resourceLocation '%.900s' is not a local file: URI", uri);
        return 0;
    }
    size_t j = 0;
    for (size_t i = 0; p[i] != '\0'; ++i) {
        char c = p[i];
        if (c == '%' && hex_value(p[i + 1]) >= 0 && hex_value(p[i + 2]) >= 0) {
            c = (char)(hex_value(p[i + 1]) * 16 + hex_value(p[i + 2]));
            i += 2;
        }
        if (j + 1 >= size || c == '\0') {
            snprintf(why, why_size, "fmi2Instantiate: resourceLocation '%.900s' is too long or malformed", uri);
            return 0;
        }
        path[j++] = c;
    }
    path[j] = '\0';
    while (j > 1 && path[j - 1] == '/') path[--j] = '\0';
    DIR* dir = opendir(path); /* not stat(): its symbol is GLIBC_2.33 */
    if (dir != NULL) closedir(dir);
    if (dir == NULL) {
        snprintf(why, why_size, "fmi2Instantiate: the resources folder '%.900s' (from resourceLocation '%.900s') "
                 "does not exist; extract the whole FMU", path, uri);
        return 0;
    }
    return 1;
}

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

static int ascii_alias(const char* folder, char* alias, size_t size, char* why, size_t why_size)
{
    if (alias_root[0] == '\0') {
        const char* tmp = getenv("TMPDIR");
        if (tmp == NULL || tmp[0] == '\0' || !is_ascii(tmp)) tmp = "/tmp";
        snprintf(alias_root, sizeof alias_root, "%s/ipmc-fmu-XXXXXX", tmp);
        if (mkdtemp(alias_root) == NULL) {
            snprintf(why, why_size, "fmi2Instantiate: the FMU's path '%.900s' is not ASCII and no ASCII alias could be "
                     "made in %s (%s)", folder, tmp, strerror(errno));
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
        snprintf(why, why_size, "fmi2Instantiate: the FMU's path '%.900s' is not ASCII and the alias %.900s could not "
                 "be made (%s)", folder, alias, strerror(errno));
        return 0;
    }
    return 1;
}

/* The GUID in <folder>/../modelDescription.xml against the host's; a file that cannot be read is not checked. */
static int guid_matches(const char* folder, const char* guid, char* why, size_t why_size)
{
    char md[4200], text[8192];
    snprintf(md, sizeof md, "%s/../modelDescription.xml", folder);
    FILE* f = fopen(md, "rb");
    if (f == NULL) return 1;
    size_t n = fread(text, 1, sizeof text - 1, f);
    fclose(f);
    text[n] = '\0';
    const char* g = strstr(text, " guid=\"");
    if (g == NULL) return 1;
    g += 7;
    const char* end = strchr(g, '"');
    if (end == NULL) return 1;
    size_t len = (size_t)(end - g);
    if (guid != NULL && strlen(guid) == len && strncmp(g, guid, len) == 0) return 1;
    snprintf(why, why_size, "fmi2Instantiate: GUID %.200s does not match this FMU's %.*s (a modelDescription.xml of "
             "another build?)", guid ? guid : "(null)", (int)(len < 200 ? len : 200), g);
    return 0;
}

/* resources/slavemodule.txt names the slave's module (pythonfmu imports it; a missing file crashes it): 1 if it
 * names a module whose .py file is there, else 0 with why */
static int slave_module_ok(const char* folder, char* why, size_t why_size)
{
    char path[4200], name[256] = "";
    snprintf(path, sizeof path, "%s/slavemodule.txt", folder);
    FILE* f = fopen(path, "rb");
    size_t n = f ? fread(name, 1, sizeof name - 1, f) : 0;
    if (f) fclose(f);
    name[n] = 0;
    while (n > 0 && (name[n - 1] == '\n' || name[n - 1] == '\r' || name[n - 1] == ' ')) name[--n] = 0;
    int ok = n > 0 && (isalpha((unsigned char)name[0]) || name[0] == '_');
    for (size_t k = 0; ok && k < n; ++k) ok = isalnum((unsigned char)name[k]) || name[k] == '_';
    if (ok) {
        snprintf(path, sizeof path, "%s/%s.py", folder, name);
        f = fopen(path, "rb");
        ok = f != NULL;
        if (f) fclose(f);
    }
    if (!ok)
        snprintf(why, why_size, "fmi2Instantiate: %s/slavemodule.txt is missing or does not name the slave's module "
                 "(a .py file beside it): the FMU's resources are incomplete or damaged; extract the FMU again",
                 folder);
    return ok;
}

/* Hand the slave the address of this instance's error cell (two 32-bit halves through the fmu_error
 * setter): a failure inside any call is then seen without one more call into Python. */
static void attach_flag(Shim* s)
{
#if SHIM_ERROR_VR >= 0
    Exchange* x = &s->x;
    x->valid = x->pending = x->hold = 0;
    x->n_in = SHIM_N_IN;
    x->n_out = SHIM_N_OUT;
    x->off_vr_in = (int32_t)offsetof(Exchange, vr_in);
    x->off_vr_out = (int32_t)offsetof(Exchange, vr_out);
    x->off_in = (int32_t)offsetof(Exchange, in);
    x->off_out = (int32_t)offsetof(Exchange, out);
    for (int k = 0; k < SHIM_N_IN; ++k) x->vr_in[k] = SHIM_IN_VRS[k];
    for (int k = 0; k < SHIM_N_OUT; ++k) x->vr_out[k] = SHIM_OUT_VRS[k];
    uintptr_t a = (uintptr_t)x;
    fmi2ValueReference vr[2] = {SHIM_ERROR_VR, SHIM_ERROR_VR};
    fmi2Integer parts[2] = {(fmi2Integer)(uint32_t)(a & 0xffffffffu), (fmi2Integer)(uint32_t)((uint64_t)a >> 32)};
    x->flag = 0;
    pyslave_set_integer(s->inner, vr, 2, parts);
    s->flag_attached = (x->flag == SHIM_FLAG_ACK);
    x->flag = 0;
#else
    (void)s;
#endif
}

/* The instance name as pythonfmu gets it: "" for NULL (std::string(NULL) throws), invalid UTF-8 bytes as '?'
 * (Python decodes the name); a copy of at most size - 1 bytes. */
static void python_name(const char* name, char* out, size_t size)
{
    size_t n = 0;
    const unsigned char* b = (const unsigned char*)(name ? name : "");
    while (*b && n + 1 < size) {
        int len = *b < 0x80 ? 1 : (*b >> 5) == 0x6 ? 2 : (*b >> 4) == 0xe ? 3 : (*b >> 3) == 0x1e ? 4 : 0;
        int ok = len > 0 && n + (size_t)len < size;
        for (int k = 1; ok && k < len; ++k) ok = (b[k] & 0xc0) == 0x80;
        if (ok && len == 2 && *b < 0xc2) ok = 0; /* overlong */
        if (!ok) { out[n++] = '?'; b++; continue; }
        for (int k = 0; k < len; ++k) out[n++] = (char)b[k];
        b += len;
    }
    out[n] = 0;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions* cb, fmi2Boolean visible, fmi2Boolean logging)
{
    if (cb == NULL) return NULL;
    char folder[4096], why[2048], pyname[1024];
    python_name(name, pyname, sizeof pyname);
    name = pyname;
    if (type != 1) { /* fmi2CoSimulation: the FMU has no Model Exchange interface */
        snprintf(why, sizeof why, "fmi2Instantiate: this FMU supports co-simulation only (fmuType = %d)", (int)type);
        host_log(cb, name, ERROR, why);
        return NULL;
    }
    if (!resource_folder(resources, folder, sizeof folder, why, sizeof why)) {
        host_log(cb, name, ERROR, why);
        return NULL;
    }
    if (!guid_matches(folder, guid, why, sizeof why) || !slave_module_ok(folder, why, sizeof why)) {
        host_log(cb, name, ERROR, why);
        return NULL;
    }
    if (!is_ascii(folder)) {
        char alias[4096];
        if (!ascii_alias(folder, alias, sizeof alias, why, sizeof why)) {
            host_log(cb, name, ERROR, why);
            return NULL;
        }
        snprintf(folder, sizeof folder, "%s", alias);
    }
    if (python_runtime(why, sizeof why) == NULL) {
        host_log(cb, name, ERROR, why);
        return NULL;
    }
    Shim* s = (Shim*)calloc(1, sizeof(Shim));
    if (s == NULL) return NULL;
    s->cb = *cb;
    s->magic = SHIM_LIVE;
    s->name = strdup(name ? name : "");
    s->log_warnings = 1; /* errors and warnings until the host says otherwise */
    s->log_all = logging ? 1 : 0;
    s->inner = s->name ? pyslave_new(folder, name, visible ? 1 : 0, slave_log, s, why, sizeof why) : NULL;
    if (s->inner == NULL) {
        char msg[8200], report[6000];
        python_diagnose(folder, report, sizeof report);
        snprintf(msg, sizeof msg, "fmi2Instantiate: the Python FMU could not be created from '%.1000s' with %.600s: "
                 "%.1500s; %.4000s. Install numpy for that Python, or set IPMC_PYTHON to a Python %s interpreter with "
                 "numpy (.../bin/python3) or its prefix", folder, python_chosen(), why, report, SHIM_PY_VERSION);
        host_log(cb, name, ERROR, msg);
        free(s->name);
        free(s);
        return NULL;
    }
    attach_flag(s);
    python_pin_thread();
    return s;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (c == NULL || ((Shim*)c)->magic != SHIM_LIVE) return; /* NULL, or freed before */
    Shim* s = (Shim*)c;
    *(volatile unsigned*)&s->magic = SHIM_FREED; /* volatile: not a dead store before free() */
    pyslave_free(s->inner);
    free(s->name);
    free(s);
}


/* The status of a call into the slave, with what the slave flagged: the error cell, or (a Python without
 * ctypes) the fmu_error variable, polled only after the calls that reset it.  Every call that moves the
 * shim's state machine checks this first, so that a failed call leaves the state as it was. */
static fmi2Status error_flag(Shim* s, fmi2Status st, int poll)
{
    (void)poll;
    if (st <= WARNING && s->flag_attached) return s->x.flag ? ERROR : st;
#if SHIM_ERROR_VR >= 0
    if (st <= WARNING && poll) {
        fmi2ValueReference vr = SHIM_ERROR_VR;
        fmi2Integer flag = 0;
        if (pyslave_get_integer(s->inner, &vr, 1, &flag) <= WARNING && flag != 0) return ERROR;
    }
#endif
    return st;
}

/* Every call but fmi2FreeInstance goes through CALL: a failure the slave flagged in the error cell (it logged
 * why) is fmi2Error. */
static fmi2Status checked(Shim* s, fmi2Status st) { return error_flag(s, st, 0); }

/* Before a call reaches Python: the inputs held in the exchange go to the slave (SYNC_FLUSH), and the
 * published outputs stop being served if the call can change them (SYNC_STALE). */
enum { SYNC_NONE = 0, SYNC_FLUSH = 1, SYNC_STALE = 2, SYNC_ALL = 3 };

static fmi2Status sync_exchange(Shim* s, int how)
{
    if (how & SYNC_STALE) s->x.valid = 0;
    if (!(how & SYNC_FLUSH) || !s->x.pending) return OK;
    s->x.pending = 0;
    fmi2Status st = error_flag(s, pyslave_set_real(s->inner, s->x.vr_in, SHIM_N_IN, s->x.in), 0);
    if (st > WARNING) shim_log(s, ERROR, "the inputs set before this call could not be passed to the slave");
    return st;
}

#define SHIM(c) ((Shim*)(c))
#define CALL_SYNC(c, what, expr, how)                                                           \
    do {                                                                                        \
        if ((c) == NULL || SHIM(c)->magic != SHIM_LIVE) return ERROR;                           \
        (void)(what);                                                                           \
        SHIM(c)->x.flag = 0;                                                                    \
        if (sync_exchange(SHIM(c), (how)) > WARNING) return ERROR;                              \
        return checked(SHIM(c), (expr));                                                        \
    } while (0)
#define CALL(c, what, expr) CALL_SYNC(c, what, expr, SYNC_ALL)

/* errors are always logged; logStatusWarning adds warnings, logAll everything (the standard categories) */
static fmi2Status logging_call(Shim* s, fmi2Boolean on, size_t n, const fmi2String cat[])
{
    if (!on) { s->log_warnings = s->log_all = 0; return OK; }
    if (n == 0) { s->log_warnings = s->log_all = 1; return OK; }
    if (cat == NULL) {
        shim_log(s, ERROR, "fmi2SetDebugLogging: %zu categories but a NULL list", n);
        return ERROR;
    }
    int warn = 0, all = 0;
    for (size_t k = 0; k < n; ++k) {
        if (cat[k] == NULL) {
            shim_log(s, ERROR, "fmi2SetDebugLogging: category %zu is NULL", k);
            return ERROR;
        }
        if (!strcmp(cat[k], "logStatusWarning")) warn = 1;
        else if (!strcmp(cat[k], "logAll")) warn = all = 1;
        else if (strcmp(cat[k], "logStatusError") && strcmp(cat[k], "logStatusFatal") &&
                 strcmp(cat[k], "logStatusDiscard") && strcmp(cat[k], "logStatusPending")) {
            shim_log(s, ERROR, "fmi2SetDebugLogging: unknown log category '%s'", cat[k]);
            return ERROR;
        }
    }
    s->log_warnings = warn;
    s->log_all = all;
    return OK;
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{
    CALL(c, "fmi2SetDebugLogging", logging_call(SHIM(c), on, n, cat));
}

static fmi2Status order(Shim* s, int ok, const char* what, const char* rule)
{
    if (ok) return OK;
    shim_log(s, ERROR, "%s: %s", what, rule);
    return ERROR;
}

static fmi2Status setup(Shim* s, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1)
{
    if (order(s, s->mode == S_INSTANTIATED, "fmi2SetupExperiment", "allowed only after fmi2Instantiate or fmi2Reset"))
        return ERROR;
    if (!isfinite(t0)) {
        shim_log(s, ERROR, "fmi2SetupExperiment: start time %g s is not finite", t0);
        return ERROR;
    }
    if (sd && !(t1 >= t0)) {
        shim_log(s, ERROR, "fmi2SetupExperiment: stop time %g s is before the start time %g s (or not a number)", t1, t0);
        return ERROR;
    }
    fmi2Status st = error_flag(s, pyslave_setup(s->inner, td, tol, t0, sd, t1), 0);
    if (st <= WARNING) {
        s->t_start = t0;
        s->stop_defined = sd ? 1 : 0;
        s->t_stop = t1;
    }
    return st;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1)
{
    CALL(c, "fmi2SetupExperiment", setup(SHIM(c), td, tol, t0, sd, t1));
}

static fmi2Status enter_init(Shim* s)
{
    if (order(s, s->mode == S_INSTANTIATED, "fmi2EnterInitializationMode", "called twice or after initialisation"))
        return ERROR;
    fmi2Status st = error_flag(s, pyslave_enter_init(s->inner), 0);
    if (st <= WARNING) s->mode = S_INIT;
    return st;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    CALL(c, "fmi2EnterInitializationMode", enter_init(SHIM(c)));
}

static fmi2Status exit_init(Shim* s)
{
    if (order(s, s->mode == S_INIT, "fmi2ExitInitializationMode", "without fmi2EnterInitializationMode, or twice"))
        return ERROR;
    fmi2Status st = error_flag(s, pyslave_exit_init(s->inner), 1);
    if (st <= WARNING) { /* a failed initialisation stays in initialisation mode: fix the parameters, retry */
        s->mode = S_STEP;
        s->t_next = s->t_start;
        s->t_free = 0;
    }
    return st;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    CALL(c, "fmi2ExitInitializationMode", exit_init(SHIM(c)));
}

static fmi2Status terminate(Shim* s)
{
    if (order(s, s->mode == S_STEP, "fmi2Terminate", "allowed only after initialisation")) return ERROR;
    fmi2Status st = error_flag(s, pyslave_terminate(s->inner), 0);
    if (st <= WARNING) s->mode = S_TERMINATED;
    return st;
}

fmi2Status fmi2Terminate(fmi2Component c) { CALL(c, "fmi2Terminate", terminate(SHIM(c))); }

static fmi2Status reset(Shim* s)
{
    fmi2Status st = error_flag(s, pyslave_reset(s->inner), 0);
    if (st <= WARNING) {
        s->mode = S_INSTANTIATED;
        s->t_start = 0.0;
        s->stop_defined = 0;
        attach_flag(s); /* a new slave object */
    }
    return st;
}

fmi2Status fmi2Reset(fmi2Component c) { CALL(c, "fmi2Reset", reset(SHIM(c))); }
fmi2Status fmi2CancelStep(fmi2Component c)
{
    CALL(c, "fmi2CancelStep", unsupported(SHIM(c), "fmi2CancelStep: this FMU steps synchronously "
                                                   "(canRunAsynchronuously = false); there is no step to cancel"));
}

static fmi2Status do_step(Shim* s, fmi2Real t, fmi2Real h, fmi2Boolean no_prior)
{
    if (!(isfinite(t) && isfinite(h) && h > 0.0)) {
        shim_log(s, ERROR, "fmi2DoStep: communication point %g s and step size %g s must be finite, step > 0", t, h);
        return ERROR;
    }
    if (s->mode == S_TERMINATED) {
        shim_log(s, ERROR, "fmi2DoStep called after fmi2Terminate");
        return ERROR;
    }
    if (s->mode == S_STEP && !s->t_free && fabs(t - s->t_next) > 1e-9 * fmax(1.0, fabs(s->t_next))) {
        shim_log(s, ERROR, "fmi2DoStep: communication point t = %.17g s does not continue from the end of the "
                 "previous step, %.17g s (restore an FMU state to go back in time)", t, s->t_next);
        return ERROR;
    }
    if (s->stop_defined && t + h > s->t_stop + 1e-9 * fmax(1.0, fabs(s->t_stop))) { /* rounding: as fmpy's isclose */
        shim_log(s, ERROR, "fmi2DoStep: the step from t = %.17g s by %.17g s ends after the stop time %.17g s set by "
                 "fmi2SetupExperiment; the instance is unchanged", t, h, s->t_stop);
        return ERROR;
    }
    fmi2Status st = error_flag(s, pyslave_do_step(s->inner, t, h), 1);
    if (st <= WARNING) {
        s->t_next = t + h;
        s->t_free = 0;
    }
    return st == DISCARD ? ERROR : st; /* the slave returns False only on failure */
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior)
{
    CALL_SYNC(c, "fmi2DoStep", do_step(SHIM(c), t, h, no_prior), SYNC_STALE); /* the slave takes x.in */
}

static const char* type_name(char t)
{
    return t == 'R' ? "Real" : t == 'I' ? "Integer" : t == 'B' ? "Boolean" : "String";
}

/* Every value reference of a get/set against the table: nothing reaches Python unless all are valid. */
static int check_refs(Shim* s, const char* fn, char type, const fmi2ValueReference vr[], size_t n, const void* values,
                      int setting)
{
    if (n > 0 && (vr == NULL || values == NULL)) {
        shim_log(s, ERROR, "%s: NULL array for %zu values", fn, n);
        return 0;
    }
    for (size_t k = 0; k < n; ++k) {
        if (vr[k] >= SHIM_N_VR || SHIM_VARS[vr[k]].type == 0) {
            shim_log(s, ERROR, "%s: value reference %u is not a variable of this FMU; nothing was %s", fn,
                     (unsigned)vr[k], setting ? "set" : "read");
            return 0;
        }
        const ShimVar* v = &SHIM_VARS[vr[k]];
        if (v->type != type) {
            shim_log(s, ERROR, "%s: value reference %u is %s, a%s %s variable; nothing was %s", fn, (unsigned)vr[k],
                     v->name, v->type == 'I' ? "n" : "", type_name(v->type), setting ? "set" : "read");
            return 0;
        }
        if (!setting) continue;
        if (v->causality != C_PARAMETER && v->causality != C_INPUT) {
            static const char* what[] = {"a parameter", "a calculated parameter", "an input", "an output", "a local variable",
                                         "the independent variable"};
            shim_log(s, ERROR, "%s: %s (value reference %u) is %s; only inputs and parameters can be set; nothing was set",
                     fn, v->name, (unsigned)vr[k], what[(int)v->causality]);
            return 0;
        }
        if (v->fixed && (s->mode == S_STEP || s->mode == S_TERMINATED)) {
            shim_log(s, ERROR, "%s: parameter %s is fixed after initialisation (set it before "
                     "fmi2ExitInitializationMode, or fmi2Reset); nothing was set", fn, v->name);
            return 0;
        }
        if (s->mode == S_TERMINATED) {
            shim_log(s, ERROR, "%s: %s cannot be set after fmi2Terminate; nothing was set", fn, v->name);
            return 0;
        }
    }
    return 1;
}

static fmi2Status set_real(Shim* s, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{
    if (!check_refs(s, "fmi2SetReal", 'R', vr, n, v, 1)) return ERROR;
    for (size_t k = 0; k < n; ++k) {
        if (!isfinite(v[k])) {
            shim_log(s, ERROR, "fmi2SetReal: value %g for %s (value reference %u) is not finite; nothing was set", v[k],
                     SHIM_VARS[vr[k]].name, vr[k]);
            return ERROR;
        }
    }
    return pyslave_set_real(s->inner, vr, n, v);
}

/* The instance, if a set or get may be served from the exchange alone (the checks of the full path hold). */
static Shim* exchange_of(fmi2Component c, const fmi2ValueReference vr[], size_t n, const void* v)
{
    Shim* s = SHIM(c);
    if (s == NULL || s->magic != SHIM_LIVE || !s->flag_attached || s->mode != S_STEP || n == 0 ||
        vr == NULL || v == NULL)
        return NULL;
    return s;
}

/* Inputs while stepping: held in the exchange until the slave's next step (or the next other call). */
static int set_held(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{
    Shim* s = exchange_of(c, vr, n, v);
    if (s == NULL || !s->x.hold) return 0; /* a setter that may refuse must refuse in its own call */
    for (size_t k = 0; k < n; ++k)
        if (vr[k] >= SHIM_N_VR || !SHIM_VARS[vr[k]].in_slot || !isfinite(v[k])) return 0; /* the full path says why */
    for (size_t k = 0; k < n; ++k) s->x.in[SHIM_VARS[vr[k]].in_slot - 1] = v[k];
    s->x.pending = 1;
    return 1;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{
    if (set_held(c, vr, n, v)) return OK;
    CALL(c, "fmi2SetReal", set_real(SHIM(c), vr, n, v));
}

static fmi2Status finite_reals(Shim* s, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{
    for (size_t k = 0; k < n; ++k) {
        if (!isfinite(v[k])) { /* the slave reports a failed evaluation as NaN */
            shim_log(s, ERROR, "fmi2GetReal: %s (value reference %u) could not be evaluated",
                     vr[k] < SHIM_N_VR ? SHIM_VARS[vr[k]].name : "the strip length in force", (unsigned)vr[k]);
            return ERROR;
        }
    }
    return OK;
}

#if SHIM_PROFILE
/* y_profile[1..N] and slope_tip (the profile's slots) from y_tip and L, by the casadi-generated
 * models.mechanical.fixed_point_profile */
static void profile_of(double y_tip, double L, double prof[SHIM_N_PROFILE])
{
    double w[SHIM_PROFILE_SZ_W + 1];
    const double* arg[2] = {&y_tip, &L};
    double* res[1] = {prof};
    SHIM_PROFILE_FN(arg, res, NULL, w, 0);
}

/* the profile's values with the others, which one call into Python fetches with y_tip and L */
static fmi2Status get_real_with_profile(Shim* s, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    fmi2ValueReference small_vr[64];
    fmi2Real small_v[64];
    fmi2ValueReference* ivr = small_vr;
    fmi2Real* iv = small_v;
    if (n + 2 > 64) {
        ivr = (fmi2ValueReference*)malloc((n + 2) * sizeof *ivr);
        iv = (fmi2Real*)malloc((n + 2) * sizeof *iv);
        if (ivr == NULL || iv == NULL) {
            free(ivr);
            free(iv);
            shim_log(s, ERROR, "fmi2GetReal: out of memory for %zu values", n);
            return ERROR;
        }
    }
    size_t m = 0;
    for (size_t k = 0; k < n; ++k)
        if (!SHIM_VARS[vr[k]].profile_slot) ivr[m++] = vr[k];
    ivr[m] = SHIM_VR_Y_TIP;
    ivr[m + 1] = SHIM_VR_L;
    fmi2Status st = pyslave_get_real(s->inner, ivr, m + 2, iv);
    if (st <= WARNING && finite_reals(s, ivr, m + 2, iv) != OK) st = ERROR;
    if (st <= WARNING) {
        double prof[SHIM_N_PROFILE];
        profile_of(iv[m], iv[m + 1], prof);
        for (size_t k = 0, j = 0; k < n; ++k) {
            int slot = SHIM_VARS[vr[k]].profile_slot;
            v[k] = slot ? prof[slot - 1] : iv[j++];
        }
    }
    if (ivr != small_vr) {
        free(ivr);
        free(iv);
    }
    return st;
}
#endif

static fmi2Status get_real(Shim* s, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    if (!check_refs(s, "fmi2GetReal", 'R', vr, n, v, 0)) return ERROR;
#if SHIM_PROFILE
    for (size_t k = 0; k < n; ++k)
        if (SHIM_VARS[vr[k]].profile_slot) return get_real_with_profile(s, vr, n, v);
#endif
    fmi2Status st = pyslave_get_real(s->inner, vr, n, v);
    if (st > WARNING) return st;
    return finite_reals(s, vr, n, v) == OK ? st : ERROR;
}

/* Outputs the slave published after the last call that changed them, served without Python. */
static int get_published(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    Shim* s = exchange_of(c, vr, n, v);
    if (s == NULL || !s->x.valid) return 0;
    int profile = 0;
    for (size_t k = 0; k < n; ++k) {
        if (vr[k] >= SHIM_N_VR) return 0;
        const ShimVar* var = &SHIM_VARS[vr[k]];
        if (var->out_slot) {
            v[k] = s->x.out[var->out_slot - 1];
            if (!isfinite(v[k])) return 0; /* the full path reports it */
        } else if (var->profile_slot) {
            profile = 1;
        } else {
            return 0;
        }
    }
#if SHIM_PROFILE
    if (profile) {
        double prof[SHIM_N_PROFILE], y_tip = s->x.out[SHIM_OUT_SLOT_Y_TIP], L = s->x.out[SHIM_OUT_SLOT_L];
        if (!isfinite(y_tip) || !isfinite(L)) return 0; /* the full path reports it */
        profile_of(y_tip, L, prof);
        for (size_t k = 0; k < n; ++k)
            if (SHIM_VARS[vr[k]].profile_slot) v[k] = prof[SHIM_VARS[vr[k]].profile_slot - 1];
    }
#else
    (void)profile;
#endif
    return 1;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    if (get_published(c, vr, n, v)) return OK;
    CALL_SYNC(c, "fmi2GetReal", get_real(SHIM(c), vr, n, v), SYNC_FLUSH);
}

#define CHECKED_ARRAY(name, T, type, setting, backend)                                              \
    static fmi2Status name##_checked(Shim* s, const fmi2ValueReference vr[], size_t n, T v[])       \
    {                                                                                                \
        if (!check_refs(s, #name, type, vr, n, v, setting)) return ERROR;                            \
        return backend(s->inner, vr, n, v);                                                          \
    }                                                                                                \
    fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, T v[])                \
    {                                                                                                \
        CALL_SYNC(c, #name, name##_checked(SHIM(c), vr, n, v), setting ? SYNC_ALL : SYNC_FLUSH);      \
    }
CHECKED_ARRAY(fmi2GetInteger, fmi2Integer, 'I', 0, pyslave_get_integer)
CHECKED_ARRAY(fmi2GetBoolean, fmi2Boolean, 'B', 0, pyslave_get_boolean)
CHECKED_ARRAY(fmi2SetInteger, const fmi2Integer, 'I', 1, pyslave_set_integer)
CHECKED_ARRAY(fmi2SetBoolean, const fmi2Boolean, 'B', 1, pyslave_set_boolean)

/* These FMUs have no String variables: any String access is the host's mistake (pythonfmu made it fatal). */
#define NO_STRINGS(name, T)                                                                          \
    fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, T v[])                \
    {                                                                                                \
        (void)v;                                                                                     \
        if (c == NULL) return ERROR;                                                                 \
        if (n == 0) return OK;                                                                       \
        shim_log(SHIM(c), ERROR, "%s: this FMU has no String variables (value reference %u)", #name, \
                 vr ? vr[0] : 0u);                                                                   \
        return ERROR;                                                                                \
    }
NO_STRINGS(fmi2GetString, fmi2String)
NO_STRINGS(fmi2SetString, const fmi2String)

static fmi2Status get_state(Shim* s, fmi2FMUstate* state)
{
    if (state == NULL) return unsupported(s, "fmi2GetFMUstate: NULL pointer for the state");
    if (*state != NULL && !pyslave_is_state(*state))
        return unsupported(s, "fmi2GetFMUstate: *FMUstate is not NULL and not a state of this FMU");
    return pyslave_get_state(s->inner, state);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* s) { CALL(c, "fmi2GetFMUstate", get_state(SHIM(c), s)); }
static fmi2Status set_state(Shim* s, fmi2FMUstate state)
{
    if (!pyslave_is_state(state))
        return unsupported(s, "fmi2SetFMUstate: NULL or not a state of this FMU; the instance is unchanged");
    s->x.mode = -1;
    fmi2Status st = error_flag(s, pyslave_set_state(s->inner, state), 1);
    if (st <= WARNING) { /* the call order goes on from the mode the state was taken in, as in IPMC_native */
        int mode = s->x.mode;
        s->mode = s->flag_attached && mode >= S_INSTANTIATED && mode <= S_TERMINATED ? mode : S_STEP;
        s->t_free = 1;
    }
    return st;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { CALL(c, "fmi2SetFMUstate", set_state(SHIM(c), s)); }
/* FMI: the pointer is NULL afterwards; a NULL state is nothing to free */
static fmi2Status free_state(Shim* s, fmi2FMUstate* state)
{
    if (state == NULL) return unsupported(s, "fmi2FreeFMUstate: NULL pointer for the state");
    if (*state == NULL) return OK;
    if (!pyslave_is_state(*state)) return unsupported(s, "fmi2FreeFMUstate: not a state of this FMU");
    pyslave_free_state(s->inner, *state);
    *state = NULL;
    return OK;
}

static fmi2Status state_size(Shim* s, fmi2FMUstate state, size_t* n)
{
    if (!pyslave_is_state(state) || n == NULL)
        return unsupported(s, "fmi2SerializedFMUstateSize: NULL size pointer, or NULL or not a state of this FMU");
    return pyslave_state_size(s->inner, state, n);
}

static fmi2Status serialize(Shim* s, fmi2FMUstate state, fmi2Byte b[], size_t n)
{
    if (!pyslave_is_state(state) || b == NULL)
        return unsupported(s, "fmi2SerializeFMUstate: NULL buffer, or NULL or not a state of this FMU");
    return pyslave_serialize(s->inner, state, b, n);
}

static fmi2Status deserialize(Shim* s, const fmi2Byte b[], size_t n, fmi2FMUstate* state)
{
    if (state == NULL || (b == NULL && n > 0))
        return unsupported(s, "fmi2DeSerializeFMUstate: NULL bytes or state pointer");
    if (*state != NULL && !pyslave_is_state(*state))
        return unsupported(s, "fmi2DeSerializeFMUstate: *FMUstate is not NULL and not a state of this FMU");
    return pyslave_deserialize(s->inner, b ? b : "", n, state);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* s) { CALL(c, "fmi2FreeFMUstate", free_state(SHIM(c), s)); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t* n)
{
    CALL(c, "fmi2SerializedFMUstateSize", state_size(SHIM(c), s, n));
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{
    CALL(c, "fmi2SerializeFMUstate", serialize(SHIM(c), s, b, n));
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate* s)
{
    CALL(c, "fmi2DeSerializeFMUstate", deserialize(SHIM(c), b, n, s));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[])
{
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    CALL(c, "fmi2GetDirectionalDerivative", unsupported(SHIM(c), "fmi2GetDirectionalDerivative is not provided "
                                                                  "(providesDirectionalDerivative = false)"));
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer o[], const fmi2Real v[])
{
    (void)vr; (void)n; (void)o; (void)v;
    CALL(c, "fmi2SetRealInputDerivatives", unsupported(SHIM(c), "fmi2SetRealInputDerivatives is not supported "
                                                                 "(canInterpolateInputs = false)"));
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer o[], fmi2Real v[])
{
    (void)vr; (void)n; (void)o; (void)v;
    CALL(c, "fmi2GetRealOutputDerivatives", unsupported(SHIM(c), "fmi2GetRealOutputDerivatives is not supported "
                                                                  "(maxOutputDerivativeOrder = 0)"));
}

static fmi2Status real_status(Shim* s, const fmi2StatusKind k, fmi2Real* v)
{
    if (v == NULL) return unsupported(s, "fmi2GetRealStatus: NULL value pointer");
    if (k == 2 /* fmi2LastSuccessfulTime */) {
        *v = s->mode == S_STEP || s->mode == S_TERMINATED ? s->t_next : s->t_start;
        return OK;
    }
    shim_log(s, ERROR, "fmi2GetRealStatus: status kind %d is not available (steps are synchronous; "
             "fmi2LastSuccessfulTime is)", (int)k);
    return ERROR;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real* v)
{
    CALL(c, "fmi2GetRealStatus", real_status(SHIM(c), k, v));
}

#define NO_STATUS(name, T)                                                                                   \
    fmi2Status name(fmi2Component c, const fmi2StatusKind k, T* v)                                           \
    {                                                                                                        \
        (void)k; (void)v;                                                                                    \
        CALL(c, #name, unsupported(SHIM(c), #name ": steps are synchronous; there is no pending status to query")); \
    }
NO_STATUS(fmi2GetStatus, fmi2Status)
NO_STATUS(fmi2GetIntegerStatus, fmi2Integer)
NO_STATUS(fmi2GetBooleanStatus, fmi2Boolean)
NO_STATUS(fmi2GetStringStatus, fmi2String)
