/* A model on the value array of native/array_backend.c (the one front's back end of the bench and controller FMUs).
 *
 * The front owns the FMI call sequence, every argument check (value references, types, causalities, NaN,
 * parameter ranges from fmi2_cs_vars.h), logging and FMU states; the back end only computes, on the front's
 * value array v (indexed by value reference: inputs and parameters in, outputs out).  Its state is plain bytes
 * (no pointers), so that an FMU state is a copy.  A message for the host goes into msg (size bytes).
 */
#ifndef FMI2_CS_BACKEND_H
#define FMI2_CS_BACKEND_H

#include <stddef.h>

#include "fmi2_prefix.h" /* FMI2_FUNCTION_PREFIX renames these names too */

enum { BACKEND_OK = 0, BACKEND_WARNING = 1, BACKEND_ERROR = 2 };

/* bytes of the back end's state */
size_t backend_size(void);
/* at fmi2Instantiate: NULL, or why this build cannot run */
const char* backend_check(void);
/* at fmi2ExitInitializationMode, every parameter in range: set the state up for v, write the initial outputs */
int backend_init(void* state, double* v, double t0, char* msg, size_t size);
/* one communication step from t to t + h: read the inputs in v, write the outputs into v */
int backend_step(void* state, double* v, double t, double h, char* msg, size_t size);

#endif
