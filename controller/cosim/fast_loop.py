"""The master's hot loop as C (fast_loop.c), driving the FMI functions of the FMUs fmpy loaded.

Between two controller samples nothing but FMI calls happen, so those communication steps run in C: the
same calls, in the same order, on the same value table as the Python loop (controller.cosim.master._Loop),
which runs instead when no C compiler is at hand or IPMC_COMPILE=0.  The record is identical bit for bit
(tests/test_master.py).
"""
from __future__ import annotations

import ctypes
from ctypes import POINTER, Structure, c_double, c_int, c_long, c_size_t, c_uint, c_void_p
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

import numpy as np

from ipmc_fmu.controller.compiled.cache import load_library
from ipmc_fmu.controller.cosim.fmu_instance import FMUError

CALLS = {1: "fmi2SetReal", 2: "fmi2DoStep", 3: "fmi2GetReal"}


class _Component(Structure):
    _fields_ = [("component", c_void_p), ("set_real", c_void_p), ("get_real", c_void_p), ("do_step", c_void_p),
                ("n_in", c_size_t), ("in_vr", POINTER(c_uint)), ("in_src", POINTER(c_int)),
                ("in_buf", POINTER(c_double)),
                ("n_out", c_size_t), ("out_vr", POINTER(c_uint)), ("out_slot", POINTER(c_int)),
                ("out_buf", POINTER(c_double))]


_LIB: List[Optional[ctypes.CDLL]] = []


def _library() -> Optional[ctypes.CDLL]:
    """The compiled loop (compiled on first use), or None."""
    if not _LIB:
        lib = load_library(Path(__file__).with_name("fast_loop.c").read_text(encoding="utf-8"), "fast_loop")
        if lib is not None:
            lib.ipmcloop_run.restype = c_long
            lib.ipmcloop_run.argtypes = [c_void_p, c_int, c_void_p, c_long, c_long, c_double, c_int, c_void_p,
                                         c_void_p, c_long, c_void_p, POINTER(c_int), POINTER(c_int), POINTER(c_int),
                                         c_int]
        _LIB.append(lib)
    return _LIB[0]


def _address(fmu, name: str) -> int:
    return ctypes.cast(getattr(fmu.dll, name), c_void_p).value


class CompiledLoop:
    """Runs communication steps k0..k1 of a plan in C; reports the FMUError the Python loop would raise."""

    def __init__(self, lib: ctypes.CDLL, steps: Sequence[tuple], values: np.ndarray, rec_slots: Sequence[int],
                 rec: np.ndarray, time_col: np.ndarray, jacobi: bool = False) -> None:
        self.lib, self.values, self.rec, self.time_col = lib, values, rec, time_col
        self.jacobi = int(bool(jacobi))
        self.slaves = [s for s, *_ in steps]
        self._keep = []  # the arrays the C structures point into
        comps = (_Component * len(steps))()
        for c, (s, setter, src, getter, out_slots) in zip(comps, steps, strict=True):
            fmu = s.fmu
            c.component = fmu.component
            c.set_real, c.get_real = _address(fmu, "fmi2SetReal"), _address(fmu, "fmi2GetReal")
            c.do_step = _address(fmu, "fmi2DoStep")
            if setter:
                c.n_in, c.in_vr, c.in_src, c.in_buf = len(src), setter.vr, self._ints(src), setter.val
            if getter:
                c.n_out, c.out_vr, c.out_slot, c.out_buf = len(out_slots), getter.vr, self._ints(out_slots), getter.val
        self.comps = comps
        self.rec_slots = self._ints(rec_slots)
        self.n_rec, self.n_rows = len(rec_slots), rec.shape[1] if rec.ndim == 2 else 0
        self._failed, self._call, self._status = c_int(), c_int(), c_int()

    def _ints(self, items: Sequence[int]):
        arr = (c_int * max(len(items), 1))(*items)
        self._keep.append(arr)
        return arr

    def advance(self, k0: int, k1: int, h: float) -> Tuple[int, Optional[FMUError]]:
        """Steps k0 .. k1-1: (the first step not done, the error that stopped them or None)."""
        marks = [len(s.log) for s in self.slaves]
        done = self.lib.ipmcloop_run(self.comps, len(self.comps), self.values.ctypes.data, k0, k1, h, self.n_rec,
                                     self.rec_slots, self.rec.ctypes.data, self.n_rows, self.time_col.ctypes.data,
                                     ctypes.byref(self._failed), ctypes.byref(self._call), ctypes.byref(self._status),
                                     self.jacobi)
        if done > k0:
            for s in self.slaves:
                s.time = (done - 1) * h + h  # where the last step ended, as FMUInstance.fast_step records it
        if done < k1:
            s = self.slaves[self._failed.value]
            messages = [m for st, _, m in s.log[marks[self._failed.value]:] if st >= 1]
            return done, FMUError(s.name, CALLS[self._call.value], self._status.value, messages)
        return done, None


def compiled_loop(steps: Sequence[tuple], values: np.ndarray, rec_slots: Sequence[int], rec: np.ndarray,
                  time_col: np.ndarray, jacobi: bool = False) -> Optional[CompiledLoop]:
    """The C loop over these steps, or None (no C compiler, or IPMC_COMPILE=0)."""
    lib = _library()
    return None if lib is None else CompiledLoop(lib, steps, values, rec_slots, rec, time_col, jacobi)
