"""Discretisation of linear time-invariant models, written once for numpy and for casadi.

Every linear part of the project (the first bending mode, the linear literature
variants) is a continuous model dz/dt = A z + B u; `zoh` and `foh` turn it into the
exact discrete step for an input held over the step (zero-order hold) or varying
linearly over it (first-order hold), the way python-control's `sample_system`
serves every linear model.  Both go through `expm`, which evaluates on numpy
arrays (the FMU, identification) and on casadi SX matrices (the generated C of
IPMC_native.fmu): the same scaling-and-squaring Taylor series on both.
"""
from __future__ import annotations

import math
from typing import Any, Optional, Sequence, Tuple

import numpy as np

from .backend import is_symbolic

TAYLOR_TERMS = 20  # after scaling to norm <= 1: truncation error below 1e-18
MAX_SQUARINGS = 128  # symbolic case: squarings are selected, not counted (norms up to 2^127)


def matrix(rows: Sequence[Sequence[Any]]) -> Any:
    """A dense matrix from rows of floats (numpy array) or of casadi expressions (SX)."""
    if any(is_symbolic(v) for r in rows for v in r):
        import casadi as ca

        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array(rows, dtype=float)


def _squarings(norm: float) -> int:
    return max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0


def expm(M: Any, squarings: Any = None) -> Any:
    """Matrix exponential of a small dense matrix by scaling and squaring of a Taylor series.

    squarings: a fixed count for a symbolic M whose norm is known to stay below 2^(squarings - 1) (e.g. a step
    length with an upper bound): the generated code then squares that often, with no selection.
    """
    if is_symbolic(M):
        return _expm_symbolic(M, squarings)
    with np.errstate(all="ignore"):  # overflow shows as non-finite entries, checked by the caller
        norm = float(np.max(np.sum(np.abs(M), axis=1)))
        s = _squarings(norm)
        out = _taylor(M / (2.0**s), np.eye(M.shape[0]), lambda a, b: a @ b)
        for _ in range(s):
            out = out @ out
    return out


def _taylor(A: Any, eye: Any, mul) -> Any:
    term, out = eye, eye
    for k in range(1, TAYLOR_TERMS):
        term = mul(term, A) / k
        out = out + term
    return out


def squarings_for(norm: float) -> int:
    """The squarings `expm` takes for a matrix of this infinity norm (a bound gives a fixed count)."""
    return _squarings(norm)


def _expm_symbolic(M: Any, squarings: Any = None) -> Any:
    import casadi as ca

    if squarings is not None:
        out = _taylor(M / (2.0**squarings), ca.SX.eye(M.shape[0]), ca.mtimes)
        for _ in range(squarings):
            out = ca.mtimes(out, out)
        return out
    norm = ca.mmax(ca.sum2(ca.fabs(M)))
    s = ca.if_else(norm > 0.5, ca.fmax(0, ca.ceil(ca.log(norm) / math.log(2.0)) + 1), 0)
    out = _taylor(M / (2.0**s), ca.SX.eye(M.shape[0]), ca.mtimes)
    for j in range(MAX_SQUARINGS):
        out = ca.if_else(j < s, ca.mtimes(out, out), out)
    return out


def zoh(A: Sequence[Sequence[Any]], B: Sequence[Any], h: Any, h_max: Any = None) -> Tuple[Any, Any]:
    """(Ad, Bd) of dz/dt = A z + B u with u held over [0, h]: z(h) = Ad z(0) + Bd u.

    h_max: a bound on a symbolic h (and numeric A, B), which fixes the squarings of `expm`.
    """
    n = len(B)
    E = expm(matrix(_zoh_rows(A, B, h)), _bounded_squarings(_zoh_rows, A, B, h, h_max))
    return [[E[r, c] for c in range(n)] for r in range(n)], [E[r, n] for r in range(n)]


def _zoh_rows(A: Sequence[Sequence[Any]], B: Sequence[Any], h: Any) -> list:
    # augmented state [z, u], u held
    n = len(B)
    return [[A[r][c] * h for c in range(n)] + [B[r] * h] for r in range(n)] + [[0.0] * (n + 1)]


def _bounded_squarings(rows, A: Sequence[Sequence[Any]], B: Sequence[Any], h: Any, h_max: Any,
                       bound: Optional[Tuple[Sequence[Sequence[float]], Sequence[float]]] = None) -> Optional[int]:
    """The squarings of `expm` for the augmented matrix rows(A, B, h), at the bound h_max of a symbolic h and the
    numeric bound (A, B) of a symbolic A, B (None: nothing symbolic to bound, or a symbol unbounded: expm chooses)."""
    if bound is not None:
        A, B = bound
    elif not is_symbolic(h):
        return None
    length = h_max if is_symbolic(h) else h
    if length is None or any(is_symbolic(v) for v in [*B, *(v for row in A for v in row)]):
        return None
    return squarings_for(float(np.max(np.sum(np.abs(np.array(rows(A, B, length), dtype=float)), axis=1))))


def _foh_rows(A: Sequence[Sequence[Any]], B: Sequence[Any], h: Any, coupling: float = 1.0) -> list:
    # augmented state [z, u, u'], u' = (u(h) - u(0)) / h carried as a constant
    n = len(B)
    return ([[A[r][c] * h for c in range(n)] + [B[r] * h, 0.0] for r in range(n)]
            + [[0.0] * n + [0.0, coupling], [0.0] * (n + 2)])


def _foh_blocks(E: Any, n: int) -> Tuple[Any, Any, Any]:
    return ([[E[r, c] for c in range(n)] for r in range(n)], [E[r, n] for r in range(n)],
            [E[r, n + 1] for r in range(n)])


def foh(A: Sequence[Sequence[Any]], B: Sequence[Any], h: Any, h_max: Any = None,
        bound: Optional[Tuple[Sequence[Sequence[float]], Sequence[float]]] = None) -> Tuple[Any, Any, Any]:
    """(Phi, G0, G1) with z(h) = Phi z(0) + G0 u(0) + G1 (u(h) - u(0)) for u linear over [0, h].

    h_max: a bound on a symbolic h; bound: numeric (A, B) whose augmented matrix's norm is at least a symbolic
    A's and B's; together they fix the squarings of `expm`.
    """
    return _foh_blocks(expm(matrix(_foh_rows(A, B, h)), _bounded_squarings(_foh_rows, A, B, h, h_max, bound)),
                       len(B))


def foh_derivative(A: Sequence[Sequence[float]], B: Sequence[float], dA: Sequence[Sequence[float]],
                   dB: Sequence[float], h: float) -> Tuple[Any, Any, Any]:
    """Derivatives (dPhi, dG0, dG1) of `foh(A, B, h)` along (dA, dB), exact (numpy).

    The derivative of expm(M) along dM is the upper right block of expm([[M, dM], [0, M]])
    (Van Loan, 1978): the same `expm`, no finite difference.
    """
    M = np.array(_foh_rows(A, B, h), dtype=float)
    dM = np.array(_foh_rows(dA, dB, h, coupling=0.0), dtype=float)
    m = M.shape[0]
    big = np.block([[M, dM], [np.zeros((m, m)), M]])
    return _foh_blocks(expm(big)[:m, m:], len(B))
