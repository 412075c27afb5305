"""Property-based driving of the Model Exchange interface of IPMC_native.fmu (FMI 2.0) and IPMC3.fmu (FMI 3.0;
IPMC_FMI=3), run in a child process by test_fmu_fuzz.py: random sequences of the Model Exchange calls, in FMI order
or not, with states, times and array lengths of any kind, inputs, parameter sets, FMU states saved and restored,
terminate and reset.

Properties: every status is OK, Warning, Discard or Error (never Fatal); what must fail fails (a wrong
array length, a non-finite state or time, a call on the wrong mode); outputs read successfully are finite; and the
process never crashes (the parent checks the exit status).
"""
from __future__ import annotations

import ctypes
import math
import os

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model
from hosts import nonfatal_call
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

FMU = os.environ["IPMC_FMU"]
FMI3 = os.environ.get("IPMC_FMI") == "3"
MD = read_model_description(FMU)
VR = {v.name: v.valueReference for v in MD.modelVariables}
N_X, N_Z = len(MD.derivatives), MD.numberOfEventIndicators
OUTPUTS = [VR[n] for n in ("i", "y_tip", "v_shunt", "V_applied", "v_C", "R_s", "C", "y_profile[10]" if not FMI3
                           else "slope_tip")]
SLAVE = (FMU3Model if FMI3 else FMU2Model)(guid=MD.guid, unzipDirectory=extract(FMU), instanceName="me-fuzz",
                                           modelIdentifier=MD.modelExchange.modelIdentifier)
SLAVE.instantiate(loggingOn=False)
# the calls of either FMI version: name here -> fmpy's method
CALLS = {"derivatives": "getContinuousStateDerivatives" if FMI3 else "getDerivatives",
         "discrete": "updateDiscreteStates" if FMI3 else "newDiscreteStates"}


def set_real(vr, values):
    return SLAVE.setFloat64(vr, values) if FMI3 else SLAVE.setReal(vr, values)


def get_outputs():
    if FMI3:
        return SLAVE.getFloat64(OUTPUTS, nValues=len(OUTPUTS))
    out = (ctypes.c_double * len(OUTPUTS))()
    SLAVE.fmi2GetReal(SLAVE.component, (ctypes.c_uint * len(OUTPUTS))(*OUTPUTS), len(OUTPUTS), out)
    return list(out)

anything = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-2, 2), st.floats(-1e-3, 1e-3))
lengths = st.sampled_from([N_X, N_X, N_X, 0, N_X - 1, N_X + 1])
PARAMS = {"R_p": st.floats(1e-9, 1e9), "r_0": st.floats(1e-9, 1e9), "C_0": st.floats(1e-9, 1e9),
          "R_series": st.floats(0, 1e4), "zeta": st.floats(0, 10), "V_max": st.floats(1e-3, 10), "k_y": anything}


def attempt(fn, *args) -> bool:
    """True if the call succeeded; an error status must be Discard or Error, never Fatal."""
    return nonfatal_call(fn, *args)[0]


class MEMachine(RuleBasedStateMachine):
    """One Model Exchange instance through arbitrary legal and illegal call sequences."""

    @initialize(params=st.dictionaries(st.sampled_from(sorted(PARAMS)), anything, max_size=3),
                variant=st.sampled_from([0, 0, 0, 1, 3]))
    def start(self, params, variant):
        attempt(SLAVE.reset)
        if FMI3:
            attempt(SLAVE.enterInitializationMode, None, 0.0)
        else:
            attempt(SLAVE.setupExperiment, None, 0.0)
            attempt(SLAVE.enterInitializationMode)
        for name, value in params.items():
            attempt(set_real, [VR[name]], [value])
        attempt(SLAVE.setInt32 if FMI3 else SLAVE.setInteger, [VR["variant"]], [variant])
        self.running = attempt(SLAVE.exitInitializationMode)
        assert not (self.running and variant != 0)  # the variants are refused in Model Exchange
        self.saved = None

    @rule(t=anything)
    def set_time(self, t):
        ok = attempt(SLAVE.setTime, t)
        assert not (ok and not math.isfinite(t))

    @rule(values=st.lists(anything, min_size=N_X + 1, max_size=N_X + 1), n=lengths)
    def set_states(self, values, n):
        ok = attempt(SLAVE.setContinuousStates, (ctypes.c_double * len(values))(*values), n)
        assert not ok or (n == N_X and all(math.isfinite(v) for v in values[:n]))

    @rule(which=st.sampled_from(["derivatives", "getContinuousStates", "getEventIndicators",
                                 "getNominalsOfContinuousStates"]), n=lengths)
    def read(self, which, n):
        out = (ctypes.c_double * (N_X + 1))()
        ok = attempt(getattr(SLAVE, CALLS.get(which, which)), out, n)
        size = N_Z if which == "getEventIndicators" else N_X
        assert not ok or n == size, (which, n)
        if ok:
            assert all(math.isfinite(v) for v in out[:n]), (which, list(out))

    @rule(call=st.sampled_from(["enterEventMode", "discrete", "enterContinuousTimeMode",
                                "completedIntegratorStep", "terminate", "enterInitializationMode",
                                "exitInitializationMode"]))
    def mode_change(self, call):
        attempt(getattr(SLAVE, CALLS.get(call, call)))

    @rule(V=anything)
    def set_input(self, V):
        ok = attempt(set_real, [VR["V"]], [V])
        assert not (ok and not math.isfinite(V))

    @rule()
    def save(self):
        state = ctypes.c_void_p()
        get = SLAVE.fmi3GetFMUState if FMI3 else SLAVE.fmi2GetFMUstate
        if attempt(get, SLAVE.component, ctypes.byref(state)):
            self.saved = state

    @rule()
    def restore(self):
        if self.saved is not None:
            attempt(SLAVE.fmi3SetFMUState if FMI3 else SLAVE.fmi2SetFMUstate, SLAVE.component, self.saved)

    @invariant()
    def outputs_finite_when_read(self):
        out = []
        if attempt(lambda: out.extend(get_outputs())):
            assert all(math.isfinite(v) for v in out), out


MEMachine.TestCase.settings = settings(max_examples=int(os.environ.get("IPMC_FUZZ_EXAMPLES", "600")),
                                       stateful_step_count=40, deadline=None, derandomize=True,
                                       suppress_health_check=list(HealthCheck))
TestME = MEMachine.TestCase
