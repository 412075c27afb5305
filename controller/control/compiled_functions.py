"""The controller's casadi functions as generated C, called through ctypes without casadi's per-call cost.

A casadi Function called from Python converts every argument to a DM and every result back (about
30 us per call, more than the prediction's whole arithmetic).  Here the same Function is turned into C by
casadi's code generator, compiled once into the user cache (controller.compiled.cache), and called with
preallocated buffers.  Without a compiler (or with IPMC_COMPILE=0) the casadi Function itself runs: the
callers see the same numbers either way (tests/test_compiled.py).
"""
from __future__ import annotations

import ctypes
from typing import Dict, Tuple

import casadi as ca
import numpy as np

from ipmc_fmu.controller.compiled.cache import load_library

PREFIX = "ipmcctl_"  # generated symbols never meet a libc name (a bare `step` collides with glibc's step())


def _dense_named(name: str, f: ca.Function) -> ca.Function:
    """The same function under the prefixed name, with dense outputs (the buffers are dense) and common
    subexpressions computed once (the prediction's N steps share the mode's exponential in E's factor: 24-29 us
    per sample without, 14-16 us with)."""
    ins = [ca.SX.sym(f"in{k}", f.sparsity_in(k)) for k in range(f.n_in())]
    outs = f.call(ins)
    return ca.Function(PREFIX + name, ins, [ca.densify(o) for o in outs], {"cse": True})


class _Shape:
    """Dense buffer shapes of a function's inputs and outputs (vectors 1-D, matrices 2-D column-major)."""

    def __init__(self, f: ca.Function) -> None:
        self.ins = [(f.size1_in(k), f.size2_in(k)) for k in range(f.n_in())]
        self.outs = [(f.size1_out(k), f.size2_out(k)) for k in range(f.n_out())]

    @staticmethod
    def array(shape: Tuple[int, int]) -> np.ndarray:
        rows, cols = shape
        return np.zeros(rows * cols) if cols == 1 else np.zeros((rows, cols), order="F")


class CompiledFunction:
    """One generated function of a loaded library: call(*inputs) -> tuple of numpy outputs (fresh copies)."""

    def __init__(self, lib: ctypes.CDLL, f: ca.Function) -> None:
        shape = _Shape(f)
        self.name = f.name()
        fn = getattr(lib, self.name)
        fn.restype = ctypes.c_int
        fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        self._fn = fn
        work = getattr(lib, self.name + "_work")
        sizes = [ctypes.c_longlong() for _ in range(4)]  # casadi_int is long long
        work(*[ctypes.byref(s) for s in sizes])
        n_arg, n_res, n_iw, n_w = (s.value for s in sizes)
        self.inputs = [_Shape.array(s) for s in shape.ins]
        self.outputs = [_Shape.array(s) for s in shape.outs]
        P = ctypes.POINTER(ctypes.c_double)
        self._arg = (P * max(n_arg, 1))(*[b.ctypes.data_as(P) for b in self.inputs])
        self._res = (P * max(n_res, 1))(*[b.ctypes.data_as(P) for b in self.outputs])
        self._iw = (ctypes.c_longlong * max(n_iw, 1))()
        self._w = (ctypes.c_double * max(n_w, 1))()
        self._lib = lib  # the library lives as long as a function of it

    def __call__(self, *args) -> tuple:
        for buf, value in zip(self.inputs, args, strict=True):
            buf[...] = value
        if self._fn(self._arg, self._res, self._iw, self._w, 0):
            raise RuntimeError(f"generated function {self.name} failed")
        return tuple(o.copy() for o in self.outputs)


class InterpretedFunction:
    """The casadi Function itself behind the same interface (no compiler, or IPMC_COMPILE=0)."""

    def __init__(self, f: ca.Function) -> None:
        self._f, self._shape, self.name = f, _Shape(f), f.name()

    def __call__(self, *args) -> tuple:
        res = self._f(*args)
        res = res if isinstance(res, (tuple, list)) else (res,)
        out = []
        for r, (rows, cols) in zip(res, self._shape.outs, strict=True):
            a = np.asarray(ca.densify(r) if isinstance(r, ca.DM) else r, dtype=float)
            out.append(a.reshape(rows * cols) if cols == 1 else np.asfortranarray(a.reshape(rows, cols)))
        return tuple(out)


def compile_functions(functions: Dict[str, ca.Function], tag: str) -> Dict[str, object]:
    """name -> callable for each casadi Function: generated C when it can be compiled, casadi otherwise."""
    named = {name: _dense_named(name, f) for name, f in functions.items()}
    gen = ca.CodeGenerator(f"{tag}.c", {"with_header": False, "prefix": PREFIX})
    for f in named.values():
        gen.add(f)
    # -O1: as fast as -O2 on this long straight-line code (29.7 against 28.6 us for the MPC iteration), and
    # compiled in 30 % less time (4.8 against 6.7 s on first use)
    lib = load_library(gen.dump(), tag, "-O1")
    if lib is None:
        return {name: InterpretedFunction(f) for name, f in named.items()}
    return {name: CompiledFunction(lib, f) for name, f in named.items()}
