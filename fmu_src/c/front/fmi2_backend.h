/* The back end of an FMU on the one FMI 2.0 front (fmi2_front.c).
 *
 * The front owns everything FMI asks of a call before the model sees it: the instance and its magic, the call
 * order (an allowed-state mask per call), every argument (NULL pointers, value references, types, causalities,
 * sets of fixed parameters after initialisation, NaN and infinity, step sizes, communication points, the stop
 * time), logging and its categories, and the FMU-state handles' bookkeeping.  A back end only computes: it is
 * called with arguments the front has checked, in an order the front allows, and answers with a status:
 * BE_OK, BE_WARNING, BE_DISCARD or BE_ERROR (after logging why with front_log).  A refused call changes nothing.
 *
 * One back end is linked into each FMU: the Python FMUs' (python_backend.c, the slave in the embedded
 * interpreter), the IPMC plant's and the bench FMUs' (native/, casadi-generated C on a value array).
 */
#ifndef IPMC_FMI2_BACKEND_H
#define IPMC_FMI2_BACKEND_H

#include <stdarg.h>
#include <stddef.h>

#include "fmi2_prefix.h" /* FMI2_FUNCTION_PREFIX renames these names too */

enum { BE_OK = 0, BE_WARNING = 1, BE_DISCARD = 2, BE_ERROR = 3 };

/* the call order the front keeps; a back end's FMU state stores the one it was taken in */
enum { MODE_INSTANTIATED = 1, MODE_INIT = 2, MODE_STEP = 4, MODE_TERMINATED = 8, MODE_EVENT = 16, MODE_CONT = 32 };

typedef struct Front Front; /* the instance, opaque to the back end */

/* a message to the host, subject to the log settings (errors always pass); printf-style, and with a va_list */
void front_log(Front* f, int status, const char* category, const char* fmt, ...);
void front_vlog(Front* f, int status, const char* category, const char* fmt, va_list ap);
/* the instance's mode (MODE_*), and the end of its last step (the start time before the first) */
int front_mode(const Front* f);
double front_time(const Front* f);

/* fmi2Instantiate, its arguments checked: the back end's instance, or NULL after logging why.
 * resources: the resources/ folder as a local path (NULL if the FMU declares it needs none). */
void* be_new(Front* f, const char* resources, const char* instance_name, int visible);
void be_free(void* b);
int be_reset(void* b);
int be_setup(void* b, int tol_defined, double tol, double t0, int stop_defined, double t1);
int be_enter_init(void* b);
int be_exit_init(void* b, double t0);
int be_do_step(void* b, double t, double h);
int be_terminate(void* b);

/* values by checked value references of the right type; sets only of inputs and parameters the mode allows,
 * reals finite */
int be_get_real(void* b, const unsigned vr[], size_t n, double v[]);
int be_set_real(void* b, const unsigned vr[], size_t n, const double v[]);
int be_get_integer(void* b, const unsigned vr[], size_t n, int v[]);
int be_set_integer(void* b, const unsigned vr[], size_t n, const int v[]);
int be_get_boolean(void* b, const unsigned vr[], size_t n, int v[]);
int be_set_boolean(void* b, const unsigned vr[], size_t n, const int v[]);

/* FMU states, opaque to the front: be_is_state tells one of this back end's from anything else */
int be_is_state(const void* state);
int be_get_state(void* b, void** state); /* *state NULL: a new one; else one of be_is_state, overwritten */
/* restore; *mode: the MODE_* the state was taken in (0: not known, the front keeps stepping); *time: the end of
 * the last step in the state (NaN: not known, the front keeps its own) */
int be_set_state(void* b, const void* state, int* mode, double* time);
void be_free_state(void* b, void* state);
int be_state_size(void* b, const void* state, size_t* size);
int be_serialize(void* b, const void* state, char bytes[], size_t size);
int be_deserialize(void* b, const char bytes[], size_t size, void** state);

/* Model Exchange (a back end whose FMU declares it; the front compiles these calls with FRONT_MODEL_EXCHANGE):
 * the instance was made for it; the time; the continuous states, set and read; their derivatives, the event
 * indicators and the states' nominal values; at an event, whether the right-hand side jumped since the last.  Array lengths are the FMU's, checked by the front; states finite. */
void be_me_instantiated(void* b);
int be_me_set_time(void* b, double t);
int be_me_set_states(void* b, const double x[], size_t n);
int be_me_get_states(void* b, double x[], size_t n);
int be_me_derivatives(void* b, double dx[], size_t n);
int be_me_event_indicators(void* b, double z[], size_t n);
int be_me_nominals(void* b, double x[], size_t n);
int be_me_restart(void* b);

#endif
