"""FMI 2.0 co-simulation slave of the IPMC plant: maps FMI variables to `models/` calls.

This module and the `models` package travel inside the FMU's resources/.  Nothing
here computes physics: the state equations, the stepping and the deflection
profile are those of `models`.

Error handling: an exception escaping into pythonfmu becomes fmi2Fatal and
destroys the instance, so every failure is caught here, logged through the FMI
logger and reported through `fmu_error` (read by the binary shim, which then
returns fmi2Error; see fmu_src/shim.c).
"""
from __future__ import annotations

import math
import os
import sys


def _ensure_numpy() -> None:
    # An FMU loaded by a C host starts an interpreter that may not see the
    # site-packages numpy was installed to; the build records candidates.
    try:
        import numpy  # noqa: F401
        return
    except ImportError:
        pass
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        with open(os.path.join(here, "python_paths.txt"), encoding="utf-8") as fh:
            candidates = [line.strip() for line in fh if line.strip()]
    except OSError:
        candidates = []
    for path in candidates:
        if os.path.isdir(path) and path not in sys.path:
            sys.path.append(path)


_ensure_numpy()

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability  # noqa: E402
from pythonfmu.default_experiment import DefaultExperiment  # noqa: E402
from pythonfmu.enums import Fmi2Initial, Fmi2Status  # noqa: E402
from pythonfmu.variables import Boolean, Integer, Real  # noqa: E402

from models.mechanical import mode_frequency, profile_for_tip  # noqa: E402
from models.parameters import PARAMETERS, IPMCParams, check_parameter  # noqa: E402
from models.specimens import TABLE_2, specimen  # noqa: E402
from models.stepper import PlantStepper  # noqa: E402

N_PROFILE = 10
SPECIMENS = tuple(TABLE_2)  # ("A", "B", "C"), FMU parameter specimen = 1, 2, 3

# name -> (unit, description) of the non-parameter variables; used by build_fmu.py
OUTPUT_UNITS = {
    "V": ("V", "voltage applied at the clamp (input)"),
    "V_applied": ("V", "voltage actually applied after the V_max limit"),
    "i": ("A", "total current through the strip (3.12)"),
    "v_shunt": ("V", "voltage across R_series, the shunt of section 5.3"),
    "y_tip": ("m", "tip deflection"),
    "slope_tip": ("1", "slope dy/dx of the strip at the tip"),
    "v_C": ("V", "voltage of the capacitor C (3.10)"),
    "R_s": ("Ohm", "series resistance R_s (3.8)"),
    "C": ("F", "capacitance C (3.9)"),
    "V_s": ("V", "voltage across the IPMC terminals"),
    "y_qs": ("m", "quasi-static tip deflection of the tip law (3.19)"),
    "f_mode": ("Hz", "first bending mode frequency"),
}
for _k in range(1, N_PROFILE + 1):
    OUTPUT_UNITS[f"y_profile[{_k}]"] = ("m", f"deflection at x_profile[{_k}]")
    OUTPUT_UNITS[f"x_profile[{_k}]"] = ("m", f"position of profile point {_k} along the strip")


