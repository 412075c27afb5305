"""Fixed-input time stepping of the plant, as the FMU needs it (plain floats + numpy, no scipy).

Over a communication step the input V is held (zero-order hold).  The step is
split into equal sub-steps no longer than `H_MAX`, each advanced by an
exponential integrator fit for the stiffness of every part of `models.plant.rhs`:

* migration states (gen. 3.8/3.9): dm/dt = beta (s - m) is linear with constant s
  while the terminal voltage V_s is constant, so m(t + h) = s + (m - s) e^(-beta h)
  is exact (R_series = 0); with R_series > 0, s is averaged over the sub-step
  (predictor-corrector, second order);
* conductance work (gen. 3.19): dw/dt = V_s (r_1/r_0) d|m_r|/dt integrates to
  w + V_s (r_1/r_0) (|m_r(t+h)| - |m_r(t)|), exact for constant V_s;
* charge (3.10)-(3.13): dq/dt = (V - k q/C)/(G R_s) with k = 1 + R_series/R_p,
  G = 1 + R_series (1/R_p + 1/R_s) is linear in q; with R_s and C frozen at the
  sub-step midpoint it is solved exactly (exponential midpoint rule, second order,
  A-stable: any RC time constant, however small, is stable);
* first bending mode: linear, advanced exactly for a quasi-static tip that varies
  linearly over the sub-step (first-order-hold discretisation, matrix exponential).

`tests/test_model.py` checks it against scipy's solve_ivp on `models.plant.rhs`.
"""
from __future__ import annotations

import math
from typing import Dict, List, Sequence, Tuple

import numpy as np

from .electrical import capacitance, polarity, series_resistance
from .mechanical import mode_frequency, quasi_static_tip
from .parameters import IPMCParams
from .plant import REST, Algebraic, algebraic

H_MAX = 0.02  # s, longest sub-step


def expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small dense matrices)."""
    with np.errstate(all="ignore"):  # overflow shows as non-finite entries, checked by the caller
        return _expm(M)


def _expm(M: np.ndarray) -> np.ndarray:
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


class _SubstepCoefficients:
    """Everything of a sub-step that depends only on its length h."""

    __slots__ = ("h", "er", "ec", "er2", "ec2", "beam")

    def __init__(self, p: IPMCParams, omega: float, h: float) -> None:
        self.h = h
        self.er, self.ec = math.exp(-p.beta_r * h), math.exp(-p.beta_c * h)
        self.er2, self.ec2 = math.exp(-0.5 * p.beta_r * h), math.exp(-0.5 * p.beta_c * h)
        self.beam = beam_foh(omega, p.zeta, h) if p.beam else None
        if self.beam is not None and not all(math.isfinite(v) for row in self.beam for v in row):
            raise ValueError(f"the bending mode ({omega / (2 * math.pi):.3g} Hz, zeta = {p.zeta!r}) cannot be "
                             f"discretised over {h!r} s; use a smaller step or beam = false")


class PlantStepper:
    """Integrates the plant over communication steps of any length with V held."""

    def __init__(self, p: IPMCParams) -> None:
        self.p = p.validated()
        self.omega = float(mode_frequency(p.E, p.rho, p.L, p.h))
        self._coeffs: Dict[float, _SubstepCoefficients] = {}
        self._k = 1.0 + p.R_series / p.R_p
        self.reset()
        rest = algebraic(self.x, 0.0, p)
        if not all(math.isfinite(v) for v in rest):
            raise ValueError("the parameter set gives non-finite outputs at rest (over- or underflow); "
                             "check for extreme values")

    def reset(self, x: Sequence[float] = REST) -> None:
        """Set the state (default: at rest)."""
        self.x: List[float] = [float(v) for v in x]
        p = self.p
        self._y_qs = quasi_static_tip(self.x[0] / capacitance(self.x[2], p.C_0, p.c_1),
                                      series_resistance(self.x[1], p.r_0, p.r_1), self.x[3], p.k_y)

    def _coefficients(self, h: float) -> _SubstepCoefficients:
        c = self._coeffs.get(h)
        if c is None:
            if len(self._coeffs) > 64:  # variable step sizes: keep the cache bounded
                self._coeffs.clear()
            c = self._coeffs[h] = _SubstepCoefficients(self.p, self.omega, h)
        return c

    def _charge(self, q: float, V: float, m_r: float, m_c: float, h: float) -> float:
        # exact solution of the charge equation with R_s, C frozen at (m_r, m_c)
        p = self.p
        R = series_resistance(m_r, p.r_0, p.r_1)
        C = capacitance(m_c, p.C_0, p.c_1)
        G = 1.0 + p.R_series * (1.0 / p.R_p + 1.0 / R)
        q_inf = C * V / self._k
        return q_inf + (q - q_inf) * math.exp(-h * self._k / (G * R * C))

    def _terminal(self, q: float, V: float, m_r: float, m_c: float) -> float:
        p = self.p
        if p.R_series == 0.0:
            return V
        R = series_resistance(m_r, p.r_0, p.r_1)
        v_C = q / capacitance(m_c, p.C_0, p.c_1)
        return (V + p.R_series * v_C / R) / (1.0 + p.R_series * (1.0 / p.R_p + 1.0 / R))

    def _substep(self, x: List[float], V: float, c: _SubstepCoefficients, y0: float) -> Tuple[List[float], float]:
        p = self.p
        q, mr, mc, w, eta, deta = x
        Vs0 = self._terminal(q, V, mr, mc)
        s = polarity(Vs0, p.V_sign)
        mr1 = s + (mr - s) * c.er
        mc1 = s + (mc - s) * c.ec
        q1 = self._charge(q, V, s + (mr - s) * c.er2, s + (mc - s) * c.ec2, c.h)
        Vs = Vs0
        if p.R_series != 0.0:  # corrector: V_s moves with v_C
            Vs = 0.5 * (Vs0 + self._terminal(q1, V, mr1, mc1))
            s = polarity(Vs, p.V_sign)  # polarity at the mean terminal voltage
            mr1 = s + (mr - s) * c.er
            mc1 = s + (mc - s) * c.ec
            q1 = self._charge(q, V, s + (mr - s) * c.er2, s + (mc - s) * c.ec2, c.h)
        w1 = w + Vs * (p.r_1 / p.r_0) * (abs(mr1) - abs(mr))
        R1 = series_resistance(mr1, p.r_0, p.r_1)
        C1 = capacitance(mc1, p.C_0, p.c_1)
        y1 = quasi_static_tip(q1 / C1, R1, w1, p.k_y)
        if c.beam is not None:
            r1, r2 = c.beam
            du = y1 - y0
            eta, deta = (r1[0] * eta + r1[1] * deta + r1[2] * y0 + r1[3] * du,
                         r2[0] * eta + r2[1] * deta + r2[2] * y0 + r2[3] * du)
        return [q1, mr1, mc1, w1, eta, deta], y1

    def advance(self, V: float, dt: float) -> Algebraic:
        """Advance the state by dt (s) with V held; return the algebraic outputs at the end."""
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"step size dt = {dt!r} s must be finite and > 0")
        if not math.isfinite(V):
            raise ValueError(f"input V = {V!r} V is not finite; a finite voltage in V is required")
        n = max(1, int(math.ceil(dt / H_MAX - 1e-9)))
        c = self._coefficients(dt / n)
        x, y = self.x, self._y_qs
        for _ in range(n):
            x, y = self._substep(x, V, c, y)
        if not math.isfinite(x[0] + x[1] + x[2] + x[3] + x[4] + x[5] + y):  # nan/inf anywhere
            raise ValueError(f"the state became non-finite stepping {dt!r} s at V = {V!r} V; "
                             f"the parameters are outside the range the integrator can resolve")
        self.x, self._y_qs = x, y
        return algebraic(x, V, self.p)

    def outputs(self, V: float) -> Algebraic:
        """Algebraic outputs at the current state for input V."""
        return algebraic(self.x, V, self.p)
