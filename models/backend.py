"""Numeric / symbolic dispatch: one formula, three back-ends (float, numpy, casadi).

The model functions in this package are written once against a tiny set of
elementary operations.  `ops(*args)` picks the implementation from the type of
the arguments:

* plain Python floats  -> `math` (the FMU hot path: no array overhead),
* numpy arrays         -> `numpy`,
* casadi SX/MX/DM      -> `casadi` (the MPC and identification build symbolic
  expressions from the *same* functions).

casadi is imported lazily so that the FMU, which ships this package in its
`resources/`, runs on a Python that has numpy only.
"""
from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np


def _sign_float(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


MATH = SimpleNamespace(
    name="math",
    clip=lambda x, lo, hi: min(max(x, lo), hi),
    exp=math.exp,
    tanh=math.tanh,
    sqrt=math.sqrt,
    fabs=abs,
    sign=_sign_float,
    fmax=max,
    where=lambda c, a, b: a if c else b,
    sin=math.sin,
    floor=lambda x: float(math.floor(x)) if math.isfinite(x) else x,  # IEEE: floor(+-inf) = +-inf, as in C
)

NUMPY = SimpleNamespace(
    name="numpy",
    clip=np.clip,
    exp=np.exp,
    tanh=np.tanh,
    sqrt=np.sqrt,
    fabs=np.abs,
    sign=np.sign,
    fmax=np.maximum,
    where=np.where,
    sin=np.sin,
    floor=np.floor,
)

_CASADI: SimpleNamespace | None = None


def _casadi_ops() -> SimpleNamespace:
    global _CASADI
    if _CASADI is None:
        import casadi as ca

        _CASADI = SimpleNamespace(
            name="casadi", exp=ca.exp, tanh=ca.tanh, sqrt=ca.sqrt, fabs=ca.fabs, sign=ca.sign,
            clip=lambda x, lo, hi: ca.fmin(ca.fmax(x, lo), hi), fmax=ca.fmax, where=ca.if_else, sin=ca.sin,
            floor=ca.floor,
        )
    return _CASADI


def nearest(o: SimpleNamespace, x: Any) -> Any:
    """x rounded to the nearest integer, halves upwards: floor(x + 1/2), the same bits in every back-end."""
    return o.floor(x + 0.5)


def is_symbolic(x: Any) -> bool:
    """True for casadi SX/MX/DM objects (without importing casadi)."""
    return type(x).__module__.startswith("casadi")


def ops(*args: Any) -> SimpleNamespace:
    """Return the elementary-operation namespace fit for these arguments."""
    for a in args:  # fast path: the FMU evaluates on plain floats every step
        if type(a) is not float:
            break
    else:
        return MATH
    for a in args:
        if is_symbolic(a):
            return _casadi_ops()
        trace = getattr(type(a), "TRACE_OPS", None)  # models.specialise's tracing values
        if trace is not None:
            return trace
    for a in args:
        if isinstance(a, np.ndarray):
            return NUMPY
    return MATH
