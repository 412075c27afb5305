/* FMI2_FUNCTION_PREFIX for the front's sources: compiled with -DFMI2_FUNCTION_PREFIX=my_, every fmi2* function
 * is defined as my_fmi2*, so that two FMUs' sources can be linked into one program (FMI 2.0, 2.1.2).  The
 * standard's fmi2Functions.h does this too, but fmpy's copy of it, which the build uses, does not: the renaming
 * is done here, after it, for the co-simulation functions the front defines. */
#ifndef IPMC_FMI2_PREFIX_H
#define IPMC_FMI2_PREFIX_H
#include "fmi2Functions.h"
#ifdef FMI2_FUNCTION_PREFIX
#define FMI2_PREFIX_PASTE_(a, b) a##b
#define FMI2_PREFIX_PASTE(a, b) FMI2_PREFIX_PASTE_(a, b)
#undef fmi2GetTypesPlatform
#define fmi2GetTypesPlatform FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetTypesPlatform)
#undef fmi2GetVersion
#define fmi2GetVersion FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetVersion)
#undef fmi2SetDebugLogging
#define fmi2SetDebugLogging FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2SetDebugLogging)
#undef fmi2Instantiate
#define fmi2Instantiate FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2Instantiate)
#undef fmi2FreeInstance
#define fmi2FreeInstance FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2FreeInstance)
#undef fmi2SetupExperiment
#define fmi2SetupExperiment FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2SetupExperiment)
#undef fmi2EnterInitializationMode
#define fmi2EnterInitializationMode FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2EnterInitializationMode)
#undef fmi2ExitInitializationMode
#define fmi2ExitInitializationMode FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2ExitInitializationMode)
#undef fmi2Terminate
#define fmi2Terminate FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2Terminate)
#undef fmi2Reset
#define fmi2Reset FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2Reset)
#undef fmi2GetReal
#define fmi2GetReal FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetReal)
#undef fmi2GetInteger
#define fmi2GetInteger FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetInteger)
#undef fmi2GetBoolean
#define fmi2GetBoolean FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetBoolean)
#undef fmi2GetString
#define fmi2GetString FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetString)
#undef fmi2SetReal
#define fmi2SetReal FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2SetReal)
#undef fmi2SetInteger
#define fmi2SetInteger FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2SetInteger)
#undef fmi2SetBoolean
#define fmi2SetBoolean FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2SetBoolean)
#undef fmi2SetString
#define fmi2SetString FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2SetString)
#undef fmi2GetFMUstate
#define fmi2GetFMUstate FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetFMUstate)
#undef fmi2SetFMUstate
#define fmi2SetFMUstate FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2SetFMUstate)
#undef fmi2FreeFMUstate
#define fmi2FreeFMUstate FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2FreeFMUstate)
#undef fmi2SerializedFMUstateSize
#define fmi2SerializedFMUstateSize FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2SerializedFMUstateSize)
#undef fmi2SerializeFMUstate
#define fmi2SerializeFMUstate FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2SerializeFMUstate)
#undef fmi2DeSerializeFMUstate
#define fmi2DeSerializeFMUstate FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2DeSerializeFMUstate)
#undef fmi2GetDirectionalDerivative
#define fmi2GetDirectionalDerivative FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetDirectionalDerivative)
#undef fmi2SetRealInputDerivatives
#define fmi2SetRealInputDerivatives FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2SetRealInputDerivatives)
#undef fmi2GetRealOutputDerivatives
#define fmi2GetRealOutputDerivatives FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetRealOutputDerivatives)
#undef fmi2DoStep
#define fmi2DoStep FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2DoStep)
#undef fmi2CancelStep
#define fmi2CancelStep FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2CancelStep)
#undef fmi2GetStatus
#define fmi2GetStatus FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetStatus)
#undef fmi2GetRealStatus
#define fmi2GetRealStatus FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetRealStatus)
#undef fmi2GetIntegerStatus
#define fmi2GetIntegerStatus FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetIntegerStatus)
#undef fmi2GetBooleanStatus
#define fmi2GetBooleanStatus FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetBooleanStatus)
#undef fmi2GetStringStatus
#define fmi2GetStringStatus FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetStringStatus)
#undef fmi2EnterEventMode
#define fmi2EnterEventMode FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2EnterEventMode)
#undef fmi2NewDiscreteStates
#define fmi2NewDiscreteStates FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2NewDiscreteStates)
#undef fmi2EnterContinuousTimeMode
#define fmi2EnterContinuousTimeMode FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2EnterContinuousTimeMode)
#undef fmi2CompletedIntegratorStep
#define fmi2CompletedIntegratorStep FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2CompletedIntegratorStep)
#undef fmi2SetTime
#define fmi2SetTime FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2SetTime)
#undef fmi2SetContinuousStates
#define fmi2SetContinuousStates FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2SetContinuousStates)
#undef fmi2GetDerivatives
#define fmi2GetDerivatives FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetDerivatives)
#undef fmi2GetEventIndicators
#define fmi2GetEventIndicators FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetEventIndicators)
#undef fmi2GetContinuousStates
#define fmi2GetContinuousStates FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetContinuousStates)
#undef fmi2GetNominalsOfContinuousStates
#define fmi2GetNominalsOfContinuousStates FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, fmi2GetNominalsOfContinuousStates)
/* and every other external name of the front and its back ends (fmi2_backend.h, native/fmi2_cs_backend.h), so that
 * nothing of two FMUs' sources collides; a native FMU's other external names (the casadi-generated functions)
 * are renamed by its generated fmi2_names.h (fmu_src/build/function_prefix.py) */
#define front_log FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, front_log)
#define front_vlog FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, front_vlog)
#define front_mode FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, front_mode)
#define front_time FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, front_time)
#define be_new FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_new)
#define be_free FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_free)
#define be_reset FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_reset)
#define be_setup FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_setup)
#define be_enter_init FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_enter_init)
#define be_exit_init FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_exit_init)
#define be_do_step FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_do_step)
#define be_terminate FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_terminate)
#define be_get_real FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_get_real)
#define be_set_real FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_set_real)
#define be_get_integer FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_get_integer)
#define be_set_integer FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_set_integer)
#define be_get_boolean FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_get_boolean)
#define be_set_boolean FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_set_boolean)
#define be_is_state FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_is_state)
#define be_get_state FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_get_state)
#define be_set_state FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_set_state)
#define be_free_state FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_free_state)
#define be_state_size FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_state_size)
#define be_serialize FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_serialize)
#define be_deserialize FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_deserialize)
#define be_me_instantiated FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_me_instantiated)
#define be_me_set_time FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_me_set_time)
#define be_me_set_states FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_me_set_states)
#define be_me_get_states FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_me_get_states)
#define be_me_derivatives FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_me_derivatives)
#define be_me_event_indicators FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_me_event_indicators)
#define be_me_nominals FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_me_nominals)
#define be_me_restart FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, be_me_restart)
#define backend_size FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, backend_size)
#define backend_check FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, backend_check)
#define backend_init FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, backend_init)
#define backend_step FMI2_PREFIX_PASTE(FMI2_FUNCTION_PREFIX, backend_step)
#endif
#endif
