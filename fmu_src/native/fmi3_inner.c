/* IPMC_native's FMI 2.0 C under the prefix of fmi3_inner.h: the implementation behind IPMC3.fmu's FMI 3.0 front. */
#include "fmi3_inner.h"
#include "ipmc_native.c"
