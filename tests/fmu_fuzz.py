"""Property-based driving of any FMI 2.0 FMU of the project through the one front (run in a child process by
test_fmu_fuzz.py): the Python FMUs, IPMC_native, the native bench FMUs and IPMC_MPC.

Random sequences of inputs (finite or not), step sizes (valid or not), parameter
sets (valid or not), resets, state save/restore, calls out of FMI order and gets/sets
of any value reference.  Properties: every status is an FMI code other than fmi2Fatal,
outputs stay finite, what must fail fails (a step after terminate, an unknown reference,
a set of an output), and the process never crashes (the parent checks the exit status).
"""
from __future__ import annotations

import math
import os
import sys

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from hosts import nonfatal_call  # noqa: E402

from ipmc_fmu.controller.cosim.fmu_instance import FMUError, FMUInstance  # noqa: E402

FMU = os.environ["IPMC_FMU"]
KIND = os.environ.get("IPMC_FUZZ_KIND", "IPMC").replace("_native", "")  # a native twin has its Python FMU's interface
INPUT = {"IPMC": "V", "LaserSensor": "y", "VoltageDriver": "V_cmd", "IPMC_MPC": "y_meas"}[KIND]
OUTPUTS = {"IPMC": ["i", "y_tip", "slope_tip", "v_shunt", "V_applied", "v_C", "R_s", "C"]
           + [f"y_profile[{k}]" for k in range(1, 11)],
           "LaserSensor": ["y_meas", "v_out"], "VoltageDriver": ["V"], "IPMC_MPC": ["V_cmd", "t_sample"]}[KIND]
SLAVE = FMUInstance(FMU, "fuzz")
SLAVE_REALS = {v.valueReference for v in SLAVE.md.modelVariables if v.type == "Real"}
SLAVE_SETTABLE_REALS = {v.valueReference for v in SLAVE.md.modelVariables
                        if v.type == "Real" and v.causality in ("parameter", "input")}
SERIALISES = bool(SLAVE.md.coSimulation.canSerializeFMUstate)
TRACE = bool(os.environ.get("IPMC_FUZZ_TRACE"))
if TRACE:  # print every FMI call, so that a crash shows the sequence that led to it
    _plain_call = FMUInstance._call

    def _traced_call(self, what, fn, *args):
        print(what, args, file=sys.stderr, flush=True)
        try:
            return _plain_call(self, what, fn, *args)
        except FMUError as err:
            print("  ->", err, file=sys.stderr, flush=True)
            raise

    FMUInstance._call = _traced_call

anything = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-5, 5))
positive = st.floats(1e-9, 1e9)
IPMC_PARAMS = {
    "R_p": positive, "r_0": positive, "r_1": st.floats(0, 1e3), "beta_r": st.floats(1e-3, 1e3),
    "C_0": positive, "c_1": st.floats(0, 1e3), "beta_c": st.floats(1e-3, 1e3), "R_series": st.floats(0, 1e4),
    "k_y": st.floats(-1e3, 1e3), "E": positive, "rho": positive, "zeta": st.floats(0, 10),
    "L": st.floats(1e-4, 1.0), "h": st.floats(1e-6, 1e-2), "w": st.floats(1e-4, 1.0), "V_max": st.floats(1e-3, 10),
}
PARAMS = {
    "IPMC": IPMC_PARAMS,
    "LaserSensor": {"range": st.floats(1e-4, 0.1), "resolution": st.floats(0, 1e-4), "response_time": st.floats(0, 0.1),
                    "noise_sigma": st.floats(0, 1e-4), "v_full": st.floats(0.1, 10)},
    "VoltageDriver": {"V_sat": st.floats(0.01, 20), "dac_range": st.floats(0.1, 20), "update_rate": st.floats(1, 1e5),
                      "slew_rate": st.floats(1e-3, 1e7), "amplitude": st.floats(-5, 5), "frequency": st.floats(0, 50),
                      "offset": st.floats(-1, 1), "start_time": st.floats(0, 1)},
    "IPMC_MPC": {"amplitude": st.floats(-3e-3, 3e-3), "frequency": st.floats(0, 5), "V_max": st.floats(1e-3, 10),
                 "du_max": st.floats(1e-3, 10), "y_max": st.floats(1e-4, 0.1)},
}[KIND]
INTEGERS = {"IPMC": {"specimen": (0, 4), "variant": (-1, 6)},
            "LaserSensor": {"response_model": (0, 3), "seed": (-1, 5)},
            "VoltageDriver": {"mode": (-1, 4), "bits": (0, 33)}, "IPMC_MPC": {"scenario": (-1, 3)}}[KIND]
# the controller solves a QP per 1 ms sample: its steps stay short
H_MAX = {"VoltageDriver": 0.05, "IPMC_MPC": 0.01}.get(KIND, 1.0)