class IPMC(Fmi2Slave):
    """IPMC actuator strip: electrical RC model (3.1-3.18) + tip law (3.19) + first bending mode."""

    author = "ipmc-fmu"
    description = "Ionic polymer metal composite cantilever actuator (electrical + mechanical model)"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=40.0, step_size=1e-3)

    def __init__(self, defaults: dict = None, **kwargs):
        super().__init__(**kwargs)
        self._defaults = dict(defaults or {})  # fitted values baked in by `build_fmu.py --params`
        self.V = 0.0
        self.specimen = 1
        self._overrides: dict = {}
        self._initialized = False
        self._error = 0
        self._overvoltage = False
        self._reset_state()

        R, C, P, O, L = (Fmi2Causality.parameter, Fmi2Causality.calculatedParameter,
                         Fmi2Causality.input, Fmi2Causality.output, Fmi2Causality.local)
        fixed, cont = Fmi2Variability.fixed, Fmi2Variability.continuous
        self.register_variable(Real("V", causality=P, variability=cont, description=OUTPUT_UNITS["V"][1],
                                    setter=self._set_V))
        for name in ("i", "y_tip", "slope_tip", "v_shunt", "V_applied"):
            getter = self._slope if name == "slope_tip" else self._out(name)
            self.register_variable(Real(name, causality=O, variability=cont, description=OUTPUT_UNITS[name][1],
                                        getter=getter))
        for k in range(N_PROFILE):
            self.register_variable(Real(f"y_profile[{k + 1}]", causality=O, variability=cont,
                                        description=OUTPUT_UNITS[f"y_profile[{k + 1}]"][1],
                                        getter=self._profile_getter(k)))
        self.register_variable(Boolean("overvoltage", causality=O, variability=Fmi2Variability.discrete,
                                       description="true while |V| > V_max and V_max is applied instead",
                                       getter=lambda: self._overvoltage))
        for name in ("v_C", "R_s", "C", "V_s", "y_qs"):
            self.register_variable(Real(name, causality=L, variability=cont, description=OUTPUT_UNITS[name][1],
                                        getter=self._out(name)))
        self.register_variable(Integer("fmu_error", causality=L, variability=Fmi2Variability.discrete,
                                       description="nonzero after a failed call (the message is logged)",
                                       getter=lambda: self._error))
        self.register_variable(Integer("specimen", causality=R, variability=fixed,
                                       description="specimen of Table 2: 1 = A (4 cm), 2 = B (2 cm), 3 = C (1 cm)",
                                       getter=lambda: self.specimen, setter=self._set_specimen))
        for name, spec in PARAMETERS.items():
            self.register_variable(Real(name, causality=R, variability=fixed, description=spec.description,
                                        getter=self._param_getter(name), setter=self._param_setter(name)))
        self.register_variable(Boolean("beam", causality=R, variability=fixed,
                                       description="include the first bending mode (false: quasi-static tip law)",
                                       getter=self._param_getter("beam"), setter=self._param_setter("beam")))
        for k in range(N_PROFILE):
            self.register_variable(Real(f"x_profile[{k + 1}]", causality=C, variability=fixed,
                                        initial=Fmi2Initial.calculated,
                                        description=OUTPUT_UNITS[f"x_profile[{k + 1}]"][1],
                                        getter=self._x_getter(k)))
        self.register_variable(Real("f_mode", causality=C, variability=fixed, initial=Fmi2Initial.calculated,
                                    description=OUTPUT_UNITS["f_mode"][1],
                                    getter=self._f_mode))

    # ---- parameters ----

    def _params(self) -> IPMCParams:
        base = specimen(SPECIMENS[self.specimen - 1]) if 1 <= self.specimen <= 3 else specimen("A")
        return IPMCParams(**{**base.as_dict(), **self._defaults, **self._overrides})

    def _f_mode(self) -> float:
        p = self._stepper.p if self._initialized else self._params()
        return mode_frequency(p.E, p.rho, p.L, p.h) / (2.0 * math.pi)

    def _param_getter(self, name):
        return lambda: getattr(self._stepper.p if self._initialized else self._params(), name)

    def _param_setter(self, name):
        def setter(value):
            if self._initialized:
                self.log(f"parameter {name} is fixed after initialisation; the change to {value!r} is ignored",
                         Fmi2Status.warning)
                return
            self._overrides[name] = bool(value) if name == "beam" else float(value)
        return setter

    def _set_specimen(self, value):
        if self._initialized:
            self.log("parameter specimen is fixed after initialisation; the change is ignored", Fmi2Status.warning)
            return
        self.specimen = int(value)

    def _x_getter(self, k):
        return lambda: (self._stepper.p if self._initialized else self._params()).L * (k + 1) / N_PROFILE

    # ---- inputs and outputs ----

    def _set_V(self, value):
        v = float(value)
        if not math.isfinite(v):
            # the shim rejects non-finite reals before they reach Python; this guards other loaders
            self._fail(f"input V = {v!r} V is not finite; the last finite value {self.V!r} V is kept")
            return
        self.V = v

    def _out(self, name):
        return lambda: getattr(self._outputs, name) if name in self._outputs._fields else self._extra[name]

    def _profile(self):
        if self._profile_cache is None:
            p = self._stepper.p
            xs = [p.L * (k + 1) / N_PROFILE for k in range(N_PROFILE)]
            import numpy as np

            y, slope = profile_for_tip(np.asarray(xs), float(self._outputs.y_tip), p.L)
            self._profile_cache = ([float(v) for v in y], float(slope))
        return self._profile_cache

    def _profile_getter(self, k):
        return lambda: self._profile()[0][k]

    # ---- FMI life cycle ----

    def _fail(self, message: str) -> None:
        self._error = 1
        self.log(message, Fmi2Status.error)

    def _reset_state(self) -> None:
        try:
            self._stepper = PlantStepper(self._params())
        except ValueError:
            self._stepper = PlantStepper(IPMCParams())  # replaced at initialisation, which reports the error
        self._time = 0.0
        self._V_applied = 0.0
        self._refresh()

    def _refresh(self, a=None) -> None:
        a = self._stepper.outputs(self._V_applied) if a is None else a
        self._outputs = a
        self._extra = {"V_applied": self._V_applied, "v_shunt": a.i * self._stepper.p.R_series}
        self._profile_cache = None

    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        self._time = float(start_time)

    def terminate(self):
        pass

    def exit_initialization_mode(self):
        self._error = 0
        try:
            p = self._params()
            if not 1 <= self.specimen <= 3:
                raise ValueError(f"parameter specimen = {self.specimen!r} is outside the allowed range [1, 3]")
            for name, spec in PARAMETERS.items():
                check_parameter(name, getattr(p, name), spec)
            self._stepper = PlantStepper(p)
        except Exception as err:  # noqa: BLE001 - never let pythonfmu see an exception
            self._fail(f"initialisation failed: {err}")
            return
        self._initialized = True
        self._V_applied = self._limit(self.V)
        self._refresh()

    def _limit(self, V: float) -> float:
        V_max = self._stepper.p.V_max
        over = abs(V) > V_max
        if over and not self._overvoltage:
            self.log(f"input V = {V!r} V exceeds V_max = {V_max!r} V; {math.copysign(V_max, V)!r} V is applied",
                     Fmi2Status.warning)
        self._overvoltage = over
        return math.copysign(V_max, V) if over else V

    def do_step(self, current_time: float, step_size: float) -> bool:
        self._error = 0
        if not self._initialized:
            self._fail("fmi2DoStep called before the FMU was initialised successfully")
            return False
        try:
            V = self._limit(self.V)
            a = self._stepper.advance(V, step_size)
        except Exception as err:  # noqa: BLE001 - the state was not changed; the shim returns fmi2Error
            self._fail(f"step at t = {current_time!r} s with h = {step_size!r} s failed: {err}")
            return False
        self._V_applied = V
        self._time = current_time + step_size
        self._refresh(a)
        return True

    def _slope(self) -> float:
        return self._profile()[1]

    # ---- no exception may reach pythonfmu (it would make the instance fatal) ----

    def get_real(self, vrs):
        try:
            return super().get_real(vrs)
        except Exception as err:  # noqa: BLE001 - reported as fmi2Error by the shim (non-finite value)
            self._fail(f"fmi2GetReal failed: {err!r}")
            return [math.nan] * len(vrs)

    def _guarded(self, what, fn, *args):
        try:
            return fn(*args)
        except Exception as err:  # noqa: BLE001
            self._fail(f"{what} failed: {err!r}")
            return None

    def set_real(self, vrs, values):
        self._guarded("fmi2SetReal", super().set_real, vrs, values)

    def set_integer(self, vrs, values):
        self._guarded("fmi2SetInteger", super().set_integer, vrs, values)

    def set_boolean(self, vrs, values):
        self._guarded("fmi2SetBoolean", super().set_boolean, vrs, values)

    def get_integer(self, vrs):
        out = self._guarded("fmi2GetInteger", super().get_integer, vrs)
        return out if out is not None else [0] * len(vrs)

    def get_boolean(self, vrs):
        out = self._guarded("fmi2GetBoolean", super().get_boolean, vrs)
        return out if out is not None else [False] * len(vrs)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        try:
            return Fmi2Slave._fmu_state_from_bytes(state)
        except Exception as err:  # noqa: BLE001 - rejected by _set_fmu_state
            return {"invalid": f"serialized FMU state is not readable: {err!r}"}

    # ---- state ----

    def _get_fmu_state(self):
        return {
            "x": list(self._stepper.x), "V": self.V, "V_applied": self._V_applied, "time": self._time,
            "specimen": self.specimen, "overrides": dict(self._overrides), "initialized": self._initialized,
            "overvoltage": self._overvoltage,
        }

    def _set_fmu_state(self, state):
        self._error = 0
        before = self._get_fmu_state()
        try:
            if "invalid" in state:
                raise ValueError(state["invalid"])
            self._restore(state)
        except Exception as err:  # noqa: BLE001 - the shim returns fmi2Error; nothing changed
            self._restore(before)
            self._fail(f"fmi2SetFMUstate failed: {err!r}")

    def _restore(self, state):
        self.specimen = int(state["specimen"])
        self._overrides = dict(state["overrides"])
        self._initialized = bool(state["initialized"])
        self._stepper = PlantStepper(self._params()) if self._initialized else self._stepper
        self._stepper.reset(state["x"])
        self.V = float(state["V"])
        self._V_applied = float(state["V_applied"])
        self._time = float(state["time"])
        self._overvoltage = bool(state["overvoltage"])
        self._refresh()
