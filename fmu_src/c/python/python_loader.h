/* The embedded Python of the Python FMUs: finding and starting libpython, and the part of its C API the
 * back end (python_backend.c) uses, resolved at run time.
 *
 * Nothing here links against libpython or includes Python.h: one binary serves any Python of the build's
 * "major.minor" that the host process already runs (fmpy) or that the loader finds (IPMC_PYTHON, the build's
 * own, then by soname).  Objects are opaque pointers (PyObject*).
 */
#ifndef IPMC_PYTHON_LOADER_H
#define IPMC_PYTHON_LOADER_H

#include <stddef.h>
#include <sys/types.h>

/* The Linux binaries need no glibc symbol newer than 2.17: dlopen and its kin moved into libc with version
 * GLIBC_2.34, whose libc still exports the old versions (every translation unit that calls them includes this). */
#if defined(__x86_64__) && defined(__GLIBC__)
__asm__(".symver dlopen,dlopen@GLIBC_2.2.5");
__asm__(".symver dlsym,dlsym@GLIBC_2.2.5");
__asm__(".symver dlerror,dlerror@GLIBC_2.2.5");
__asm__(".symver dladdr,dladdr@GLIBC_2.2.5");
#endif

#pragma GCC visibility push(hidden) /* the back end is the front's alone: only fmi2* is exported */

typedef void PyObj;

typedef struct {
    int (*GILState_Ensure)(void);
    void (*GILState_Release)(int);
    PyObj* (*Import_ImportModule)(const char*);
    PyObj* (*Object_GetAttrString)(PyObj*, const char*);
    int (*Object_SetAttrString)(PyObj*, const char*, PyObj*);
    PyObj* (*Object_Call)(PyObj*, PyObj*, PyObj*);
    PyObj* (*Object_Str)(PyObj*);
    int (*Object_IsTrue)(PyObj*);
    PyObj* (*Tuple_New)(ssize_t);
    int (*Tuple_SetItem)(PyObj*, ssize_t, PyObj*);
    PyObj* (*List_New)(ssize_t);
    int (*List_SetItem)(PyObj*, ssize_t, PyObj*);
    ssize_t (*Sequence_Size)(PyObj*);
    PyObj* (*Sequence_GetItem)(PyObj*, ssize_t);
    PyObj* (*Float_FromDouble)(double);
    double (*Float_AsDouble)(PyObj*);
    PyObj* (*Long_FromLong)(long);
    long (*Long_AsLong)(PyObj*);
    PyObj* (*Bool_FromLong)(long);
    PyObj* (*Unicode_FromString)(const char*);
    const char* (*Unicode_AsUTF8)(PyObj*);
    PyObj* (*Bytes_FromStringAndSize)(const char*, ssize_t);
    int (*Bytes_AsStringAndSize)(PyObj*, char**, ssize_t*);
    PyObj* (*Dict_New)(void);
    int (*Dict_SetItemString)(PyObj*, const char*, PyObj*);
    PyObj* (*Dict_GetItemString)(PyObj*, const char*);
    PyObj* (*Eval_GetBuiltins)(void);
    PyObj* (*Run_StringFlags)(const char*, int, PyObj*, PyObj*, void*);
    PyObj* (*Err_Occurred)(void);
    void (*Err_Fetch)(PyObj**, PyObj**, PyObj**);
    void (*Err_Clear)(void);
    int (*Err_GivenExceptionMatches)(PyObj*, PyObj*);
    void (*Err_SetInterrupt)(void);
    void (*IncRef)(PyObj*);
    void (*DecRef)(PyObj*);
    PyObj* None;              /* &_Py_NoneStruct */
    PyObj* KeyboardInterrupt; /* PyExc_KeyboardInterrupt */
} PyApi;

/* The running interpreter's API, loading and starting one if the process has none: NULL with `why` filled if no
 * Python IPMC_PY_VERSION can be loaded (IPMC_PYTHON names one that is unusable, none is installed, ...). */
const PyApi* python_runtime(char* why, size_t size);

/* which interpreter is in use, for messages ("the host's own Python", ".../libpython3.11.so.1.0 (the build's)") */
const char* python_chosen(void);

/* Give the calling thread one Python thread state for good (a thread of a non-Python host would otherwise make
 * and drop one in every call, which costs more than a model step); the GIL stays released between calls. */
void python_pin_thread(void);

/* Why the slave cannot be created from `folder`, asked of the embedded Python itself: what it lacks (numpy,
 * the slave module's imports), its version, prefix and sys.path. */
void python_diagnose(const char* folder, char* out, size_t size);

#pragma GCC visibility pop

#endif