@st.composite
def param_sets(draw):
    """A few parameters, each either from its valid range or any float at all."""
    names = draw(st.lists(st.sampled_from(sorted(PARAMS)), max_size=5, unique=True))
    return {n: draw(PARAMS[n]) if draw(st.booleans()) else draw(anything) for n in names}


class FMUMachine(RuleBasedStateMachine):
    """Drives one FMU instance through arbitrary legal and illegal call sequences."""

    def __init__(self):
        super().__init__()
        self.ready = False
        self.saved = None
        self.terminated = False

    def _try(self, fn, *args):
        try:
            fn(*args)
            return True
        except FMUError as err:
            assert err.status in (2, 3), err  # discard/error, never fatal
            return False

    @initialize(params=param_sets(), ints=st.data())
    def start(self, params, ints):
        SLAVE.reset()
        self.terminated = False
        values = dict(params, **{n: ints.draw(st.integers(*r)) for n, r in INTEGERS.items()})
        self.ready = self._try(SLAVE.initialize, 0.0, None, values)
        self.saved = None

    @rule(V=anything)
    def set_input(self, V):
        ok = self._try(SLAVE.set, {INPUT: V})
        assert ok == (math.isfinite(V) and not self.terminated)

    @rule(h=st.one_of(st.floats(1e-6, H_MAX),
                      st.sampled_from([0.0, -1e-3, float("nan"), float("inf")])))
    def step(self, h):
        ok = self._try(SLAVE.step, h)  # a failed step leaves the master's clock where it was
        if not (h > 0 and math.isfinite(h)) or self.ready is False:
            assert not ok

    @precondition(lambda self: self.ready)
    @rule()
    def save(self):
        if self.saved is not None:
            SLAVE.free_state(self.saved)
        self.saved = SLAVE.get_state()

    @precondition(lambda self: self.saved is not None)
    @rule(serialise=st.booleans())
    def restore(self, serialise):
        state = self.saved
        if serialise and SERIALISES:
            state = SLAVE.deserialize(SLAVE.serialize(self.saved), self.saved[1])
        SLAVE.set_state(state)

    @rule(blob=st.binary(max_size=64))
    def restore_garbage(self, blob):
        try:
            state = SLAVE.deserialize(blob, SLAVE.time)
        except FMUError as err:  # refused already (a native FMU checks the bytes)
            assert err.status == 3, err
            return
        before = SLAVE.get(OUTPUTS)
        assert not self._try(SLAVE.set_state, state)  # refused ...
        assert SLAVE.get(OUTPUTS) == before  # ... and nothing changed
        SLAVE.free_state(state)

    def _raw(self, fn, *args):
        """A call straight to the FMU: any FMI status but fmi2Fatal (fmpy raises for Discard and Error)."""
        return nonfatal_call(fn, *args)[0]

    @rule(call=st.sampled_from(["setup", "enter", "exit", "terminate"]))
    def out_of_order(self, call):
        f = SLAVE.fmu
        ok = self._raw({"setup": lambda: f.setupExperiment(None, 0.0), "enter": f.enterInitializationMode,
                        "exit": f.exitInitializationMode, "terminate": f.terminate}[call])
        if ok and call == "terminate":  # no step, set or restore after fmi2Terminate, until fmi2Reset
            self.ready, self.terminated, self.saved = False, True, None
        elif ok:
            self.ready = None  # legal in some order; whether the FMU is initialised now is not tracked

    @rule(vr=st.integers(0, 2**32 - 1), value=anything, kind=st.sampled_from(["getReal", "setReal", "getInteger",
                                                                                "setInteger", "getBoolean"]))
    def any_reference(self, vr, value, kind):
        f, real = SLAVE.fmu, vr in SLAVE_REALS
        call = {"getReal": lambda: f.getReal([vr]), "setReal": lambda: f.setReal([vr], [value]),
                "getInteger": lambda: f.getInteger([vr]), "setInteger": lambda: f.setInteger([vr], [0]),
                "getBoolean": lambda: f.getBoolean([vr])}[kind]
        ok = self._raw(call)
        if kind == "getReal" and not real or kind == "setReal" and vr not in SLAVE_SETTABLE_REALS:
            assert not ok, (kind, vr)  # an unknown reference, another type, or an output: fmi2Error

    @rule(params=param_sets())
    def reset_and_init(self, params):
        self.saved = None
        SLAVE.reset()
        self.terminated = False
        self.ready = self._try(SLAVE.initialize, 0.0, None, params)

    @invariant()
    def outputs_finite(self):
        values = SLAVE.get(OUTPUTS)
        assert all(math.isfinite(v) for v in values), dict(zip(OUTPUTS, values, strict=True))


FMUMachine.TestCase.settings = settings(max_examples=int(os.environ.get("IPMC_FUZZ_EXAMPLES", "600")),
                                        stateful_step_count=40, deadline=None, derandomize=True,
                                        suppress_health_check=list(HealthCheck))
TestFMU = FMUMachine.TestCase
