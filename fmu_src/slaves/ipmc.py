"""FMI 2.0 co-simulation slave of the IPMC plant: maps FMI variables to `models/` calls.

This module, guarded_slave.py and the `models` package travel inside the FMU's resources/ (as
resources/ipmc_fmu_<tag>/, fmu_src/build/isolation.py).  Nothing here computes physics: the state equations, the
stepping and the deflection profile are those of `models`.
"""
# no "from __future__" import: `build_fmu.py --params` has pythonfmu prepend code to this file
import dataclasses
import functools
import math
import operator
import os

from pythonfmu import default_experiment, enums, variables

# classes only through their modules: the loader takes the deepest Fmi2Slave subclass among this module's names
from ipmc_fmu.fmu_src.slaves import guarded_slave
from ipmc_fmu.fmu_src.slaves.guarded_slave import PRIVATE_VR_BASE
from ipmc_fmu.models import parameters, stepper, variants
from ipmc_fmu.models.mechanical import N_PROFILE, fixed_point_profile, mode_frequency
from ipmc_fmu.models.parameters import PARAMETERS, check_integer
from ipmc_fmu.models.specimens import TABLE_2, specimen
from ipmc_fmu.models.variants import VARIANT_IDS, load_fitted

SPECIMENS = tuple(TABLE_2)  # ("A", "B", "C"), FMU parameter specimen = 1, 2, 3
VARIANT_NAMES = {v: k for k, v in VARIANT_IDS.items()}
VARIANT_DOC = "tip model: " + ", ".join(f"{v} = {k}" for k, v in VARIANT_IDS.items()) + " (docs/models.md)"

INTEGER_PARAMS = {  # the one place of their ranges: registration, validation and modelDescription.xml
    "specimen": parameters.IntegerSpec(1, len(SPECIMENS), "specimen of Table 2: " + ", ".join(
        f"{k + 1} = {s} ({TABLE_2[s][0] * 100:g} cm)" for k, s in enumerate(SPECIMENS))),
    "variant": parameters.IntegerSpec(0, max(VARIANT_NAMES), VARIANT_DOC),
}

