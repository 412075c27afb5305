/* The embedded Python of the Python FMUs (python_loader.h): which libpython, its start, its C API.
 *
 * Compile-time definitions (fmu_src/build/python_binary.py):
 *   IPMC_LIBPYTHON   colon-separated libpython candidates (absolute paths, then sonames)
 *   IPMC_PYTHONHOME  sys.base_prefix of the building interpreter
 *   IPMC_PY_VERSION  its "major.minor"
 */
#define _GNU_SOURCE
#include "python_loader.h"

#include <dirent.h>
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <wchar.h>

static PyApi api;
static int api_ready = 0;
static char load_error[2048] = "";
static char chosen[4096] = ""; /* the interpreter in use, for messages */

const char* python_chosen(void) { return chosen; }

static void* sym(const char* name) { return dlsym(RTLD_DEFAULT, name); }

static int is_dir(const char* path)
{
    DIR* d = opendir(path); /* not stat(): its symbol is GLIBC_2.33 */
    if (d == NULL) return 0;
    closedir(d);
    return 1;
}

static void set_home(void* py)
{
    static wchar_t* home = NULL;
    int (*is_init)(void) = (int (*)(void))dlsym(py, "Py_IsInitialized");
    void (*set_home_fn)(const wchar_t*) = (void (*)(const wchar_t*))dlsym(py, "Py_SetPythonHome");
    wchar_t* (*decode)(const char*, size_t*) = (wchar_t * (*)(const char*, size_t*)) dlsym(py, "Py_DecodeLocale");
    if (is_init == NULL || is_init()) return;
    if (set_home_fn != NULL && decode != NULL) {
        if (home == NULL) home = decode(IPMC_PYTHONHOME, NULL);
        if (home != NULL) set_home_fn(home);
    } else {
        setenv("PYTHONHOME", IPMC_PYTHONHOME, 0);
    }
}

/* IPMC_PYTHON names the Python to embed: an interpreter (.../bin/python3) or a prefix (a venv or an
 * installation).  Its libpython is loaded and the interpreter is told its program name, so that it finds its
 * own prefix, venv (pyvenv.cfg) and site-packages, as that interpreter would.  The build's Python is the
 * fallback when the variable is not set. */
static void set_program_name(void* py, const char* exe)
{
    static wchar_t* name = NULL;
    void (*set_name)(const wchar_t*) = (void (*)(const wchar_t*))dlsym(py, "Py_SetProgramName");
    wchar_t* (*decode)(const char*, size_t*) = (wchar_t * (*)(const char*, size_t*)) dlsym(py, "Py_DecodeLocale");
    if (set_name == NULL || decode == NULL) return;
    if (name == NULL) name = decode(exe, NULL);
    if (name != NULL) set_name(name);
}

static void parent_dir(char* path) /* in place: /a/b/c -> /a/b */
{
    char* slash = strrchr(path, '/');
    if (slash != NULL && slash != path) *slash = '\0';
}

/* 1: loaded; 0: IPMC_PYTHON is set but unusable (load_error says why); -1: not set */
static int load_named_python(void)
{
    const char* v = getenv("IPMC_PYTHON");
    if (v == NULL || v[0] == '\0') return -1;
    char exe[4096], prefix[4096], base[4096], lib[4400];
    if (access(v, F_OK) != 0) {
        snprintf(load_error, sizeof load_error, "IPMC_PYTHON=%s: no such file or folder; name a Python %s interpreter "
                 "(.../bin/python3) or its prefix", v, IPMC_PY_VERSION);
        return 0;
    }
    if (is_dir(v)) {
        snprintf(prefix, sizeof prefix, "%s", v);
        snprintf(exe, sizeof exe, "%s/bin/python%s", v, IPMC_PY_VERSION);
        if (access(exe, F_OK) != 0) snprintf(exe, sizeof exe, "%s/bin/python3", v);
    } else {
        snprintf(exe, sizeof exe, "%s", v);
        snprintf(prefix, sizeof prefix, "%s", v);
        parent_dir(prefix);
        parent_dir(prefix);
    }
    snprintf(base, sizeof base, "%s", prefix);
    snprintf(lib, sizeof lib, "%s/pyvenv.cfg", prefix); /* a venv: its base installation holds libpython */
    FILE* cfg = fopen(lib, "r");
    if (cfg != NULL) {
        char line[4200];
        while (fgets(line, sizeof line, cfg)) {
            char* eq = strchr(line, '=');
            if (strncmp(line, "home", 4) != 0 || eq == NULL) continue;
            char* h = eq + 1;
            while (*h == ' ') ++h;
            h[strcspn(h, "\r\n")] = '\0';
            snprintf(base, sizeof base, "%s", h);
            parent_dir(base); /* home is the base's bin/ */
        }
        fclose(cfg);
    }
    static const char* forms[] = {"%s/lib/libpython%s.so.1.0", "%s/lib/libpython%s.so",
                                  "%s/lib/x86_64-linux-gnu/libpython%s.so.1.0", "%s/lib/aarch64-linux-gnu/libpython%s.so.1.0"};
    for (size_t k = 0; k < sizeof forms / sizeof forms[0]; ++k) {
        snprintf(lib, sizeof lib, forms[k], base, IPMC_PY_VERSION);
        void* py = dlopen(lib, RTLD_NOW | RTLD_GLOBAL);
        if (py == NULL) continue;
        set_program_name(py, exe);
        snprintf(chosen, sizeof chosen, "%.4000s (IPMC_PYTHON)", exe);
        return 1;
    }
    snprintf(load_error, sizeof load_error, "IPMC_PYTHON=%.500s: no libpython%s.so in %.500s/lib; this FMU embeds Python %s "
             "and needs that Python built as a shared library (Debian/Ubuntu: apt install libpython%s)", v,
             IPMC_PY_VERSION, base, IPMC_PY_VERSION, IPMC_PY_VERSION);
    return 0;
}

