"""Property-based driving of IPMC3.fmu through FMI 3.0 (run in a child process by test_fmu_fuzz.py).

The FMI 3.0 twin of fmu_fuzz.py: random sequences of inputs (finite or not), step sizes (valid or not), parameter
sets (valid or not), resets, state save/restore (serialised or not, or garbage), calls out of FMI order and gets
/ sets of any value reference with any value count.  Properties: every status is fmi3OK, fmi3Warning or fmi3Error
(never fmi3Fatal), outputs stay finite, what must fail fails (a wrong value count, an unknown reference, another
type, a set of an output, a step of a bad size), and the process never crashes (the parent checks the exit status).
"""
from __future__ import annotations

import math
import os

from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave
from hosts import nonfatal_call as call
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

FMU = os.environ["IPMC_FMU"]
MD = read_model_description(FMU)
VR = {v.name: v.valueReference for v in MD.modelVariables}
COUNT = {v.valueReference: (int(v.dimensions[0].start) if v.dimensions else 1) for v in MD.modelVariables}
TYPE = {v.valueReference: v.type for v in MD.modelVariables}
SETTABLE = {v.valueReference for v in MD.modelVariables
            if v.type == "Float64" and v.causality in ("parameter", "input")}
OUTPUTS = [VR["i"], VR["y_tip"], VR["v_shunt"], VR["slope_tip"], VR["y_profile"]]
N_OUTPUTS = sum(COUNT[r] for r in OUTPUTS)
SLAVE = FMU3Slave(guid=MD.guid, unzipDirectory=extract(FMU), modelIdentifier=MD.coSimulation.modelIdentifier,
                  instanceName="fuzz")
SLAVE.instantiate()

anything = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-5, 5))
positive = st.floats(1e-9, 1e9)
PARAMS = {"R_p": positive, "r_0": positive, "r_1": st.floats(0, 1e3), "beta_r": st.floats(1e-3, 1e3),
          "C_0": positive, "c_1": st.floats(0, 1e3), "beta_c": st.floats(1e-3, 1e3), "R_series": st.floats(0, 1e4),
          "k_y": st.floats(-1e3, 1e3), "E": positive, "rho": positive, "zeta": st.floats(0, 10),
          "L": st.floats(1e-4, 1.0), "h": st.floats(1e-6, 1e-2), "w": st.floats(1e-4, 1.0),
          "V_max": st.floats(1e-3, 10)}


@st.composite
def param_sets(draw):
    """A few parameters, each either from its valid range or any float at all."""
    names = draw(st.lists(st.sampled_from(sorted(PARAMS)), max_size=5, unique=True))
    return {n: draw(PARAMS[n]) if draw(st.booleans()) else draw(anything) for n in names}


