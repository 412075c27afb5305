/* The slave object of a Python FMU: one pythonfmu slave object (a subclass of pythonfmu's Fmi2Slave, found
 * in the module resources/slavemodule.txt names) driven through the embedded Python's C API (python_loader.h).
 *
 * The front (front/fmi2_front.c) checks every argument and the call order before a call gets here; this file only turns
 * a call into the slave's method and its result back into C values.  No Python exception escapes: it becomes
 * fmi2Error with a message, and the object stays usable.  A Ctrl-C (KeyboardInterrupt) abandons the call with
 * fmi2Error and is passed on to the host's Python, which sees it as its own right after the call.
 */
#ifndef IPMC_PYTHON_SLAVE_H
#define IPMC_PYTHON_SLAVE_H

#include <stddef.h>

/* where the slave's messages (its log queue) and the back end's own go: status 0 OK .. 4 Fatal */
#pragma GCC visibility push(hidden) /* the back end is the front's alone: only fmi2* is exported */

typedef void (*PySlaveLog)(void* ctx, int status, const char* category, const char* message);

typedef struct PySlave PySlave;

/* the slave object of resources/ `folder`, or NULL with `why` (numpy or the module cannot be imported, ...) */
PySlave* pyslave_new(const char* folder, const char* instance_name, int visible, PySlaveLog log, void* ctx,
                     char* why, size_t size);
void pyslave_free(PySlave* s);

/* every call below returns an FMI status: 0 OK, 1 Warning, 2 Discard (do_step returned False), 3 Error */
int pyslave_reset(PySlave* s); /* a new slave object, as fmi2Instantiate made it */
int pyslave_setup(PySlave* s, int tol_defined, double tol, double t0, int stop_defined, double t1);
int pyslave_enter_init(PySlave* s);
int pyslave_exit_init(PySlave* s);
int pyslave_do_step(PySlave* s, double t, double h);
int pyslave_terminate(PySlave* s);
int pyslave_get_real(PySlave* s, const unsigned vr[], size_t n, double v[]);
int pyslave_set_real(PySlave* s, const unsigned vr[], size_t n, const double v[]);
int pyslave_get_integer(PySlave* s, const unsigned vr[], size_t n, int v[]);
int pyslave_set_integer(PySlave* s, const unsigned vr[], size_t n, const int v[]);
int pyslave_get_boolean(PySlave* s, const unsigned vr[], size_t n, int v[]);
int pyslave_set_boolean(PySlave* s, const unsigned vr[], size_t n, const int v[]);

/* FMU states: opaque handles made here (a checked magic, the slave's state object) */
int pyslave_is_state(const void* state);
int pyslave_get_state(PySlave* s, void** state); /* *state NULL: a new one; else overwritten */
int pyslave_set_state(PySlave* s, const void* state);
void pyslave_free_state(PySlave* s, void* state);
int pyslave_state_size(PySlave* s, const void* state, size_t* size);
int pyslave_serialize(PySlave* s, const void* state, char bytes[], size_t size);
int pyslave_deserialize(PySlave* s, const char bytes[], size_t size, void** state);

#pragma GCC visibility pop

#endif
