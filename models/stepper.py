"""Fixed-input time stepping of the plant, as the FMU needs it (numpy only, no scipy).

Over a communication step the input V is held (zero-order hold).  The step is
split into equal sub-steps no longer than `h_max`:
* the electrical states (q, m_r, m_c, w) advance by classical RK4; their fastest
  time scale (the RC branch, 1/beta) bounds `h_max`, so the explicit method stays
  well inside its stability region for any parameter set;
* the first bending mode is linear and can be stiff (113 Hz for specimen C), so it
  is advanced *exactly* for a quasi-static tip that varies linearly over the
  sub-step (first-order-hold discretisation via a matrix exponential).
The result is independent of the communication step to well below 0.1 %.
"""
from __future__ import annotations

import math
from typing import Dict, List, Sequence, Tuple

import numpy as np

from .mechanical import mode_frequency
from .parameters import IPMCParams
from .plant import REST, Algebraic, algebraic, electrical_part_rhs

H_MAX = 0.02  # s, upper bound of the RK4 sub-step
_FRACTION_OF_FASTEST = 0.1


def expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small dense matrices)."""
    norm = float(np.max(np.sum(np.abs(M), axis=1)))
    squarings = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    A = M / (2.0**squarings)
    term = np.eye(M.shape[0])
    out = term.copy()
    for k in range(1, 20):
        term = term @ A / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def beam_foh(omega: float, zeta: float, h: float) -> Tuple[Tuple[float, ...], ...]:
    """Exact discretisation of the first mode for an input linear over [0, h].

    Returns rows (Phi_11, Phi_12, G0_1, G1_1), (Phi_21, Phi_22, G0_2, G1_2) so that
    z(h) = Phi z(0) + G0 u(0) + G1 (u(h) - u(0)).
    """
    M = np.zeros((4, 4))
    M[0, 1] = 1.0
    M[1, 0] = -omega * omega
    M[1, 1] = -2.0 * zeta * omega
    M[1, 2] = omega * omega
    M[2, 3] = 1.0 / h  # u' = (u(h) - u(0)) / h, carried as the 4th state
    E = expm(M * h)
    return tuple(tuple(float(E[r, c]) for c in (0, 1, 2, 3)) for r in (0, 1))


def fastest_time_constant(p: IPMCParams) -> float:
    """Smallest time scale of the electrical states (s)."""
    R_par = p.R_series * p.R_p / (p.R_series + p.R_p)
    tau_rc = p.C_0 / (1.0 + p.c_1) * (p.r_0 / (1.0 + p.r_1) + R_par)
    return min(tau_rc, 1.0 / p.beta_r, 1.0 / p.beta_c)


class PlantStepper:
    """Integrates the plant over communication steps of any length with V held."""

    def __init__(self, p: IPMCParams) -> None:
        self.p = p.validated()
        self.omega = float(mode_frequency(p.E, p.rho, p.L, p.h))
        self.h_max = min(H_MAX, _FRACTION_OF_FASTEST * fastest_time_constant(p))
        self._foh: Dict[float, Tuple[Tuple[float, ...], ...]] = {}
        self.x: List[float] = list(REST)

    def reset(self, x: Sequence[float] = REST) -> None:
        """Set the state (default: at rest)."""
        self.x = [float(v) for v in x]

    def _foh_for(self, h: float) -> Tuple[Tuple[float, ...], ...]:
        table = self._foh.get(h)
        if table is None:
            if len(self._foh) > 64:  # variable step sizes: keep the cache bounded
                self._foh.clear()
            table = self._foh[h] = beam_foh(self.omega, self.p.zeta, h)
        return table

    def advance(self, V: float, dt: float) -> Algebraic:
        """Advance the state by dt (s) with V held; return the algebraic outputs at the end."""
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"step size dt = {dt!r} s must be finite and > 0")
        if not math.isfinite(V):
            raise ValueError(f"input V = {V!r} V is not finite; a finite voltage in V is required")
        n = max(1, int(math.ceil(dt / self.h_max - 1e-9)))
        h = dt / n
        p = self.p
        x = self.x
        beam = p.beam
        (r1, r2) = self._foh_for(h) if beam else ((0.0,) * 4, (0.0,) * 4)
        h2 = 0.5 * h
        h6 = h / 6.0
        d1, a = electrical_part_rhs(x, V, p)
        for _ in range(n):
            q, mr, mc, w, eta, deta = x
            y0 = a.y_qs
            d2, _ = electrical_part_rhs((q + h2 * d1[0], mr + h2 * d1[1], mc + h2 * d1[2], w + h2 * d1[3], eta), V, p)
            d3, _ = electrical_part_rhs((q + h2 * d2[0], mr + h2 * d2[1], mc + h2 * d2[2], w + h2 * d2[3], eta), V, p)
            d4, _ = electrical_part_rhs((q + h * d3[0], mr + h * d3[1], mc + h * d3[2], w + h * d3[3], eta), V, p)
            q += h6 * (d1[0] + 2.0 * (d2[0] + d3[0]) + d4[0])
            mr += h6 * (d1[1] + 2.0 * (d2[1] + d3[1]) + d4[1])
            mc += h6 * (d1[2] + 2.0 * (d2[2] + d3[2]) + d4[2])
            w += h6 * (d1[3] + 2.0 * (d2[3] + d3[3]) + d4[3])
            d1, a = electrical_part_rhs((q, mr, mc, w, eta), V, p)
            if beam:
                du = a.y_qs - y0
                eta, deta = (
                    r1[0] * eta + r1[1] * deta + r1[2] * y0 + r1[3] * du,
                    r2[0] * eta + r2[1] * deta + r2[2] * y0 + r2[3] * du,
                )
            x = [q, mr, mc, w, eta, deta]
        self.x = x
        return a._replace(y_tip=x[4]) if beam else a

    def outputs(self, V: float) -> Algebraic:
        """Algebraic outputs at the current state for input V."""
        return algebraic(self.x, V, self.p)
