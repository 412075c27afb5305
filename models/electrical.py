"""Electrical model of the IPMC strip (thesis section 3.2-3.3, eqs. 3.1-3.18, Table 1).

Circuit (Fig. 10): the polymer resistance R_p in parallel with a series branch
R_s(t) + C(t).  The thesis gives R_s and C as logistic functions of the time
since a voltage step, (3.8) and (3.9).  Here they are functions of *migration
states* m_r, m_c in [-1, 1] (0 = ions at rest, +-1 = fully migrated towards one
electrode) obeying

    dm/dt = beta * (s(V) - m),    s(V) = tanh(V / V_sign)            (gen. 3.8/3.9)

so that from rest under a constant positive voltage m = 1 - exp(-beta t) and

    R_s = r_0 / (1 + r_1 (1 - |m_r|)) = r_0 / (1 + r_1 exp(-beta_r t))      (3.8)
    C   = C_0 / (1 + c_1 (1 - |m_c|)) = C_0 / (1 + c_1 exp(-beta_c t))      (3.9)

exactly.  When the polarity reverses, m runs back through 0 (the initial values
of R_s and C) and then progresses towards the opposite polarity, as the end of
section 3.2 describes.  See docs/model.md for the derivation and the choices.

Every function works on floats, numpy arrays and casadi expressions (models.backend).
"""
from __future__ import annotations

from typing import Any, Tuple

from .backend import ops

# Tie-break for sign(m) at m == 0: the one-sided derivative of |m| from rest follows the polarity.
_TIE = 1e-300


def polarity(V: Any, V_sign: Any) -> Any:
    """Smooth polarity switch s(V) in (-1, 1) that drives ion migration."""
    return ops(V, V_sign).tanh(V / V_sign)


def migration_rate(m: Any, V: Any, beta: Any, V_sign: Any) -> Any:
    """dm/dt of a migration state: first-order approach to the polarity (gen. of 3.8/3.9)."""
    return beta * (polarity(V, V_sign) - m)


def abs_migration_rate(m: Any, V: Any, beta: Any, V_sign: Any) -> Any:
    """d|m|/dt, with the one-sided derivative at m = 0 taken in the direction of the polarity."""
    s = polarity(V, V_sign)
    return ops(m, V).sign(m + _TIE * s) * beta * (s - m)


def series_resistance(m_r: Any, r_0: Any, r_1: Any) -> Any:
    """R_s as a function of its migration state (3.8)."""
    return r_0 / (1.0 + r_1 * (1.0 - abs(m_r)))  # abs(): float, ndarray and casadi alike


def capacitance(m_c: Any, C_0: Any, c_1: Any) -> Any:
    """C as a function of its migration state (3.9)."""
    return C_0 / (1.0 + c_1 * (1.0 - abs(m_c)))


def series_resistance_step(t: Any, r_0: Any, r_1: Any, beta_r: Any) -> Any:
    """R_s(t) after a voltage step from rest, the thesis's closed form (3.8)."""
    return r_0 / (1.0 + r_1 * ops(t).exp(-beta_r * t))


def capacitance_step(t: Any, C_0: Any, c_1: Any, beta_c: Any) -> Any:
    """C(t) after a voltage step from rest, the thesis's closed form (3.9)."""
    return C_0 / (1.0 + c_1 * ops(t).exp(-beta_c * t))


def terminal_voltage(V: Any, v_C: Any, R_s: Any, R_p: Any, R_series: Any) -> Any:
    """Voltage V_s across the IPMC when V is applied through R_series (shunt + contact, section 5.3)."""
    # Kirchhoff: V = R_series i + V_s and i = V_s/R_p + (V_s - v_C)/R_s  (3.11)-(3.12)
    return (V + R_series * v_C / R_s) / (1.0 + R_series * (1.0 / R_p + 1.0 / R_s))


def branch_current(V_s: Any, v_C: Any, R_s: Any) -> Any:
    """Current i_s through the R_s-C branch (3.11), (3.13): i_s = (V_s - v_C) / R_s."""
    return (V_s - v_C) / R_s


def total_current(V_s: Any, v_C: Any, R_s: Any, R_p: Any) -> Any:
    """Total current i = i_s + V_s / R_p (3.12)."""
    return branch_current(V_s, v_C, R_s) + V_s / R_p


def electrical_rhs(q: Any, m_r: Any, m_c: Any, V_s: Any, R_s: Any, C: Any, p: Any) -> Tuple[Any, Any, Any]:
    """Time derivatives of (charge q = C v_C, m_r, m_c) for the terminal voltage V_s."""
    dq = branch_current(V_s, q / C, R_s)  # (3.10): i_s = d(C v_C)/dt
    dm_r = migration_rate(m_r, V_s, p.beta_r, p.V_sign)
    dm_c = migration_rate(m_c, V_s, p.beta_c, p.V_sign)
    return dq, dm_r, dm_c


# ---- geometric laws (3.1), (3.3): used to carry Table 1 from specimen A to other sizes ----


def parallel_resistance_geometry(rho_m: Any, delta: Any, area: Any) -> Any:
    """R_p = rho_m * delta / A (3.1)."""
    return rho_m * delta / area


def series_branch_geometry(rho_s: Any, delta_s: Any, eps_s: Any, area: Any) -> Tuple[Any, Any]:
    """(R_s, C) = (rho_s delta_s / A, eps_s A / delta_s) (3.3)."""
    return rho_s * delta_s / area, eps_s * area / delta_s


# ---- the thesis's identification form (3.15)-(3.18), for a step from rest ----


def step_response_coefficients(t: Any, p: Any) -> Tuple[Any, Any, Any]:
    """(Theta, Psi(t), Phi(t)) of Theta di/dt + Psi i = Phi V_s, (3.15)-(3.18), for a step from rest."""
    # From (3.10)-(3.13) with V_s constant: C R_s di/dt + (C dR_s/dt + R_s dC/dt + 1) i
    #   = dC/dt V_s + (C dR_s/dt + R_s dC/dt + 1) V_s / R_p   (3.14);
    # multiplied by D = (1 + r_1 e^-beta_r t)(1 + c_1 e^-beta_c t) it gives (3.16)-(3.18).
    o = ops(t)
    er = p.r_1 * o.exp(-p.beta_r * t)
    ec = p.c_1 * o.exp(-p.beta_c * t)
    theta = p.C_0 * p.r_0  # (3.16)
    psi = (1.0 + ec + er + ec * er + p.C_0 * p.r_0 * p.beta_r * er / (1.0 + er)
           + p.r_0 * p.C_0 * p.beta_c * ec / (1.0 + ec))  # (3.17)
    phi = p.C_0 * p.beta_c * ec * (1.0 + er) / (1.0 + ec) + psi / p.R_p  # (3.18)
    return theta, psi, phi
