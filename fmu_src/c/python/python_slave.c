/* The slave object of a Python FMU (python_slave.h): the slave object's methods, called through the
 * embedded Python's C API (python_loader.h), as pythonfmu's protocol names them (setup_experiment, do_step,
 * get_real, _get_fmu_state, _fmu_state_to_bytes, the log queue, ...). */
#define _GNU_SOURCE
#include "python_slave.h"

#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "python_loader.h"

enum { ST_OK = 0, ST_WARNING = 1, ST_DISCARD = 2, ST_ERROR = 3 };

struct PySlave {
    const PyApi* P;
    PyObj* obj;   /* the slave */
    PyObj* queue; /* its log queue (a list the slave appends LogMsg objects to) */
    PyObj* empty; /* () */
    char* folder;
    char* name;
    int visible;
    int interrupted; /* a KeyboardInterrupt was caught in this call: passed on to the host when it ends */
    PySlaveLog log;
    void* ctx;
};

#define STATE_MAGIC 0x50595354u /* "PYST" */
typedef struct {
    uint32_t magic;
    PyObj* obj; /* what _get_fmu_state or _fmu_state_from_bytes returned */
} PyState;

/* Run once per process: make(folder, ...) is the slave class of a module (the subclass of pythonfmu's Fmi2Slave
 * deepest below it, as pythonfmu chooses), made with pythonfmu's keyword arguments; release(folder) ends one
 * instance of that folder.  The build gives an FMU's packages names of their own (fmu_src/build/isolation.py), so
 * FMUs and host never share a module unless they carry the same bytes; when a folder's last instance is freed,
 * every module loaded from it leaves sys.modules and the folder leaves sys.path (the directories the FMUs added
 * for numpy, resources/python_paths.txt, leave when no FMU is left).  The freed folder's modules are kept aside
 * (stash) while the folder exists: a host that instantiates and frees in a loop does not import them afresh each
 * time (which would grow its memory), and they go when the folder is deleted.  One lock serialises make and release:
 * threads instantiating at once must not both take a folder for new. */
static const char* BOOTSTRAP =
    "import sys, os, importlib, threading\n"
    "lock = threading.RLock()\n"
    "live = {}\n"
    "stash = {}\n"
    "extra = []\n"
    "def from_folder(mod, root):\n"
    "    try:\n"
    "        f = getattr(mod, '__file__', None)\n"
    "        if f:\n"
    "            return f.startswith(root)\n"
    "        return any(str(p).startswith(root) for p in list(getattr(mod, '__path__', None) or []))\n"
    "    except Exception:\n"
    "        return False\n"
    "def purge(folder, keep=False):\n"
    "    live.pop(folder, None)\n"
    "    root = os.path.join(folder, '')\n"
    "    doomed = [name for name, mod in list(sys.modules.items()) if mod is not None and from_folder(mod, root)]\n"
    "    mods = {name: sys.modules.pop(name) for name in doomed if name in sys.modules}\n"
    "    if keep:\n"
    "        stash[folder] = mods\n"
    "    gone = [folder] + (extra if not live else [])\n"
    "    for p in gone:\n"
    "        while p in sys.path:\n"
    "            sys.path.remove(p)\n"
    "        sys.path_importer_cache.pop(p, None)\n"
    "    if not live:\n"
    "        del extra[:]\n"
    "    importlib.invalidate_caches()\n"
    "def make(folder, module, name, visible, new):\n"
    "    with lock:\n"
    "        return made(folder, module, name, visible, new)\n"
    "def made(folder, module, name, visible, new):\n"
    "    kept = stash.pop(folder, None)\n"
    "    for gone in [f for f in stash if not os.path.isdir(f)]:\n"
    "        del stash[gone]\n"
    "    first = folder not in live\n"
    "    if first:\n"
    "        live[folder] = 0\n"
    "        before = set(sys.path)\n"
    "        sys.path.insert(0, folder)\n"
    "        if kept and module in kept:\n"
    "            for name, mod in kept.items():\n"
    "                sys.modules.setdefault(name, mod)\n"
    "    try:\n"
    "        try:\n"
    "            mod = importlib.import_module(module)\n"
    "        finally:\n"
    "            if first:\n"
    "                extra.extend(p for p in sys.path if p not in before and p != folder and p not in extra)\n"
    "        best, depth = None, 0\n"
    "        for value in list(vars(mod).values()):\n"
    "            if isinstance(value, type):\n"
    "                names = [c.__name__ for c in value.__mro__]\n"
    "                if 'Fmi2Slave' in names and names.index('Fmi2Slave') > depth:\n"
    "                    best, depth = value, names.index('Fmi2Slave')\n"
    "        if best is None:\n"
    "            raise ImportError('module %s defines no subclass of pythonfmu.Fmi2Slave' % module)\n"
    "        slave = best(instance_name=name, resources=folder, visible=bool(visible))\n"
    "    except BaseException:\n"
    "        if live.get(folder) == 0:\n"
    "            purge(folder)\n"
    "        raise\n"
    "    if new:\n"
    "        live[folder] += 1\n"
    "    return slave\n"
    "def release(folder):\n"
    "    with lock:\n"
    "        if folder in live:\n"
    "            live[folder] -= 1\n"
    "            if live[folder] <= 0:\n"
    "                purge(folder, keep=True)\n";

