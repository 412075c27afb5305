"""Mechanical model: tip law (3.19), strip dynamics, deflection along x (3.21)-(3.31).

* Tip law.  (3.19) says dy/dt = -k_y di/dt: the tip moves as the current decays.
  For a step from rest that is y(t) = k_y (i(0+) - i(t)).  For arbitrary V(t) we
  keep the rate law but exclude the part of di/dt caused by dV/dt (the resistive,
  instantaneous part of the current moves no ions), i.e. dy/dt = -k_y di/dt|_V.
  With i = V_s/R_p + (V_s - v_C)/R_s this integrates to

      y_qs = k_y (v_C / R_s + w),    dw/dt = -V_s d(1/R_s)/dt              (gen. 3.19)

  where w (V/Ohm) accumulates the change of the series conductance under the
  applied voltage.  From rest under a step, w = V (1/R_s(0) - 1/R_s(t)) and y_qs is
  exactly k_y (i(0+) - i(t)).
* Strip dynamics: the first Euler-Bernoulli bending mode of the clamped-free strip
  driven by the quasi-static tip: eta'' + 2 zeta w1 eta' + w1^2 eta = w1^2 y_qs,
  w1 = 1.8751^2 / L^2 sqrt(E I / (rho A)).  Its static limit is the thesis law.
* Profile along x: a uniform load q (Fig. 17, (3.21)-(3.23)) with the exact
  curvature (3.25)-(3.27); shear (3.24) is neglected as the thesis argues.  The load
  is chosen so that the profile's tip equals the tip law.

All functions work on floats, numpy arrays and casadi expressions.
"""
from __future__ import annotations

import math
from typing import Any, Tuple

import numpy as np

from .backend import ops
from .electrical import abs_migration_rate

BETA1_L = 1.8751040687119611  # first root of cos(b) cosh(b) = -1 (clamped-free beam)
_GL_X, _GL_W = np.polynomial.legendre.leggauss(48)
_GL_X = 0.5 * (_GL_X + 1.0)  # nodes on [0, 1]
_GL_W = 0.5 * _GL_W


def quasi_static_tip(v_C: Any, R_s: Any, w: Any, k_y: Any) -> Any:
    """Quasi-static tip deflection y_qs = k_y (v_C / R_s + w) (generalised 3.19)."""
    return k_y * (v_C / R_s + w)


def conductance_work_rate(V_s: Any, m_r: Any, p: Any) -> Any:
    """dw/dt = -V_s d(1/R_s)/dt = V_s (r_1 / r_0) d|m_r|/dt (generalised 3.19 with 3.8)."""
    return V_s * (p.r_1 / p.r_0) * abs_migration_rate(m_r, V_s, p.beta_r, p.V_sign)


def second_moment_per_area(h: Any) -> Any:
    """I / A = h^2 / 12 for a rectangular section (width cancels)."""
    return h * h / 12.0


def bending_stiffness(E: Any, w: Any, h: Any) -> Any:
    """E I with I = w h^3 / 12."""
    return E * w * h**3 / 12.0


def mode_frequency(E: Any, rho: Any, L: Any, h: Any) -> Any:
    """First bending mode omega_1 (rad/s) of a clamped-free Euler-Bernoulli strip."""
    return BETA1_L**2 / L**2 * ops(E, rho, L, h).sqrt(E * second_moment_per_area(h) / rho)


def beam_rhs(eta: Any, eta_dot: Any, y_qs: Any, omega: Any, zeta: Any) -> Tuple[Any, Any]:
    """First-mode dynamics of the tip: (d eta/dt, d eta_dot/dt)."""
    return eta_dot, omega * omega * (y_qs - eta) - 2.0 * zeta * omega * eta_dot


# ---- deflection along x: uniform load, (3.21)-(3.31) ----