static int load_python(void)
{
    if (sym("Py_IsInitialized") != NULL) { /* Python host: use its runtime */
        snprintf(chosen, sizeof chosen, "the host's own Python");
        return 1;
    }
    int named = load_named_python();
    if (named >= 0) return named;
    char candidates[] = IPMC_LIBPYTHON;
    for (char* tok = strtok(candidates, ":"); tok != NULL; tok = strtok(NULL, ":")) {
        void* py = dlopen(tok, RTLD_NOW | RTLD_GLOBAL);
        if (py == NULL) continue;
        /* The interpreter derives its home from "python3" on PATH, which may be another
         * installation; the build's own libpython gets the build's home (its stdlib). */
        if (strncmp(tok, IPMC_PYTHONHOME "/", strlen(IPMC_PYTHONHOME) + 1) == 0) set_home(py);
        snprintf(chosen, sizeof chosen, "%s (the build's)", tok);
        return 1;
    }
    snprintf(load_error, sizeof load_error, "cannot load a Python %s runtime; tried %s (%s); set IPMC_PYTHON to a "
             "Python %s interpreter with numpy (.../bin/python3) or its prefix", IPMC_PY_VERSION, IPMC_LIBPYTHON,
             dlerror(), IPMC_PY_VERSION);
    return 0;
}

/* every function of PyApi by its C name; 0 with load_error naming the first one missing */
static int resolve(void)
{
#define R(field, name)                                                                                     \
    if ((*(void**)&api.field = sym(name)) == NULL) {                                                      \
        snprintf(load_error, sizeof load_error, "the Python runtime (%.1000s) lacks %s", chosen, name);         \
        return 0;                                                                                          \
    }
    R(GILState_Ensure, "PyGILState_Ensure") R(GILState_Release, "PyGILState_Release")
    R(Import_ImportModule, "PyImport_ImportModule") R(Object_GetAttrString, "PyObject_GetAttrString")
    R(Object_SetAttrString, "PyObject_SetAttrString") R(Object_Call, "PyObject_Call") R(Object_Str, "PyObject_Str")
    R(Object_IsTrue, "PyObject_IsTrue") R(Tuple_New, "PyTuple_New") R(Tuple_SetItem, "PyTuple_SetItem")
    R(List_New, "PyList_New") R(List_SetItem, "PyList_SetItem") R(Sequence_Size, "PySequence_Size")
    R(Sequence_GetItem, "PySequence_GetItem") R(Float_FromDouble, "PyFloat_FromDouble")
    R(Float_AsDouble, "PyFloat_AsDouble") R(Long_FromLong, "PyLong_FromLong") R(Long_AsLong, "PyLong_AsLong")
    R(Bool_FromLong, "PyBool_FromLong") R(Unicode_FromString, "PyUnicode_FromString")
    R(Unicode_AsUTF8, "PyUnicode_AsUTF8") R(Bytes_FromStringAndSize, "PyBytes_FromStringAndSize")
    R(Bytes_AsStringAndSize, "PyBytes_AsStringAndSize") R(Dict_New, "PyDict_New")
    R(Dict_SetItemString, "PyDict_SetItemString") R(Dict_GetItemString, "PyDict_GetItemString")
    R(Eval_GetBuiltins, "PyEval_GetBuiltins") R(Run_StringFlags, "PyRun_StringFlags")
    R(Err_Occurred, "PyErr_Occurred") R(Err_Fetch, "PyErr_Fetch") R(Err_Clear, "PyErr_Clear")
    R(Err_GivenExceptionMatches, "PyErr_GivenExceptionMatches") R(Err_SetInterrupt, "PyErr_SetInterrupt")
    R(IncRef, "Py_IncRef") R(DecRef, "Py_DecRef") R(None, "_Py_NoneStruct")
#undef R
    PyObj** kbi = (PyObj**)sym("PyExc_KeyboardInterrupt");
    if (kbi == NULL || *kbi == NULL) {
        snprintf(load_error, sizeof load_error, "the Python runtime (%.1000s) lacks PyExc_KeyboardInterrupt", chosen);
        return 0;
    }
    api.KeyboardInterrupt = *kbi;
    return 1;
}

