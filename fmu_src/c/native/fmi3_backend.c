/* IPMC_native's back end under the prefix of fmi3_inner.h (its be_* names are the prefixed front's): the model
 * behind IPMC3.fmu's FMI 3.0 front. */
#define FMI2_FUNCTION_PREFIX ipmc2_
#include "ipmc_backend.c"