def linear_profile(x: Any, q: Any, L: Any, EI: Any) -> Any:
    """Small-slope uniform-load cantilever: y = q x^2 (6L^2 - 4Lx + x^2) / (24 EI)."""
    return q * x * x * (6.0 * L * L - 4.0 * L * x + x * x) / (24.0 * EI)


def _sine_of_slope(xi: Any, K0: Any) -> Any:
    # Integrating (3.26) once with M = q (L - x)^2 / 2 ((3.21) with M(L) = M'(L) = 0):
    # y' / sqrt(1 + y'^2) = q (L^3 - (L - x)^3) / (6 EI) = K0 (1 - (1 - x/L)^3).
    return K0 * (1.0 - (1.0 - xi) ** 3)


def large_slope(xi: Any, K0: Any) -> Any:
    """Slope y'(x) of the exact-curvature profile (3.25)-(3.27) at xi = x/L, load number K0 = qL^3/(6EI)."""
    s = _sine_of_slope(xi, K0)
    return s / ops(s).sqrt(1.0 - s * s)


def large_profile_unit(xi: Any, K0: Any) -> Any:
    """y(x)/L of the exact-curvature profile at xi = x/L (Gauss-Legendre quadrature of the slope)."""
    acc = 0.0
    for node, weight in zip(_GL_X, _GL_W, strict=True):
        acc = acc + weight * large_slope(node * xi, K0)
    return acc * xi


def load_number(q: Any, L: Any, EI: Any) -> Any:
    """K0 = q L^3 / (6 EI): the sine of the tip slope under the uniform load q."""
    return q * L**3 / (6.0 * EI)


def large_profile(x: Any, q: Any, L: Any, EI: Any) -> Any:
    """Deflection y(x) under uniform load q with the exact curvature (3.26); requires |K0| < 1."""
    return L * large_profile_unit(x / L, load_number(q, L, EI))


PROFILE_MAX_TIP_RATIO = 1.0  # |y_tip| / L beyond which the profile is held at this ratio (docs/model.md M2)


def load_number_for_tip(y_tip: Any, L: Any, iterations: int = 12) -> Any:
    """K0 whose exact-curvature profile has tip deflection y_tip (Newton on K0 = u / sqrt(1 + u^2)).

    |y_tip| / L is clipped to PROFILE_MAX_TIP_RATIO: beyond it the formulation (3.26),
    with x the horizontal coordinate, has left its meaning (the slope tends to 90 deg).
    """
    target = ops(y_tip, L).clip(y_tip / L, -PROFILE_MAX_TIP_RATIO, PROFILE_MAX_TIP_RATIO)
    u = 4.0 * target / 3.0  # small-slope guess: y_tip / L = 3 K0 / 4
    for _ in range(iterations):
        o = ops(u)
        root = o.sqrt(1.0 + u * u)
        K0 = u / root
        g = 0.0
        dg = 0.0
        for node, weight in zip(_GL_X, _GL_W, strict=True):
            s = K0 * (1.0 - (1.0 - node) ** 3)
            c = 1.0 - s * s
            g = g + weight * s / o.sqrt(c)
            dg = dg + weight * (1.0 - (1.0 - node) ** 3) / (c * o.sqrt(c))
        u = u - (g - target) / (dg / root**3)
    return u / ops(u).sqrt(1.0 + u * u)


def profile_for_tip(x: Any, y_tip: Any, L: Any) -> Tuple[Any, Any]:
    """(y(x), slope at tip) of the exact-curvature uniform-load profile whose tip is y_tip."""
    K0 = load_number_for_tip(y_tip, L)
    return L * large_profile_unit(x / L, K0), large_slope(1.0, K0)


# ---- the profile at the FMU's fixed points x_k = k L / N_PROFILE, as a Chebyshev table ----
# Newton + quadrature (above) costs ~1 ms per evaluation; a host that records every output at
# every step cannot afford it.  The profile at the fixed points, divided by the tip, is a smooth
# even function of tau = y_tip / L on the clip range, so a Chebyshev series in
# u = 2 (tau / PROFILE_MAX_TIP_RATIO)^2 - 1 reproduces it to 5e-11 with PROFILE_DEGREE + 1 terms
# (tested against `profile_for_tip`): ~40 ns in C, a few us on floats.

