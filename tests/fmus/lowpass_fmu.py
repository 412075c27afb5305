"""A third-party-style FMU for the master tests: first-order low-pass y' = (u - y) / tau.

`fail_after` (s) makes every step after that time fail, to test how the master
handles an FMU that returns fmi2Error.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from pythonfmu import Fmi2Causality, Fmi2Variability
from pythonfmu.variables import Real

from ipmc_fmu.fmu_src.slaves.guarded_slave import GuardedSlave as Fmi2Slave  # the name pythonfmu's loader looks for
from ipmc_fmu.models.parameters import ParamSpec, check_parameter

SPECS = {"tau": ParamSpec("s", 0.0, True, 1e3, "time constant"),
         "fail_after": ParamSpec("s", 0.0, False, math.inf, "steps after this time fail")}


@dataclass(frozen=True)
class LowPassParams:
    """Parameters of the filter."""

    tau: float = 0.01
    fail_after: float = math.inf

    def validated(self):
        """Checked parameters."""
        check_parameter("tau", self.tau, SPECS["tau"])
        if not self.fail_after >= 0:
            raise ValueError(f"parameter fail_after = {self.fail_after!r} must be >= 0")
        return self


class LowPass(Fmi2Slave):
    """First-order low-pass filter."""

    PARAM_CLASS = LowPassParams
    VARIABLES = {"u": ("V", "input"), "y": ("V", "filtered output"), "tau": ("s", "time constant"),
                 "fail_after": ("s", "failure time")}

    def __init__(self, defaults: dict = None, **kwargs):
        super().__init__(defaults=defaults, **kwargs)
        self.u = 0.0
        self.y = 0.0
        self.t = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                    description="input", getter=lambda: self.u, setter=self._set_u))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    description="filtered output", getter=lambda: self.y))
        self.register_variable(Real("tau", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    description="time constant", getter=self._param_getter("tau"),
                                    setter=self._param_setter("tau", float)))
        self.register_variable(Real("fail_after", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, description="failure time",
                                    getter=lambda: min(self.params().fail_after, 1e300),
                                    setter=self._param_setter("fail_after", float)))

    def _set_u(self, value):
        # a refusal only the slave knows of: the front sees it through the error cell
        if abs(value) > 1e6:
            raise ValueError(f"input u = {value!r} V is outside the filter's range of +-1e6 V")
        self.u = value

    def _initialise(self, p):
        self.y, self.t = 0.0, 0.0

    def _advance(self, t, dt):
        if t + dt > self.params().fail_after:
            raise ValueError(f"scheduled failure after t = {self.params().fail_after} s")
        self.y += (float(self.u) - self.y) * (1.0 - math.exp(-dt / self.params().tau))
        self.t = t + dt

    def _snapshot(self):
        return {"y": self.y, "t": self.t, "u": self.u}

    def _restore(self, s):
        self.y, self.t, self.u = s["y"], s["t"], s["u"]
