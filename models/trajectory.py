"""Whole-trajectory simulation for sampled voltage records, vectorised over time (identification).

The same exponential integrator as `models.stepper` (one sub-step per sample,
input held, the same `relax` / `charge_relaxation` / `substep_coefficients` updates),
written as linear recurrences x_{k+1} = a_k x_k + b_k that numpy solves for all samples at once: ~1000x faster
than stepping in Python, which is what lets `ipmc identify` evaluate the model hundreds of times per fit.
Every physical formula comes from `models.electrical` / `models.mechanical`.
Requires R_series = 0 (V is the voltage across the strip).

`simulate_record_jacobian` also returns the forward sensitivities of the same recurrences: differentiating
x_{k+1} = a_k x_k + b_k gives S_{k+1} = a_k S_k + (da_k x_k + db_k), a recurrence of the same form that the
same solver runs, one column per parameter.  The identification's Jacobian is exact to rounding
(tests/test_identification.py checks it against central differences).
"""
from __future__ import annotations

import math
from typing import Dict, Tuple

import numpy as np

from .discretise import foh_derivative
from .electrical import capacitance, polarity, series_resistance, total_current
from .mechanical import mode_frequency, quasi_static_tip
from .parameters import IPMCParams
from .stepper import charge_relaxation, relax, substep_coefficients, work_increment

# the coordinates of `simulate_record_jacobian`: logarithms, but k_y itself (it may be negative)
JACOBIAN_COORDINATES = ("R_p", "r_0", "r_1", "beta_r", "C_0", "c_1", "beta_c", "k_y", "omega", "zeta")
_RANGE = 460.0  # running products of a recurrence's factors stay above e^-460 ~ 1e-200 within a block
_FLOOR = 1e-250  # below it (factors of e^-29 or less: a rate beyond resolution), the plain loop