N_PROFILE = 10
PROFILE_DEGREE = 12
_PROFILE_TABLE = None


def profile_table() -> np.ndarray:
    """Chebyshev coefficients (N_PROFILE + 1, PROFILE_DEGREE + 1): rows y(x_k) / (L tau), k = 1..N, and slope / tau."""
    global _PROFILE_TABLE
    if _PROFILE_TABLE is None:
        n = PROFILE_DEGREE + 1
        u = np.cos(np.pi * (np.arange(n) + 0.5) / n)  # Chebyshev points of the first kind: tau > 0
        tau = PROFILE_MAX_TIP_RATIO * np.sqrt(0.5 * (u + 1.0))
        K0 = load_number_for_tip(tau, 1.0)
        xi = np.arange(1, N_PROFILE + 1) / N_PROFILE
        F = np.vstack([large_profile_unit(x, K0) for x in xi] + [large_slope(1.0, K0)]) / tau
        T = np.polynomial.chebyshev.chebvander(u, PROFILE_DEGREE)  # (n, n): T_k(u_j)
        coeffs = F @ T * (2.0 / n)
        coeffs[:, 0] *= 0.5
        # the last fixed point is the tip: y(L) / (L tau) = 1 by definition, so that row is exact rather than
        # fitted (the fit's other coefficients are rounding, ~1e-16), and costs no arithmetic
        coeffs[N_PROFILE - 1] = 0.0
        coeffs[N_PROFILE - 1, 0] = 1.0
        _PROFILE_TABLE = coeffs
    return _PROFILE_TABLE


def fixed_point_profile(y_tip: Any, L: Any) -> Tuple[Any, Any]:
    """(y(x_k) for k = 1..N_PROFILE, slope at the tip) of the profile whose tip is y_tip (clipped as above)."""
    o = ops(y_tip, L)
    tau = o.clip(y_tip / L, -PROFILE_MAX_TIP_RATIO, PROFILE_MAX_TIP_RATIO)
    u = 2.0 * (tau / PROFILE_MAX_TIP_RATIO) ** 2 - 1.0
    table = profile_table()
    if o.name == "casadi":  # straight-line code for the generated C: the same polynomials in power form,
        # by Estrin's scheme (short dependency chains; the power-form coefficients of a degree-12
        # Chebyshev series on [-1, 1] cost at most ~3 of the 16 digits)
        vals = [_estrin(np.polynomial.chebyshev.cheb2poly(row), u) for row in table]
        return [L * tau * vals[k] for k in range(N_PROFILE)], tau * vals[N_PROFILE]
    # T_k(u) = cos(k arccos u): the same basis in two numpy calls (|u| <= 1 after the clip)
    vals = table @ np.cos(_DEGREES * math.acos(o.clip(u, -1.0, 1.0)))
    return L * tau * vals[:N_PROFILE], tau * vals[N_PROFILE]


_DEGREES = np.arange(PROFILE_DEGREE + 1, dtype=float)


def _estrin(coeffs: np.ndarray, x: Any) -> Any:
    """sum_j coeffs[j] x^j, evaluated pairwise: (c0 + c1 x) + x^2 (c2 + c3 x) + ..."""
    terms, power = [float(c) for c in coeffs], x
    while len(terms) > 1:
        terms = [terms[k] + power * terms[k + 1] if k + 1 < len(terms) else terms[k] for k in range(0, len(terms), 2)]
        power = power * power
    return terms[0]


def normalised_per_length(y: Any, L: Any) -> Any:
    """Deflection per unit length y / L (section 6.2)."""
    return y / L


def normalised_per_volume(y: Any, L: Any, w: Any, h: Any) -> Any:
    """Deflection per unit volume y / (L w h) (section 6.2)."""
    return y / (L * w * h)
