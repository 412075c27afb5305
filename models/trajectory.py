"""Whole-trajectory simulation for sampled voltage records, vectorised over time (identification).

The same exponential integrator as `models.stepper` (one sub-step per sample,
input held, the same `relax` / `charge_relaxation` / `substep_coefficients` updates),
written as linear recurrences x_{k+1} = a_k x_k + b_k that numpy solves for all samples at once: ~1000x faster than stepping in Python, which
is what lets `ipmc identify` evaluate the model hundreds of times per fit.
Every physical formula comes from `models.electrical` / `models.mechanical`.
Requires R_series = 0 (V is the voltage across the strip).
"""
from __future__ import annotations

from typing import Dict

import numpy as np

from .electrical import capacitance, polarity, series_resistance, total_current
from .mechanical import mode_frequency, quasi_static_tip
from .parameters import IPMCParams
from .stepper import charge_relaxation, relax, substep_coefficients, work_increment

_CHUNK = 512  # samples per block of the recurrence (keeps the running products in range)


def linear_recurrence(a: np.ndarray, b: np.ndarray, x0: float) -> np.ndarray:
    """x_0 = x0, x_{k+1} = a_k x_k + b_k for k = 0..n-1; returns x_1..x_n (0 < a_k <= 1)."""
    out = np.empty_like(b)
    x = x0
    for s in range(0, len(a), _CHUNK):
        aa, bb = a[s:s + _CHUNK], b[s:s + _CHUNK]
        P = np.cumprod(aa)  # P_k = a_0 ... a_k within the block
        # x_{k+1} = P_k (x + sum_{j<=k} b_j / P_j); P_j >= min(a)^CHUNK stays representable
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            acc = np.cumsum(np.where(P > 0, bb / P, 0.0))
        block = P * (x + acc)
        if not np.all(np.isfinite(block)) or np.any(P == 0):  # extreme rates: plain loop for this block
            block = np.empty_like(bb)
            for k in range(len(aa)):
                x = aa[k] * x + bb[k]
                block[k] = x
        out[s:s + len(aa)] = block
        x = block[-1]
    return out


def simulate_record(V: np.ndarray, dt: float, p: IPMCParams) -> Dict[str, np.ndarray]:
    """Response to V[k] held over [k dt, (k+1) dt] from rest; values at the end of each interval."""
    if p.R_series != 0.0:
        raise ValueError(f"parameter R_series = {p.R_series!r} Ohm: record simulation needs R_series = 0")
    V = np.asarray(V, dtype=float)
    s = polarity(V, p.V_sign)
    er, ec, er2, ec2 = substep_coefficients(p.replace(beam=False), dt)[:4]
    # migration states: m_{k+1} = relax(m_k, s_k, e^(-beta dt)) as a recurrence   (gen. 3.8, 3.9)
    m_r = linear_recurrence(np.full(len(V), er), s * (1.0 - er), 0.0)
    m_c = linear_recurrence(np.full(len(V), ec), s * (1.0 - ec), 0.0)
    m_r0 = np.r_[0.0, m_r[:-1]]
    m_c0 = np.r_[0.0, m_c[:-1]]
    # charge: exact with R_s, C frozen at the sub-step midpoint (3.10)-(3.13)
    a, q_inf = charge_relaxation(V, relax(m_r0, s, er2), relax(m_c0, s, ec2), dt, p)
    q = linear_recurrence(a, q_inf * (1.0 - a), 0.0)
    # conductance work (gen. 3.19): w += V (r_1/r_0) (|m_r(k+1)| - |m_r(k)|)
    w = np.cumsum(work_increment(V, m_r0, m_r, p))
    R_s = series_resistance(m_r, p.r_0, p.r_1)
    C = capacitance(m_c, p.C_0, p.c_1)
    v_C = q / C
    i = total_current(V, v_C, R_s, p.R_p)
    y_qs = quasi_static_tip(v_C, R_s, w, p.k_y)
    y_tip = beam_response(y_qs, dt, p) if p.beam else y_qs
    return {"i": i, "y_qs": y_qs, "y_tip": y_tip, "R_s": R_s, "C": C, "v_C": v_C}


def beam_response(y_qs: np.ndarray, dt: float, p: IPMCParams, omega: float = None) -> np.ndarray:
    """First-mode tip response to the quasi-static tip sampled at dt (first-order hold, from rest)."""
    from scipy.signal import lfilter

    om = float(mode_frequency(p.E, p.rho, p.L, p.h)) if omega is None else omega
    p11, p12, g01, g11, p21, p22, g02, g12 = (float(v) for v in substep_coefficients(p, dt, om)[4:])
    # z_{k+1} = Phi z_k + (G0 - G1) u_k + G1 u_{k+1}; output eta: a 2nd-order IIR filter on u
    u = np.r_[0.0, y_qs]
    A = np.array([[p11, p12], [p21, p22]])
    B0 = np.array([g01 - g11, g02 - g12])
    B1 = np.array([g11, g12])
    tr, det = A[0, 0] + A[1, 1], A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    # eta(z)/u(z) = c (zI - A)^-1 (B0 + z B1), c = [1, 0], c adj(zI - A) = [z - A22, A12]
    b = np.array([B1[0], B0[0] - A[1, 1] * B1[0] + A[0, 1] * B1[1], -A[1, 1] * B0[0] + A[0, 1] * B0[1]])
    a = np.array([1.0, -tr, det])
    eta = lfilter(b, a, u)
    return eta[1:]