def linear_recurrence(a: np.ndarray, b: np.ndarray, x0: float = 0.0) -> np.ndarray:
    """x_0 = x0, x_{k+1} = a_k x_k + b_k for k = 0..n-1; returns x_1..x_n (0 <= a_k <= 1; b may be (n, m))."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if np.all(a == a[0]):  # a constant factor: a first-order IIR filter, in C
        from scipy.signal import lfilter

        zi = np.broadcast_to(np.asarray(x0, dtype=float) * a[0], (1,) + b.shape[1:])
        return lfilter([1.0], [1.0, -a[0]], b, axis=0, zi=zi)[0]
    out = np.empty_like(b)
    x = np.broadcast_to(np.asarray(x0, dtype=float), b.shape[1:]).copy()
    smallest = float(np.min(a))
    chunk = len(a) if smallest >= 1.0 else max(16, int(_RANGE / -math.log(max(smallest, 1e-300))))
    col = (slice(None),) + (None,) * (b.ndim - 1)
    for s in range(0, len(a), chunk):
        aa, bb = a[s:s + chunk], b[s:s + chunk]
        P = np.cumprod(aa)[col]  # P_k = a_0 ... a_k within the block
        if P[-1].min() >= _FLOOR:
            # x_{k+1} = P_k (x + sum_{j<=k} b_j / P_j); P_j >= e^-_RANGE keeps every term representable
            block = P * (x + np.cumsum(bb / P, axis=0))
        else:
            block = np.empty_like(bb)
            for k in range(len(aa)):
                x = aa[k] * x + bb[k]
                block[k] = x
        out[s:s + len(aa)] = block
        x = block[-1]
    return out


def _shift(x: np.ndarray) -> np.ndarray:
    """The values at the start of each interval (rest before the first): x_0..x_{n-1} from x_1..x_n."""
    return np.concatenate([np.zeros((1,) + x.shape[1:]), x[:-1]])


def _electrical(V: np.ndarray, dt: float, p: IPMCParams) -> Dict[str, np.ndarray]:
    """Every intermediate of the electrical recurrences over a record (the values at each interval's end)."""
    if p.R_series != 0.0:
        raise ValueError(f"parameter R_series = {p.R_series!r} Ohm: record simulation needs R_series = 0")
    V = np.asarray(V, dtype=float)
    s = polarity(V, p.V_sign)
    er, ec, er2, ec2 = substep_coefficients(p.replace(beam=False), dt)[:4]
    # migration states: m_{k+1} = relax(m_k, s_k, e^(-beta dt)) as a recurrence   (gen. 3.8, 3.9)
    m_r = linear_recurrence(np.full(len(V), er), s * (1.0 - er))
    m_c = linear_recurrence(np.full(len(V), ec), s * (1.0 - ec))
    m_r0, m_c0 = _shift(m_r), _shift(m_c)
    mid_r, mid_c = relax(m_r0, s, er2), relax(m_c0, s, ec2)
    # charge: exact with R_s, C frozen at the sub-step midpoint (3.10)-(3.13)
    a, q_inf = charge_relaxation(V, mid_r, mid_c, dt, p)
    q = linear_recurrence(a, q_inf * (1.0 - a))
    # conductance work (gen. 3.19): w += V (r_1/r_0) (|m_r(k+1)| - |m_r(k)|)
    w = np.cumsum(work_increment(V, m_r0, m_r, p))
    R_s = series_resistance(m_r, p.r_0, p.r_1)
    C = capacitance(m_c, p.C_0, p.c_1)
    v_C = q / C
    return {"V": V, "s": s, "er": er, "ec": ec, "er2": er2, "ec2": ec2, "m_r": m_r, "m_c": m_c, "m_r0": m_r0,
            "m_c0": m_c0, "mid_r": mid_r, "mid_c": mid_c, "a": a, "q_inf": q_inf, "q": q, "w": w, "R_s": R_s,
            "C": C, "v_C": v_C, "i": total_current(V, v_C, R_s, p.R_p), "y_qs": quasi_static_tip(v_C, R_s, w, p.k_y)}


def simulate_record(V: np.ndarray, dt: float, p: IPMCParams) -> Dict[str, np.ndarray]:
    """Response to V[k] held over [k dt, (k+1) dt] from rest; values at the end of each interval."""
    e = _electrical(V, dt, p)
    y_tip = beam_response(e["y_qs"], dt, p) if p.beam else e["y_qs"]
    return {"i": e["i"], "y_qs": e["y_qs"], "y_tip": y_tip, "R_s": e["R_s"], "C": e["C"], "v_C": e["v_C"]}


def beam_filter(coefficients) -> Tuple[np.ndarray, np.ndarray]:
    """(b, a) of the first mode's sampled response eta(z)/y_qs(z), from the 8 bending-mode sub-step coefficients."""
    p11, p12, g01, g11, p21, p22, g02, g12 = coefficients
    # z_{k+1} = Phi z_k + (G0 - G1) u_k + G1 u_{k+1}; eta(z)/u(z) = c (zI - Phi)^-1 (B0 + z B1), c = [1, 0],
    # c adj(zI - Phi) = [z - Phi22, Phi12], B0 = G0 - G1, B1 = G1
    b = np.array([g11, (g01 - g11) - p22 * g11 + p12 * g12, -p22 * (g01 - g11) + p12 * (g02 - g12)])
    return b, np.array([1.0, -(p11 + p22), p11 * p22 - p12 * p21])


def _beam_filter_derivative(c, dc) -> Tuple[np.ndarray, np.ndarray]:
    """Derivative of `beam_filter`'s (b, a) along dc (product rule on its bilinear formulas)."""
    p11, p12, g01, g11, p21, p22, g02, g12 = c
    d11, d12, dg01, dg11, d21, d22, dg02, dg12 = dc
    db = np.array([dg11,
                   (dg01 - dg11) - d22 * g11 - p22 * dg11 + d12 * g12 + p12 * dg12,
                   -d22 * (g01 - g11) - p22 * (dg01 - dg11) + d12 * (g02 - g12) + p12 * (dg02 - dg12)])
    return db, np.array([0.0, -(d11 + d22), d11 * p22 + p11 * d22 - d12 * p21 - p12 * d21])


def _beam_coefficients(p: IPMCParams, dt: float, omega: float):
    return tuple(float(v) for v in substep_coefficients(p.replace(beam=True), dt, omega)[4:])


def beam_response(y_qs: np.ndarray, dt: float, p: IPMCParams, omega: float = None) -> np.ndarray:
    """First-mode tip response to the quasi-static tip sampled at dt (first-order hold, from rest); y_qs: (n,) or
    (n, m)."""
    from scipy.signal import lfilter

    om = float(mode_frequency(p.E, p.rho, p.L, p.h)) if omega is None else omega
    b, a = beam_filter(_beam_coefficients(p, dt, om))
    u = np.concatenate([np.zeros((1,) + np.shape(y_qs)[1:]), y_qs])
    return lfilter(b, a, u, axis=0)[1:]


def simulate_record_jacobian(V: np.ndarray, dt: float, p: IPMCParams,
                             omega: float = None) -> Tuple[Dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """(simulate_record's outputs, d i / d theta, d y_tip / d theta): 10 x n Jacobians, a row per coordinate.

    theta = JACOBIAN_COORDINATES = (log R_p, log r_0, log r_1, log beta_r, log C_0, log c_1, log beta_c, k_y,
    log omega, log zeta); omega is the first mode's angular frequency (default: from E, rho, L, h).
    """
    e = _electrical(V, dt, p)
    V, n, h = e["V"], len(e["V"]), dt
    om = float(mode_frequency(p.E, p.rho, p.L, p.h)) if omega is None else float(omega)
    # d/d log beta of the migration states: S_{k+1} = e^(-beta h) S_k - beta h e^(-beta h) (m_k - s_k)
    dm_r = linear_recurrence(np.full(n, e["er"]), -p.beta_r * h * e["er"] * (e["m_r0"] - e["s"]))
    dm_c = linear_recurrence(np.full(n, e["ec"]), -p.beta_c * h * e["ec"] * (e["m_c0"] - e["s"]))
    dm_r0, dm_c0 = _shift(dm_r), _shift(dm_c)
    dmid_r = e["er2"] * dm_r0 - 0.5 * p.beta_r * h * e["er2"] * (e["m_r0"] - e["s"])
    dmid_c = e["ec2"] * dm_c0 - 0.5 * p.beta_c * h * e["ec2"] * (e["m_c0"] - e["s"])

    def d_law(m, dm, X, x_0, x_1):  # d/d (log x_0, log x_1, log beta) of x_0 / (1 + x_1 (1 - |m|)): (3.8), (3.9)
        X2 = X * X * (x_1 / x_0)
        return X, -X2 * (1.0 - np.abs(m)), X2 * np.sign(m) * dm

    R_mid = series_resistance(e["mid_r"], p.r_0, p.r_1)
    C_mid = capacitance(e["mid_c"], p.C_0, p.c_1)
    a, q0 = e["a"], _shift(e["q"])
    # rows 0-2 are r_0, r_1, beta_r (through R), rows 3-5 C_0, c_1, beta_c (through C); R_p does not enter q
    dR_mid = d_law(e["mid_r"], dmid_r, R_mid, p.r_0, p.r_1)
    dC_mid = d_law(e["mid_c"], dmid_c, C_mid, p.C_0, p.c_1)
    g = a * h / (R_mid * C_mid)  # da = g (dR / R + dC / C) for a = e^(-h / (R C))
    dq_forcing = np.empty((6, n))
    for j in range(3):
        # q_{k+1} = a_k q_k + (1 - a_k) q_inf_k, q_inf = C V: d q_{k+1} = a dq_k + da (q_k - q_inf) + (1 - a) V dC
        dq_forcing[j] = g * dR_mid[j] / R_mid * (q0 - e["q_inf"])
        dq_forcing[3 + j] = g * dC_mid[j] / C_mid * (q0 - e["q_inf"]) + (1.0 - a) * V * dC_mid[j]
    dq = linear_recurrence(a, dq_forcing.T).T
    R_s, C, v_C, w = e["R_s"], e["C"], e["v_C"], e["w"]
    dR = d_law(e["m_r"], dm_r, R_s, p.r_0, p.r_1)
    dC = d_law(e["m_c"], dm_c, C, p.C_0, p.c_1)
    # w = (r_1/r_0) cumsum(V (|m_r(k+1)| - |m_r(k)|)) (gen. 3.19)
    dw = (-w, w, np.cumsum(V * (p.r_1 / p.r_0) * (np.sign(e["m_r"]) * dm_r - np.sign(e["m_r0"]) * dm_r0)))
    Ji = np.zeros((10, n))
    Jq = np.zeros((10, n))
    Ji[0] = -V / p.R_p
    for j in range(6):
        dv = dq[j] / C - (v_C * dC[j - 3] / C if j >= 3 else 0.0)
        dRj = dR[j] if j < 3 else 0.0
        Ji[1 + j] = -dv / R_s - (V - v_C) * dRj / R_s**2
        Jq[1 + j] = p.k_y * (dv / R_s - v_C * dRj / R_s**2 + (dw[j] if j < 3 else 0.0))  # (gen. 3.19)
    Jq[7] = v_C / R_s + w
    out = {"i": e["i"], "y_qs": e["y_qs"], "R_s": R_s, "C": C, "v_C": v_C}
    if not p.beam:
        out["y_tip"] = e["y_qs"]
        return out, Ji, Jq
    out["y_tip"], Jy = _beam_jacobian(p, dt, om, e["y_qs"], Jq)
    return out, Ji, Jy

def _beam_jacobian(p: IPMCParams, dt: float, om: float, y_qs: np.ndarray,
                   Jq: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """(y_tip, d y_tip / d theta): the bending mode's filter of y_qs and of its Jacobian rows, and its own rows."""
    from scipy.signal import lfilter

    h, n = dt, len(y_qs)
    c = _beam_coefficients(p, dt, om)
    b, af = beam_filter(c)
    u = np.concatenate([[0.0], y_qs])
    eta = lfilter(b, af, u)
    Jy = np.zeros((10, n))
    Jy[1:8] = lfilter(b, af, np.hstack([np.zeros((7, 1)), Jq[1:8]]), axis=1)[:, 1:]
    A = [[0.0, 1.0], [-om * om, -2.0 * p.zeta * om]]
    B = [0.0, om * om]
    for row, (dA, dB) in ((8, ([[0.0, 0.0], [-2.0 * om * om, -2.0 * p.zeta * om]], [0.0, 2.0 * om * om])),
                          (9, ([[0.0, 0.0], [0.0, -2.0 * p.zeta * om]], [0.0, 0.0]))):
        dPhi, dG0, dG1 = foh_derivative(A, B, dA, dB, h)  # d/d log omega, d/d log zeta of the coefficients
        dc = (dPhi[0][0], dPhi[0][1], dG0[0], dG1[0], dPhi[1][0], dPhi[1][1], dG0[1], dG1[1])
        db, da_f = _beam_filter_derivative(c, dc)
        # a(z) eta = b(z) u  =>  a(z) d eta = db(z) u - da(z) eta
        Jy[row] = (lfilter(db, af, u) - lfilter(da_f, af, eta))[1:]
    return eta[1:], Jy