/* Start the interpreter if no one has: without Python's signal handlers (Ctrl-C stays the host's), the GIL
 * released.  It is never finalised: another FMU of the process may still run Python, and exit ends it. */
static int start(void)
{
    int (*is_init)(void) = (int (*)(void))sym("Py_IsInitialized");
    void (*init)(int) = (void (*)(int))sym("Py_InitializeEx");
    void* (*save)(void) = (void* (*)(void))sym("PyEval_SaveThread");
    if (is_init == NULL || init == NULL || save == NULL) {
        snprintf(load_error, sizeof load_error, "the Python runtime (%.1000s) cannot be started (no Py_InitializeEx)",
                 chosen);
        return 0;
    }
    if (is_init()) return 1;
    init(0);
    if (!is_init()) {
        snprintf(load_error, sizeof load_error, "Python %s (%.1000s) did not start", IPMC_PY_VERSION, chosen);
        return 0;
    }
    save();
    return 1;
}

/* the first loads from several threads at once: one starts Python, the others wait for it */
static pthread_mutex_t runtime_lock = PTHREAD_MUTEX_INITIALIZER;

const PyApi* python_runtime(char* why, size_t size)
{
    pthread_mutex_lock(&runtime_lock);
    if (!api_ready) {
        if (load_python() && start() && resolve()) {
            /* stay mapped until exit: unloading this FMU must not unload code an interpreter thread may run */
            Dl_info info;
            if (dladdr((void*)&python_runtime, &info) != 0 && info.dli_fname != NULL)
                dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
            api_ready = 1;
        }
    }
    int ready = api_ready;
    if (!ready) snprintf(why, size, "%s", load_error);
    pthread_mutex_unlock(&runtime_lock);
    return ready ? &api : NULL;
}

void python_pin_thread(void)
{
    static __thread int pinned = 0;
    if (pinned || !api_ready) return;
    void* (*save)(void) = (void* (*)(void))sym("PyEval_SaveThread");
    void* (*this_state)(void) = (void* (*)(void))sym("PyGILState_GetThisThreadState");
    if (save == NULL || this_state == NULL) return;
    pinned = 1;
    if (this_state() != NULL) return; /* a Python thread (Python host): it has its own state */
    api.GILState_Ensure();
    save();
}

static const char* DIAGNOSIS =
    "import sys, os, importlib\n"
    "lacks = []\n"
    "try:\n"
    "    import numpy\n"
    "except BaseException as e:\n"
    "    lacks.append('numpy cannot be imported (%s: %s)' % (type(e).__name__, e))\n"
    "if not lacks:\n"
    "    try:\n"
    "        sys.path.insert(0, folder)\n"
    "        with open(os.path.join(folder, 'slavemodule.txt')) as f:\n"
    "            importlib.import_module(f.readline().strip())\n"
    "    except BaseException as e:\n"
    "        lacks.append('the slave module cannot be imported (%s: %s)' % (type(e).__name__, e))\n"
    "    finally:\n"
    "        sys.path.remove(folder)\n"
    "        for name, mod in list(sys.modules.items()):\n"
    "            if (getattr(mod, '__file__', None) or '').startswith(os.path.join(folder, '')):\n"
    "                del sys.modules[name]\n"
    "report = '; '.join(lacks) or 'the slave class could not be created'\n"
    "report += '; Python %s, prefix %s; sys.path = %s' % (sys.version.split()[0], sys.prefix, sys.path)\n";

void python_diagnose(const char* folder, char* out, size_t size)
{
    snprintf(out, size, "the embedded Python did not start");
    if (!api_ready) return;
    int gil = api.GILState_Ensure();
    PyObj* g = api.Dict_New();
    PyObj* f = api.Unicode_FromString(folder);
    if (g != NULL && f != NULL) {
        api.Dict_SetItemString(g, "__builtins__", api.Eval_GetBuiltins());
        api.Dict_SetItemString(g, "folder", f);
        PyObj* r = api.Run_StringFlags(DIAGNOSIS, 257 /* Py_file_input */, g, g, NULL);
        PyObj* rep = api.Dict_GetItemString(g, "report");
        const char* text = rep ? api.Unicode_AsUTF8(rep) : NULL;
        snprintf(out, size, "%s", text ? text : "the diagnosis itself failed");
        if (r) api.DecRef(r);
    }
    api.Err_Clear();
    if (f) api.DecRef(f);
    if (g) api.DecRef(g);
    api.GILState_Release(gil);
}
