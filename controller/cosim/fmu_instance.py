"""A thin, name-based handle on one FMI 2.0 co-simulation FMU instance (via fmpy).

The master and the tests talk to every FMU through this class: it speaks FMI only
(value references, fmi2 calls), never the plant's Python internals.
"""
from __future__ import annotations

import shutil
import tempfile
import zipfile
from ctypes import c_double, c_uint
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

STATUS = ["ok", "warning", "discard", "error", "fatal", "pending"]


class FMUError(RuntimeError):
    """An FMI call returned an error status; carries the FMU's log messages."""

    def __init__(self, instance: str, call: str, status: int, messages: Sequence[str]):
        label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        detail = "; ".join(messages[-3:]) if messages else "no message logged"
        super().__init__(f"{instance}: {call} returned fmi2{label.capitalize()}: {detail}")
        self.instance, self.call, self.status, self.messages = instance, call, status, list(messages)


class FMUInstance:
    """One instance of a co-simulation FMU, addressed by variable names."""

    def __init__(self, fmu_path: str | Path, instance_name: str = "instance", unzip_dir: Optional[str] = None,
                 logging_on: bool = False) -> None:
        self.path = Path(fmu_path)
        if not self.path.is_file():
            raise FileNotFoundError(f"FMU {self.path} does not exist (build it with `ipmc build`)")
        if not zipfile.is_zipfile(self.path):
            raise ValueError(f"FMU {self.path} is not an FMU (not a zip archive)")
        self.md = read_model_description(str(self.path))
        if self.md.coSimulation is None:
            raise ValueError(f"FMU {self.path} has no co-simulation interface")
        self._own_dir = unzip_dir is None
        self.unzip_dir = unzip_dir or extract(str(self.path), tempfile.mkdtemp(prefix="ipmc_fmu_"))
        self.name = instance_name
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log: List[Tuple[int, str, str]] = []  # (status, category, message)
        self._logger = fmi2CallbackLoggerTYPE(self._on_log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        # No fmpy logger proxy: it keeps one logger for the whole process, so with several
        # instances messages would reach the wrong one.  This project's FMUs pass literal
        # messages; another FMU's printf-style arguments arrive unformatted.
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
        self.time = 0.0

    # ---- logging ----

    def _on_log(self, env, instance, status, category, message):
        self.log.append((int(status), (category or b"").decode("utf-8", "replace"),
                         (message or b"").decode("utf-8", "replace")))

    def messages(self, min_status: int = 0) -> List[str]:
        """Logged messages with at least this status."""
        return [m for s, _, m in self.log if s >= min_status]

    def _call(self, what: str, fn, *args):
        start = len(self.log)
        try:
            return fn(*args)
        except FMICallException as err:
            fresh = [m for s, _, m in self.log[start:] if s >= 1]
            raise FMUError(self.name, what, err.status, fresh) from None

    # ---- life cycle ----

    def initialize(self, start_time: float = 0.0, stop_time: Optional[float] = None,
                   start_values: Optional[Dict[str, float]] = None) -> None:
        """setupExperiment, enter/exit initialisation with the given start values."""
        self._call("fmi2SetupExperiment", self.fmu.setupExperiment, None, start_time, stop_time)
        self._call("fmi2EnterInitializationMode", self.fmu.enterInitializationMode)
        if start_values:
            self.set(start_values)
        self._call("fmi2ExitInitializationMode", self.fmu.exitInitializationMode)
        self.time = start_time

    def step(self, h: float, t: Optional[float] = None) -> None:
        """fmi2DoStep over h from t (default: where the last step ended)."""
        t = self.time if t is None else t
        self._call("fmi2DoStep", self.fmu.doStep, t, h)
        self.time = t + h

    def reset(self) -> None:
        """fmi2Reset."""
        self._call("fmi2Reset", self.fmu.reset)
        self.time = 0.0

    def close(self) -> None:
        """Terminate, free the instance and delete the unpacked FMU (if this object unpacked it)."""
        try:
            self.fmu.terminate()
        except FMICallException:
            pass
        self.fmu.freeInstance()
        if self._own_dir:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)

    # ---- variables ----

    def vr(self, names: Iterable[str]) -> List[int]:
        """Value references of these variable names."""
        out = []
        for n in names:
            if n not in self.vars:
                raise KeyError(f"{self.path.name} has no variable {n!r}")
            out.append(self.vars[n].valueReference)
        return out

    def set(self, values: Dict[str, float]) -> None:
        """Set variables by name (Real, Integer or Boolean)."""
        groups: Dict[str, Tuple[list, list]] = {}
        for name, value in values.items():
            var = self.vars.get(name)
            if var is None:
                raise KeyError(f"{self.path.name} has no variable {name!r}")
            vrs, vals = groups.setdefault(var.type, ([], []))
            vrs.append(var.valueReference)
            vals.append(value)
        for typ, (vrs, vals) in groups.items():
            if typ == "Real":
                self._call("fmi2SetReal", self.fmu.setReal, vrs, [float(v) for v in vals])
            elif typ in ("Integer", "Enumeration"):
                self._call("fmi2SetInteger", self.fmu.setInteger, vrs, [int(v) for v in vals])
            elif typ == "Boolean":
                self._call("fmi2SetBoolean", self.fmu.setBoolean, vrs, [bool(v) for v in vals])
            else:
                raise TypeError(f"cannot set {typ} variables")

    def get(self, names: Sequence[str]) -> List[float]:
        """Get Real variables by name."""
        return self._call("fmi2GetReal", self.fmu.getReal, self.vr(names))

    def get_real_vr(self, vrs: List[int]) -> List[float]:
        """Get Real variables by value reference (hot path of the master)."""
        return self._call("fmi2GetReal", self.fmu.getReal, vrs)

    def set_real_vr(self, vrs: List[int], values: List[float]) -> None:
        """Set Real variables by value reference (hot path of the master)."""
        self._call("fmi2SetReal", self.fmu.setReal, vrs, values)

    def get_bool(self, names: Sequence[str]) -> List[bool]:
        """Get Boolean variables by name."""
        return self._call("fmi2GetBoolean", self.fmu.getBoolean, self.vr(names))

    # ---- hot path: raw ctypes calls with preallocated arrays ----

    def real_io(self, vrs: Sequence[int]) -> "RealIO":
        """Preallocated fmi2SetReal/fmi2GetReal for a fixed list of value references."""
        return RealIO(self, vrs)

    def fast_step(self, t: float, h: float) -> None:
        """fmi2DoStep with no keyword handling: the master's hot path."""
        start = len(self.log)
        try:
            self.fmu.fmi2DoStep(self.fmu.component, t, h, 1)
        except FMICallException as err:
            raise FMUError(self.name, "fmi2DoStep", err.status, [m for s, _, m in self.log[start:] if s >= 1]) from None
        self.time = t + h

    # ---- FMU state ----

    def get_state(self):
        """fmi2GetFMUstate (plus the master-side time)."""
        return self._call("fmi2GetFMUstate", self.fmu.getFMUstate), self.time

    def set_state(self, state) -> None:
        """fmi2SetFMUstate."""
        self._call("fmi2SetFMUstate", self.fmu.setFMUstate, state[0])
        self.time = state[1]

    def free_state(self, state) -> None:
        """fmi2FreeFMUstate."""
        self._call("fmi2FreeFMUstate", self.fmu.freeFMUstate, state[0])

    def serialize(self, state) -> bytes:
        """fmi2SerializeFMUstate."""
        return bytes(self._call("fmi2SerializeFMUstate", self.fmu.serializeFMUstate, state[0]))

    def deserialize(self, data: bytes, time: float):
        """fmi2DeSerializeFMUstate."""
        return self._call("fmi2DeSerializeFMUstate", self.fmu.deSerializeFMUstate, data), time


class RealIO:
    """fmi2SetReal / fmi2GetReal on fixed value references, without per-call allocation."""

    def __init__(self, slave: FMUInstance, vrs: Sequence[int]) -> None:
        n = len(vrs)
        self.slave, self.n = slave, n
        self.vr = (c_uint * n)(*vrs)
        self.val = (c_double * n)()
        self._set, self._get = slave.fmu.fmi2SetReal, slave.fmu.fmi2GetReal  # fmpy's typed calls

    def set(self, values: Sequence[float]) -> None:
        """Set the values (in the order of the value references)."""
        self.val[:] = values
        try:
            self._set(self.slave.fmu.component, self.vr, self.n, self.val)
        except FMICallException as err:
            raise FMUError(self.slave.name, "fmi2SetReal", err.status, self.slave.messages(1)[-3:]) from None

    def get(self):
        """The values (a ctypes array, indexable like a list)."""
        try:
            self._get(self.slave.fmu.component, self.vr, self.n, self.val)
        except FMICallException as err:
            raise FMUError(self.slave.name, "fmi2GetReal", err.status, self.slave.messages(1)[-3:]) from None
        return self.val
