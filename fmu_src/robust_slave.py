"""Base class of this project's pythonfmu slaves: FMI error semantics pythonfmu lacks.

* No exception reaches pythonfmu: there it becomes fmi2Fatal and destroys the
  instance.  Failures are logged (category logStatusError) and flagged through
  the Integer variable `fmu_error`, which the binary shim (shim.c) turns into
  fmi2Error; a failed step returns False (the shim maps it to fmi2Error).
* Parameters are declared from a table of ParamSpec (unit, range, description);
  values set before initialisation are overrides on the defaults, checked at
  fmi2ExitInitializationMode; after initialisation they are fixed.
* FMU state: `_snapshot()` / `_restore()` of the subclass, with rollback when a
  restore fails, and unreadable serialized states refused.

pythonfmu finds the slave class with the regex `class X(Fmi2Slave):`, so slave
modules import this class *as* Fmi2Slave.
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys


def ensure_numpy_path() -> None:
    """Let an interpreter started by a C host find numpy (directories recorded at build time)."""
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


ensure_numpy_path()

from pythonfmu import Fmi2Causality, Fmi2Variability  # noqa: E402
from pythonfmu import Fmi2Slave as _PythonFmuSlave  # noqa: E402
from pythonfmu.enums import Fmi2Status  # noqa: E402
from pythonfmu.variables import Boolean, Integer, Real  # noqa: E402


class RobustSlave(_PythonFmuSlave):
    """pythonfmu slave that reports failures as FMI errors and never as exceptions."""

    PARAM_CLASS = None  # dataclass of the parameters (subclass sets it)

    def __init__(self, defaults: dict = None, **kwargs):
        super().__init__(**kwargs)
        self._defaults = dict(defaults or {})
        self._overrides: dict = {}
        self._initialized = False
        self._error = 0
        self.register_variable(Integer("fmu_error", causality=Fmi2Causality.local,
                                       variability=Fmi2Variability.discrete,
                                       description="nonzero after a failed call (the message is logged)",
                                       getter=lambda: self._error))

    # ---- failures ----

    def _fail(self, message: str) -> None:
        self._error = 1
        self.log(message, Fmi2Status.error)

    def _warn(self, message: str) -> None:
        self.log(message, Fmi2Status.warning)

    def _guarded(self, what, fn, *args):
        try:
            return fn(*args)
        except Exception as err:  # noqa: BLE001 - never let pythonfmu see an exception
            self._fail(f"{what} failed: {err}")
            return None

    # ---- parameters ----

    def params(self):
        """The parameter set in force (after initialisation: the validated one)."""
        if self._initialized:
            return self._active
        return dataclasses.replace(self.PARAM_CLASS(), **{**self._defaults, **self._overrides})

    def register_parameters(self, specs: dict, extra: dict = None) -> None:
        """Register a Real parameter per ParamSpec and Integer/Boolean ones from extra {name: (type, description)}."""
        for name, spec in specs.items():
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        description=spec.description, getter=self._param_getter(name),
                                        setter=self._param_setter(name, float)))
        for name, (typ, desc) in (extra or {}).items():
            cls, conv = {"Integer": (Integer, int), "Boolean": (Boolean, bool)}[typ]
            self.register_variable(cls(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                       description=desc, getter=self._param_getter(name),
                                       setter=self._param_setter(name, conv)))

    def _param_getter(self, name):
        return lambda: getattr(self.params(), name)

    def _param_setter(self, name, conv):
        def setter(value):
            if self._initialized:
                self._warn(f"parameter {name} is fixed after initialisation; the change to {value!r} is ignored")
                return
            self._overrides[name] = conv(value)
        return setter

    # ---- life cycle (subclasses implement _initialise and _advance) ----

    def exit_initialization_mode(self):
        self._error = 0
        try:
            p = self.params()
            p = p.validated()
            self._initialise(p)
        except Exception as err:  # noqa: BLE001
            self._fail(f"initialisation failed: {err}")
            return
        self._active = p
        self._initialized = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        self._error = 0
        if not self._initialized:
            self._fail("fmi2DoStep called before the FMU was initialised successfully")
            return False
        try:
            self._advance(current_time, step_size)
        except Exception as err:  # noqa: BLE001 - _advance commits nothing before it succeeds
            self._fail(f"step at t = {current_time!r} s with h = {step_size!r} s failed: {err}")
            return False
        return True

    def terminate(self):
        pass

    # ---- guarded FMI accessors ----

    def get_real(self, vrs):
        try:
            return super().get_real(vrs)
        except Exception as err:  # noqa: BLE001 - NaN makes the shim return fmi2Error
            self._fail(f"fmi2GetReal failed: {err}")
            return [math.nan] * len(vrs)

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

    # ---- FMU state ----

    def _get_fmu_state(self):
        return {"overrides": dict(self._overrides), "initialized": self._initialized,
                "model": self._snapshot() if self._initialized else None}

    def _set_fmu_state(self, state):
        self._error = 0
        before = self._get_fmu_state()
        try:
            if "invalid" in state:
                raise ValueError(state["invalid"])
            self._apply_state(state)
        except Exception as err:  # noqa: BLE001 - the shim returns fmi2Error; nothing changed
            self._apply_state(before)
            self._fail(f"fmi2SetFMUstate failed: {err}")

    def _apply_state(self, state):
        self._overrides = dict(state["overrides"])
        self._initialized = False
        if state["initialized"]:
            p = self.params().validated()
            self._initialise(p)
            self._active = p
            self._initialized = True
            self._restore(state["model"])

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        try:
            return _PythonFmuSlave._fmu_state_from_bytes(state)
        except Exception as err:  # noqa: BLE001 - refused by _set_fmu_state
            return {"invalid": f"serialized FMU state is not readable: {err}"}
