"""The composed IPMC plant: electrical model + tip law + first bending mode.

State x = (q, m_r, m_c, w, eta, eta_dot):
    q        charge of the capacitor C (C),             v_C = q / C        (3.10)
    m_r, m_c migration states of R_s and C (1)                             (gen. 3.8, 3.9)
    w        accumulated series-conductance change (V/Ohm)                 (gen. 3.19)
    eta      tip deflection of the first bending mode (m)
    eta_dot  its velocity (m/s)
Input V: the voltage applied at the clamp (through R_series).

`rhs` and `algebraic` work on floats, numpy arrays and casadi expressions, so the
FMU (numeric) and the MPC (symbolic) evaluate the very same equations.
"""
from __future__ import annotations

from typing import Any, NamedTuple, Sequence, Tuple

from .electrical import (
    capacitance,
    electrical_rhs,
    series_resistance,
    terminal_voltage,
    total_current,
)
from .mechanical import beam_rhs, conductance_work_rate, mode_frequency, quasi_static_tip
from .parameters import IPMCParams

STATE_NAMES: Tuple[str, ...] = ("q", "m_r", "m_c", "w", "eta", "eta_dot")
N_STATES = len(STATE_NAMES)
REST: Tuple[float, ...] = (0.0,) * N_STATES


class Algebraic(NamedTuple):
    """Quantities that follow from the state and the input without integration."""

    R_s: Any
    C: Any
    v_C: Any
    V_s: Any
    i: Any
    y_qs: Any
    y_tip: Any


def algebraic(x: Sequence[Any], V: Any, p: IPMCParams) -> Algebraic:
    """Evaluate R_s, C, v_C, terminal voltage, current and tip deflection."""
    q, m_r, m_c, w, eta = x[0], x[1], x[2], x[3], x[4]
    R_s = series_resistance(m_r, p.r_0, p.r_1)  # (3.8)
    C = capacitance(m_c, p.C_0, p.c_1)  # (3.9)
    v_C = q / C
    V_s = terminal_voltage(V, v_C, R_s, p.R_p, p.R_series)
    i = total_current(V_s, v_C, R_s, p.R_p)  # (3.12)
    y_qs = quasi_static_tip(v_C, R_s, w, p.k_y)  # (3.19)
    return Algebraic(R_s, C, v_C, V_s, i, y_qs, eta if p.beam else y_qs)


def electrical_part_rhs(x: Sequence[Any], V: Any, p: IPMCParams) -> Tuple[Tuple[Any, Any, Any, Any], Algebraic]:
    """Derivatives of (q, m_r, m_c, w) and the algebraic quantities at (x, V)."""
    a = algebraic(x, V, p)
    dq, dm_r, dm_c = electrical_rhs(x[0], x[1], x[2], a.V_s, a.R_s, a.C, p)
    dw = conductance_work_rate(a.V_s, x[1], p)
    return (dq, dm_r, dm_c, dw), a


def rhs(x: Sequence[Any], V: Any, p: IPMCParams, omega: Any = None) -> Tuple[Any, ...]:
    """dx/dt of the whole plant; omega defaults to the first mode of (E, rho, L, h)."""
    (dq, dm_r, dm_c, dw), a = electrical_part_rhs(x, V, p)
    if p.beam:
        om = mode_frequency(p.E, p.rho, p.L, p.h) if omega is None else omega
        deta, deta_dot = beam_rhs(x[4], x[5], a.y_qs, om, p.zeta)
    else:
        deta, deta_dot = 0.0 * x[4], 0.0 * x[5]
    return dq, dm_r, dm_c, dw, deta, deta_dot


def state_nominals(p: IPMCParams) -> Tuple[Any, ...]:
    """Typical magnitudes of the states: a host's solver scales its tolerances with them (Model Exchange)."""
    # q ~ C_0 V_max, the migration states ~1, w ~ V_max r_1 / r_0 (gen. 3.19 from rest), the tip ~1 mm
    om = mode_frequency(p.E, p.rho, p.L, p.h)
    return (p.C_0 * p.V_max, 1.0, 1.0, p.V_max * p.r_1 / p.r_0, 1e-3, 1e-3 * om)


def steady_state(V: float, p: IPMCParams) -> Tuple[float, ...]:
    """Equilibrium reached from rest under a constant V (closed form; needs R_series = 0)."""
    if p.R_series != 0.0:
        raise ValueError(f"parameter R_series = {p.R_series!r} Ohm: the closed-form steady state needs R_series = 0")
    from .electrical import polarity

    s = polarity(V, p.V_sign)
    C = capacitance(s, p.C_0, p.c_1)
    w = V * (p.r_1 / p.r_0) * abs(s)  # integral of dw/dt at constant V from rest
    y = quasi_static_tip(V, series_resistance(s, p.r_0, p.r_1), w, p.k_y)
    return (C * V, s, s, w, y if p.beam else 0.0, 0.0)
