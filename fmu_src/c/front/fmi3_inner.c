/* The one FMI 2.0 front under the prefix of fmi3_inner.h, with IPMC_native's back end (ipmc_backend.c, linked
 * beside it): the implementation behind IPMC3.fmu's FMI 3.0 front. */
#include "fmi3_inner.h"
#include "fmi2_front.c"