class FMI3Machine(RuleBasedStateMachine):
    """Drives one IPMC3 instance through arbitrary legal and illegal FMI 3.0 call sequences."""

    def __init__(self):
        super().__init__()
        self.ready, self.saved, self.terminated = False, None, False

    def _initialise(self, params, specimen):
        call(SLAVE.reset)
        self.saved, self.terminated = None, False
        ok, _ = call(SLAVE.enterInitializationMode, startTime=0.0)
        for name, value in params.items():
            call(SLAVE.setFloat64, [VR[name]], [value])
        call(SLAVE.setInt32, [VR["specimen"]], [specimen])
        self.ready = ok and call(SLAVE.exitInitializationMode)[0]

    @initialize(params=param_sets(), specimen=st.integers(0, 4))
    def start(self, params, specimen):
        self._initialise(params, specimen)

    @rule(params=param_sets(), specimen=st.integers(0, 4))
    def reset_and_init(self, params, specimen):
        self._initialise(params, specimen)

    @rule(V=anything)
    def set_input(self, V):
        ok, _ = call(SLAVE.setFloat64, [VR["V"]], [V])
        assert ok == (math.isfinite(V) and not self.terminated)

    @rule(h=st.one_of(st.floats(1e-6, 1.0), st.sampled_from([0.0, -1e-3, float("nan"), float("inf")])))
    def step(self, h):
        ok_t, t = call(SLAVE.getFloat64, [VR["time"]])
        ok, _ = call(SLAVE.doStep, t[0] if ok_t else 0.0, h)
        if not (h > 0 and math.isfinite(h)) or self.ready is False:
            assert not ok

    @precondition(lambda self: self.ready)
    @rule()
    def save(self):
        if self.saved is not None:
            call(SLAVE.freeFMUState, self.saved)
        ok, state = call(SLAVE.getFMUState)
        self.saved = state if ok else None

    @precondition(lambda self: self.saved is not None)
    @rule(serialise=st.booleans())
    def restore(self, serialise):
        state = self.saved
        if serialise:
            ok, blob = call(SLAVE.serializeFMUState, self.saved)
            assert ok
            ok, state = call(SLAVE.deserializeFMUState, blob)
            assert ok
        call(SLAVE.setFMUState, state)

    @rule(blob=st.binary(max_size=64))
    def restore_garbage(self, blob):
        before = call(SLAVE.getFloat64, OUTPUTS, nValues=N_OUTPUTS)
        ok, state = call(SLAVE.deserializeFMUState, blob)
        if ok:  # a state of plain bytes may be taken, but never applied
            assert not call(SLAVE.setFMUState, state)[0]
            call(SLAVE.freeFMUState, state)
        assert call(SLAVE.getFloat64, OUTPUTS, nValues=N_OUTPUTS) == before  # nothing changed

    @rule(what=st.sampled_from(["enter", "exit", "terminate", "event", "step_mode"]))
    def out_of_order(self, what):
        f = SLAVE
        ok, _ = call({"enter": lambda: f.enterInitializationMode(startTime=0.0), "exit": f.exitInitializationMode,
                      "terminate": f.terminate, "event": f.enterEventMode, "step_mode": f.enterStepMode}[what])
        if what in ("event", "step_mode"):
            assert not ok  # no event mode
        elif ok and what == "terminate":
            self.ready, self.terminated, self.saved = False, True, None
        elif ok:
            self.ready = None  # legal in some order; whether the FMU is initialised now is not tracked

    @rule(vr=st.one_of(st.sampled_from(sorted(COUNT)), st.integers(0, 2**32 - 1)), n=st.integers(0, 12),
          value=anything, kind=st.sampled_from(["getFloat64", "setFloat64", "getInt32", "getBoolean"]))
    def any_reference(self, vr, n, value, kind):
        f = SLAVE
        fn = {"getFloat64": lambda: f.getFloat64([vr], nValues=n),
              "setFloat64": lambda: f.setFloat64([vr], [value] * n),
              "getInt32": lambda: f.getInt32([vr], nValues=n),
              "getBoolean": lambda: f.getBoolean([vr], nValues=n)}[kind]
        ok, _ = call(fn)
        typ = {"getFloat64": "Float64", "setFloat64": "Float64", "getInt32": "Int32", "getBoolean": "Boolean"}[kind]
        if TYPE.get(vr) != typ or COUNT.get(vr) != n or (kind == "setFloat64" and vr not in SETTABLE):
            assert not ok, (kind, vr, n)

    @invariant()
    def outputs_finite(self):
        ok, values = call(SLAVE.getFloat64, OUTPUTS, nValues=N_OUTPUTS)
        assert ok and len(values) == N_OUTPUTS and all(math.isfinite(v) for v in values), values


FMI3Machine.TestCase.settings = settings(max_examples=int(os.environ.get("IPMC_FUZZ_EXAMPLES", "400")),
                                         stateful_step_count=40, deadline=None, derandomize=True,
                                         suppress_health_check=list(HealthCheck))
TestFMI3 = FMI3Machine.TestCase