# name -> (unit, description) of the input, the outputs, the locals and the calculated parameters
VARIABLES = {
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
    VARIABLES[f"y_profile[{_k}]"] = ("m", f"deflection at x_profile[{_k}]")
    VARIABLES[f"x_profile[{_k}]"] = ("m", f"position of profile point {_k} along the strip")


class IPMC(guarded_slave.GuardedSlave):
    """IPMC actuator strip: electrical RC model (3.1-3.18) + tip law (3.19) + first bending mode."""

    author = "ipmc-fmu"
    description = "Ionic polymer metal composite cantilever actuator (electrical + mechanical model)"
    version = "0.1.0"
    default_experiment = default_experiment.DefaultExperiment(start_time=0.0, stop_time=40.0, step_size=1e-3)
    PARAM_CLASS = parameters.IPMCParams
    PARAM_SPECS = PARAMETERS
    INTEGER_PARAMS = INTEGER_PARAMS
    BOOLEAN_PARAMS = {"beam": "include the first bending mode"}
    VARIABLES = VARIABLES
    INPUTS_HELD = True  # the input setters only store the value

    def __init__(self, defaults: dict = None, **kwargs):
        super().__init__(defaults=defaults, **kwargs)
        self.V = 0.0
        self._V_applied = 0.0
        self._overvoltage = False
        self._stepper = stepper.PlantStepper(parameters.IPMCParams())
        self._refresh()

        cont, fixed = enums.Fmi2Variability.continuous, enums.Fmi2Variability.fixed
        causality, calculated = enums.Fmi2Causality, enums.Fmi2Initial.calculated
        self._real("V", causality.input, cont, setter=self._set_V)
        for name in ("i", "y_tip", "slope_tip", "v_shunt", "V_applied"):
            getter = (lambda: self._profile()[1]) if name == "slope_tip" else self._out(name)
            self._real(name, causality.output, cont, getter=getter)
        for k in range(N_PROFILE):
            self._real(f"y_profile[{k + 1}]", causality.output, cont, getter=lambda k=k: self._profile()[0][k])
        self.register_variable(variables.Boolean("overvoltage", causality=causality.output,
                                                 variability=enums.Fmi2Variability.discrete,
                                                 description="true while |V| > V_max and V_max is applied instead",
                                                 getter=lambda: self._overvoltage))
        for name in ("v_C", "R_s", "C", "V_s", "y_qs"):
            self._real(name, causality.local, cont, getter=self._out(name))
        self.register_parameters()
        for k in range(N_PROFILE):
            self._real(f"x_profile[{k + 1}]", causality.calculatedParameter, fixed, initial=calculated,
                       getter=lambda k=k: self.params().L * (k + 1) / N_PROFILE)
        self._real("f_mode", causality.calculatedParameter, fixed, initial=calculated, getter=self._f_mode)

    # ---- parameters: specimen A/B/C is the base, explicit values override it ----

    def params(self) -> parameters.IPMCParams:
        if self._initialized:
            return self._active
        values = {**self._defaults, **self._overrides}
        choice = {name: check_integer(name, values.pop(name, default), INTEGER_PARAMS[name])
                  for name, default in (("variant", 0), ("specimen", 1))}
        return dataclasses.replace(specimen(SPECIMENS[choice["specimen"] - 1]), **values)

    def _param_getter(self, name):
        if name in ("specimen", "variant"):
            return lambda: int({**self._defaults, **self._overrides}.get(name, 1 if name == "specimen" else 0))
        return super()._param_getter(name)

    def _f_mode(self) -> float:
        p = self.params()
        return mode_frequency(p.E, p.rho, p.L, p.h) / (2.0 * math.pi)

    # ---- inputs and outputs ----

    def _set_V(self, value):
        self.V = float(value)  # the front refuses non-finite values before they get here

    def _out(self, name):
        if name == "V_applied":
            return lambda: self._V_applied
        if name == "v_shunt":
            return lambda: self._outputs.i * self._stepper.p.R_series
        return functools.partial(operator.attrgetter("_outputs." + name), self)  # read every step: no Python frame

    def _private_reals(self) -> dict:
        # the C evaluates y_profile and slope_tip from y_tip and the length in force (fmu_src/c/python/python_backend.c)
        return {PRIVATE_VR_BASE: lambda: self._stepper.p.L}

    def _profile(self):
        if self._profile_cache is None:
            y, slope = fixed_point_profile(float(self._outputs.y_tip), self._stepper.p.L)
            self._profile_cache = (y.tolist(), float(slope))
        return self._profile_cache

    def _limit(self, V: float):
        V_max = self._stepper.p.V_max
        over = abs(V) > V_max
        if over and not self._overvoltage:
            self._warn(f"input V = {V!r} V exceeds V_max = {V_max!r} V; {math.copysign(V_max, V)!r} V is applied")
        return (math.copysign(V_max, V) if over else V), over

    # ---- life cycle ----

    def _initialise(self, p: parameters.IPMCParams) -> None:
        self._stepper = stepper.PlantStepper(p)
        self._variant = None
        var = self._param_getter("variant")()
        if var:  # a literature / chapter-4 tip model instead of the physics tip law (docs/models.md)
            name = VARIANT_NAMES[var]
            # read from this instance's own resources: several FMUs in one process share imported modules
            here = os.path.join(self.resources, *parameters.__name__.split(".")[:-1]) if self.resources else None
            params = [] if name == "chapter4" else load_fitted(SPECIMENS[self._param_getter("specimen")() - 1],
                                                               here)[name]["params"]
            self._variant = variants.VariantStepper(name, params, p.L)
        self._V_applied, self._overvoltage = self._limit(self.V)
        self._refresh()

    def _advance(self, t: float, dt: float) -> None:
        V, over = self._limit(self.V)
        a = self._stepper.advance(V, dt)
        if self._variant is not None:
            a = a._replace(y_tip=self._variant.step(V, a.i, dt))
        self._V_applied, self._overvoltage = V, over
        self._refresh(a)

    def _mark(self) -> tuple:
        # every step's rollback point: references only (a step replaces these objects, it does not change them)
        v = self._variant
        return (self._stepper.checkpoint(), None if v is None else (v.x, v.y), self._V_applied, self._overvoltage,
                self._outputs, self._profile_cache)

    def _rewind(self, mark: tuple) -> None:
        checkpoint, variant, self._V_applied, self._overvoltage, self._outputs, self._profile_cache = mark
        self._stepper.rewind(checkpoint)
        if variant is not None:
            self._variant.x, self._variant.y = variant

    def _refresh(self, a=None) -> None:
        if a is None:
            a = self._stepper.outputs(self._V_applied)
            if getattr(self, "_variant", None) is not None:
                a = a._replace(y_tip=self._variant.y)
        self._outputs = a
        self._profile_cache = None

    def _snapshot(self) -> dict:
        return {"x": list(self._stepper.x), "V": self.V, "V_applied": self._V_applied,
                "overvoltage": self._overvoltage,
                "variant": None if self._variant is None else [list(self._variant.x), self._variant.y]}

    def _restore(self, s: dict) -> None:
        self._stepper.reset(s["x"])
        if self._variant is not None:
            self._variant.x, self._variant.y = list(s["variant"][0]), float(s["variant"][1])
        self.V, self._V_applied, self._overvoltage = float(s["V"]), float(s["V_applied"]), bool(s["overvoltage"])
        self._refresh()