static PyObj* make_fn = NULL;    /* BOOTSTRAP's make, for the life of the process */
static PyObj* release_fn = NULL; /* and its release */
static pthread_mutex_t boot_lock = PTHREAD_MUTEX_INITIALIZER; /* the first instantiations, from several threads */

static void say(PySlave* s, int status, const char* fmt, ...)
{
    char msg[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (s->log) s->log(s->ctx, status, status >= ST_ERROR ? "logStatusError" : "logStatusWarning", msg);
}

/* the text of a Python object (str()), into out */
static void text_of(const PyApi* P, PyObj* o, char* out, size_t size)
{
    snprintf(out, size, "?");
    if (o == NULL) return;
    PyObj* str = P->Object_Str(o);
    const char* t = str ? P->Unicode_AsUTF8(str) : NULL;
    if (t) snprintf(out, size, "%s", t);
    if (str) P->DecRef(str);
    P->Err_Clear();
}

/* The pending exception as a message, and cleared.  A KeyboardInterrupt is the host's Ctrl-C: the call is
 * abandoned, and the interrupt is raised again for the host when the call ends. */
static void report(PySlave* s, const char* what)
{
    const PyApi* P = s->P;
    PyObj *type = NULL, *value = NULL, *tb = NULL;
    P->Err_Fetch(&type, &value, &tb);
    if (type != NULL && P->Err_GivenExceptionMatches(type, P->KeyboardInterrupt)) {
        s->interrupted = 1;
        say(s, ST_ERROR, "%s was interrupted (Ctrl-C) and abandoned; the instance stays usable", what);
    } else {
        char tname[128] = "an exception", tvalue[1500] = "";
        PyObj* n = type ? P->Object_GetAttrString(type, "__name__") : NULL;
        if (n) text_of(P, n, tname, sizeof tname);
        if (n) P->DecRef(n);
        text_of(P, value, tvalue, sizeof tvalue);
        say(s, ST_ERROR, "%s: the slave raised %s: %s", what, tname, tvalue);
    }
    if (type) P->DecRef(type);
    if (value) P->DecRef(value);
    if (tb) P->DecRef(tb);
    P->Err_Clear();
}

/* the slave's queued messages to the log callback, then the queue emptied */
static void drain(PySlave* s)
{
    const PyApi* P = s->P;
    if (s->queue == NULL) return;
    ssize_t n = P->Sequence_Size(s->queue);
    if (n <= 0) {
        P->Err_Clear();
        return;
    }
    for (ssize_t k = 0; k < n; ++k) {
        PyObj* item = P->Sequence_GetItem(s->queue, k);
        if (item == NULL) break;
        PyObj* st = P->Object_GetAttrString(item, "status");
        PyObj* cat = P->Object_GetAttrString(item, "category");
        PyObj* msg = P->Object_GetAttrString(item, "msg");
        long status = st ? P->Long_AsLong(st) : ST_OK;
        P->Err_Clear();
        char category[128] = "logAll", text[4096] = "";
        if (cat && cat != P->None) text_of(P, cat, category, sizeof category);
        text_of(P, msg, text, sizeof text);
        if (s->log) s->log(s->ctx, (int)(status < 0 || status > 4 ? ST_OK : status), category, text);
        if (st) P->DecRef(st);
        if (cat) P->DecRef(cat);
        if (msg) P->DecRef(msg);
        P->DecRef(item);
    }
    PyObj* clear = P->Object_GetAttrString(s->queue, "clear");
    PyObj* r = clear ? P->Object_Call(clear, s->empty, NULL) : NULL;
    if (r) P->DecRef(r);
    if (clear) P->DecRef(clear);
    P->Err_Clear();
}

/* obj.name(*args): the new result, or NULL after reporting why; args (a new tuple or NULL) is consumed */
static PyObj* call(PySlave* s, const char* what, PyObj* obj, const char* name, PyObj* args)
{
    const PyApi* P = s->P;
    PyObj* r = NULL;
    PyObj* fn = P->Object_GetAttrString(obj, name);
    if (fn != NULL) {
        r = P->Object_Call(fn, args ? args : s->empty, NULL);
        P->DecRef(fn);
    }
    if (args) P->DecRef(args);
    if (r == NULL) report(s, what);
    drain(s);
    return r;
}

/* a tuple of n new references (consumed; NULL if one of them is) */
static PyObj* pack(const PyApi* P, int n, ...)
{
    PyObj* t = P->Tuple_New(n);
    va_list ap;
    va_start(ap, n);
    for (int k = 0; k < n; ++k) {
        PyObj* item = va_arg(ap, PyObj*);
        if (t == NULL || item == NULL) {
            if (item) P->DecRef(item);
            continue;
        }
        P->Tuple_SetItem(t, k, item);
    }
    va_end(ap);
    return t;
}

#define BEGIN(s) int gil_ = (s)->P->GILState_Ensure()
/* the end of every call: a caught Ctrl-C goes back to the host's Python, then the GIL is released */
static int end(PySlave* s, int gil, int status)
{
    if (s->interrupted) {
        s->interrupted = 0;
        s->P->Err_SetInterrupt();
    }
    s->P->GILState_Release(gil);
    return status;
}
#define END(s, status) return end((s), gil_, (status))

/* folder's instance count down by one (BOOTSTRAP's release), under the GIL */
static void release_folder(PySlave* s)
{
    PyObj* args = pack(s->P, 1, s->P->Unicode_FromString(s->folder));
    PyObj* r = args && release_fn ? s->P->Object_Call(release_fn, args, NULL) : NULL;
    if (r) s->P->DecRef(r);
    if (args) s->P->DecRef(args);
    s->P->Err_Clear();
}

/* a new slave object into s->obj (the old one dropped), counted as a new instance of its folder when is_new:
 * 1, or 0 with why */
static int create(PySlave* s, int is_new, char* why, size_t size)
{
    const PyApi* P = s->P;
    PyObj* r = NULL;
    PyObj* queue = NULL;
    char module[256] = "";
    char path[4400];
    snprintf(path, sizeof path, "%s/slavemodule.txt", s->folder);
    FILE* f = fopen(path, "rb");
    size_t n = f ? fread(module, 1, sizeof module - 1, f) : 0;
    if (f) fclose(f);
    module[n] = 0;
    module[strcspn(module, "\r\n ")] = 0;
    PyObj* args = pack(P, 5, P->Unicode_FromString(s->folder), P->Unicode_FromString(module),
                       P->Unicode_FromString(s->name), P->Long_FromLong(s->visible), P->Long_FromLong(is_new));
    if (args != NULL) {
        r = P->Object_Call(make_fn, args, NULL);
        P->DecRef(args);
    }
    if (r != NULL) queue = call(s, "fmi2Instantiate", r, "_get_log_queue", NULL);
    if (r == NULL || queue == NULL) {
        int made = r != NULL;
        PyObj *type = NULL, *value = NULL, *tb = NULL;
        P->Err_Fetch(&type, &value, &tb);
        char tvalue[1500] = "the slave's log queue is missing";
        if (value) text_of(P, value, tvalue, sizeof tvalue);
        snprintf(why, size, "%s", tvalue);
        if (type) P->DecRef(type);
        if (value) P->DecRef(value);
        if (tb) P->DecRef(tb);
        if (r) P->DecRef(r);
        P->Err_Clear();
        if (made && is_new) release_folder(s);
        return 0;
    }
    if (s->obj) P->DecRef(s->obj);
    if (s->queue) P->DecRef(s->queue);
    s->obj = r;
    s->queue = queue;
    return 1;
}

/* BOOTSTRAP run once per process (make_fn, release_fn): 1, or 0 with why.  The lock is taken before the GIL, so
 * that threads instantiating their first FMU at once wait for one another outside Python. */
static int bootstrap(const PyApi* P, char* why, size_t size)
{
    pthread_mutex_lock(&boot_lock);
    if (make_fn == NULL) {
        int gil = P->GILState_Ensure();
        PyObj* g = P->Dict_New();
        if (g != NULL) {
            P->Dict_SetItemString(g, "__builtins__", P->Eval_GetBuiltins());
            PyObj* r = P->Run_StringFlags(BOOTSTRAP, 257 /* Py_file_input */, g, g, NULL);
            if (r) P->DecRef(r);
            release_fn = P->Dict_GetItemString(g, "release"); /* borrowed from g, which is kept for good */
            make_fn = release_fn ? P->Dict_GetItemString(g, "make") : NULL;
            if (make_fn == NULL) P->DecRef(g);
        }
        P->Err_Clear();
        P->GILState_Release(gil);
    }
    int ok = make_fn != NULL;
    pthread_mutex_unlock(&boot_lock);
    if (!ok) snprintf(why, size, "the embedded Python could not run the slave's loader");
    return ok;
}

PySlave* pyslave_new(const char* folder, const char* instance_name, int visible, PySlaveLog log, void* ctx,
                     char* why, size_t size)
{
    const PyApi* P = python_runtime(why, size);
    if (P == NULL) return NULL;
    PySlave* s = (PySlave*)calloc(1, sizeof *s);
    if (s == NULL) {
        snprintf(why, size, "out of memory");
        return NULL;
    }
    s->P = P;
    s->folder = strdup(folder);
    s->name = strdup(instance_name);
    s->visible = visible;
    s->log = log;
    s->ctx = ctx;
    int ok = s->folder != NULL && s->name != NULL && bootstrap(P, why, size);
    int gil = P->GILState_Ensure();
    s->empty = ok ? P->Tuple_New(0) : NULL;
    ok = ok && s->empty != NULL && create(s, 1, why, size);
    if (!ok && s->empty) P->DecRef(s->empty);
    end(s, gil, 0);
    if (!ok) {
        free(s->folder);
        free(s->name);
        free(s);
        return NULL;
    }
    return s;
}

void pyslave_free(PySlave* s)
{
    if (s == NULL) return;
    BEGIN(s);
    if (s->obj) s->P->DecRef(s->obj);
    if (s->queue) s->P->DecRef(s->queue);
    if (s->empty) s->P->DecRef(s->empty);
    release_folder(s);
    end(s, gil_, 0);
    free(s->folder);
    free(s->name);
    free(s);
}

int pyslave_reset(PySlave* s)
{
    char why[1600];
    BEGIN(s);
    if (create(s, 0, why, sizeof why)) END(s, ST_OK);
    say(s, ST_ERROR, "fmi2Reset: the slave could not be made again (%s); the instance is as it was", why);
    END(s, ST_ERROR);
}

/* a call whose result only says whether it raised */
static int plain(PySlave* s, int gil, const char* what, const char* name, PyObj* args)
{
    PyObj* r = call(s, what, s->obj, name, args);
    if (r) s->P->DecRef(r);
    return end(s, gil, r ? ST_OK : ST_ERROR);
}

int pyslave_setup(PySlave* s, int tol_defined, double tol, double t0, int stop_defined, double t1)
{
    BEGIN(s);
    const PyApi* P = s->P;
    PyObj* stop = stop_defined ? P->Float_FromDouble(t1) : (P->IncRef(P->None), P->None);
    PyObj* tolerance = tol_defined ? P->Float_FromDouble(tol) : (P->IncRef(P->None), P->None);
    return plain(s, gil_, "fmi2SetupExperiment", "setup_experiment", pack(P, 3, P->Float_FromDouble(t0), stop,
                                                                          tolerance));
}

int pyslave_enter_init(PySlave* s)
{
    BEGIN(s);
    return plain(s, gil_, "fmi2EnterInitializationMode", "enter_initialization_mode", NULL);
}

int pyslave_exit_init(PySlave* s)
{
    BEGIN(s);
    return plain(s, gil_, "fmi2ExitInitializationMode", "exit_initialization_mode", NULL);
}

int pyslave_terminate(PySlave* s)
{
    BEGIN(s);
    return plain(s, gil_, "fmi2Terminate", "terminate", NULL);
}

int pyslave_do_step(PySlave* s, double t, double h)
{
    BEGIN(s);
    const PyApi* P = s->P;
    PyObj* r = call(s, "fmi2DoStep", s->obj, "do_step", pack(P, 2, P->Float_FromDouble(t), P->Float_FromDouble(h)));
    if (r == NULL) END(s, ST_ERROR);
    int ok = P->Object_IsTrue(r);
    P->DecRef(r);
    P->Err_Clear();
    END(s, ok == 1 ? ST_OK : ST_DISCARD);
}

static PyObj* vr_list(const PyApi* P, const unsigned vr[], size_t n)
{
    PyObj* list = P->List_New((ssize_t)n);
    for (size_t k = 0; list && k < n; ++k) P->List_SetItem(list, (ssize_t)k, P->Long_FromLong((long)vr[k]));
    return list;
}

/* obj.get_<kind>(vrs) with its n results converted by `take` (0 on a value it cannot convert) */
static int get_values(PySlave* s, const char* what, const char* name, const unsigned vr[], size_t n, void* out,
                      int (*take)(const PyApi*, PyObj*, void*, size_t))
{
    BEGIN(s);
    const PyApi* P = s->P;
    PyObj* r = call(s, what, s->obj, name, pack(P, 1, vr_list(P, vr, n)));
    if (r == NULL) END(s, ST_ERROR);
    ssize_t m = P->Sequence_Size(r);
    int ok = m == (ssize_t)n;
    if (!ok) say(s, ST_ERROR, "%s: the slave returned %zd values for %zu value references", what, m, n);
    for (size_t k = 0; ok && k < n; ++k) {
        PyObj* item = P->Sequence_GetItem(r, (ssize_t)k);
        ok = item != NULL && take(P, item, out, k) && P->Err_Occurred() == NULL;
        if (item) P->DecRef(item);
        if (!ok) say(s, ST_ERROR, "%s: the slave's value for value reference %u is not a number", what, vr[k]);
    }
    P->Err_Clear();
    P->DecRef(r);
    END(s, ok ? ST_OK : ST_ERROR);
}

static int take_real(const PyApi* P, PyObj* o, void* out, size_t k)
{
    ((double*)out)[k] = P->Float_AsDouble(o);
    return 1;
}

static int take_integer(const PyApi* P, PyObj* o, void* out, size_t k)
{
    ((int*)out)[k] = (int)P->Long_AsLong(o);
    return 1;
}

static int take_boolean(const PyApi* P, PyObj* o, void* out, size_t k)
{
    int t = P->Object_IsTrue(o);
    ((int*)out)[k] = t == 1;
    return t >= 0;
}

int pyslave_get_real(PySlave* s, const unsigned vr[], size_t n, double v[])
{
    return get_values(s, "fmi2GetReal", "get_real", vr, n, v, take_real);
}

int pyslave_get_integer(PySlave* s, const unsigned vr[], size_t n, int v[])
{
    return get_values(s, "fmi2GetInteger", "get_integer", vr, n, v, take_integer);
}

int pyslave_get_boolean(PySlave* s, const unsigned vr[], size_t n, int v[])
{
    return get_values(s, "fmi2GetBoolean", "get_boolean", vr, n, v, take_boolean);
}

/* obj.set_<kind>(vrs, values), the values made by `make` */
static int set_values(PySlave* s, const char* what, const char* name, const unsigned vr[], size_t n, const void* in,
                      PyObj* (*make)(const PyApi*, const void*, size_t))
{
    BEGIN(s);
    const PyApi* P = s->P;
    PyObj* values = P->List_New((ssize_t)n);
    for (size_t k = 0; values && k < n; ++k) P->List_SetItem(values, (ssize_t)k, make(P, in, k));
    return plain(s, gil_, what, name, pack(P, 2, vr_list(P, vr, n), values));
}

static PyObj* make_real(const PyApi* P, const void* in, size_t k) { return P->Float_FromDouble(((const double*)in)[k]); }
static PyObj* make_integer(const PyApi* P, const void* in, size_t k) { return P->Long_FromLong(((const int*)in)[k]); }
static PyObj* make_boolean(const PyApi* P, const void* in, size_t k) { return P->Bool_FromLong(((const int*)in)[k]); }

int pyslave_set_real(PySlave* s, const unsigned vr[], size_t n, const double v[])
{
    return set_values(s, "fmi2SetReal", "set_real", vr, n, v, make_real);
}

int pyslave_set_integer(PySlave* s, const unsigned vr[], size_t n, const int v[])
{
    return set_values(s, "fmi2SetInteger", "set_integer", vr, n, v, make_integer);
}

int pyslave_set_boolean(PySlave* s, const unsigned vr[], size_t n, const int v[])
{
    return set_values(s, "fmi2SetBoolean", "set_boolean", vr, n, v, make_boolean);
}

/* ---------------- FMU states ---------------- */

int pyslave_is_state(const void* state) { return state != NULL && ((const PyState*)state)->magic == STATE_MAGIC; }

/* the state object into *state (a new handle if *state is NULL, else the handle's object replaced) */
static int keep_state(PySlave* s, PyObj* obj, void** state)
{
    PyState* st = (PyState*)*state;
    if (st == NULL) {
        st = (PyState*)calloc(1, sizeof *st);
        if (st == NULL) {
            s->P->DecRef(obj);
            say(s, ST_ERROR, "out of memory for an FMU state");
            return ST_ERROR;
        }
        st->magic = STATE_MAGIC;
        *state = st;
    } else if (st->obj) {
        s->P->DecRef(st->obj);
    }
    st->obj = obj;
    return ST_OK;
}

int pyslave_get_state(PySlave* s, void** state)
{
    BEGIN(s);
    PyObj* r = call(s, "fmi2GetFMUstate", s->obj, "_get_fmu_state", NULL);
    END(s, r ? keep_state(s, r, state) : ST_ERROR);
}

int pyslave_set_state(PySlave* s, const void* state)
{
    BEGIN(s);
    const PyApi* P = s->P;
    PyObj* obj = ((const PyState*)state)->obj;
    P->IncRef(obj);
    return plain(s, gil_, "fmi2SetFMUstate", "_set_fmu_state", pack(P, 1, obj));
}

void pyslave_free_state(PySlave* s, void* state)
{
    PyState* st = (PyState*)state;
    BEGIN(s);
    if (st->obj) s->P->DecRef(st->obj);
    end(s, gil_, 0);
    *(volatile uint32_t*)&st->magic = 0; /* volatile: not a dead store before free() */
    free(st);
}

/* the state's bytes (_fmu_state_to_bytes), a new reference, or NULL after reporting why */
static PyObj* state_bytes(PySlave* s, const char* what, const void* state)
{
    const PyApi* P = s->P;
    PyObj* obj = ((const PyState*)state)->obj;
    P->IncRef(obj);
    return call(s, what, s->obj, "_fmu_state_to_bytes", pack(P, 1, obj));
}

/* the state's serialised bytes: their number into *size, and the bytes into `bytes` unless it is NULL */
static int serialised(PySlave* s, const char* what, const void* state, char* bytes, size_t* size)
{
    BEGIN(s);
    const PyApi* P = s->P;
    PyObj* b = state_bytes(s, what, state);
    char* data = NULL;
    ssize_t n = 0;
    int ok = b != NULL && P->Bytes_AsStringAndSize(b, &data, &n) == 0;
    if (b && !ok) say(s, ST_ERROR, "%s: the slave's serialised state is not bytes", what);
    if (ok && bytes != NULL && (size_t)n > *size) {
        say(s, ST_ERROR, "%s: the buffer holds %zu bytes, the state needs %zd (fmi2SerializedFMUstateSize)", what,
            *size, n);
        ok = 0;
    }
    if (ok && bytes != NULL) memcpy(bytes, data, (size_t)n);
    if (ok) *size = (size_t)n;
    if (b) P->DecRef(b);
    P->Err_Clear();
    END(s, ok ? ST_OK : ST_ERROR);
}

int pyslave_state_size(PySlave* s, const void* state, size_t* size)
{
    return serialised(s, "fmi2SerializedFMUstateSize", state, NULL, size);
}

int pyslave_serialize(PySlave* s, const void* state, char bytes[], size_t size)
{
    return serialised(s, "fmi2SerializeFMUstate", state, bytes, &size);
}

int pyslave_deserialize(PySlave* s, const char bytes[], size_t size, void** state)
{
    BEGIN(s);
    const PyApi* P = s->P;
    PyObj* r = call(s, "fmi2DeSerializeFMUstate", s->obj, "_fmu_state_from_bytes",
                    pack(P, 1, P->Bytes_FromStringAndSize(bytes, (ssize_t)size)));
    END(s, r ? keep_state(s, r, state) : ST_ERROR);
}
