"""The model check after a fit: are the residuals of each record and channel white, as the intervals assume?

A Ljung-Box portmanteau test of the residuals' autocorrelation up to LAGS lags (Ljung and Box 1978):
Q = n (n + 2) sum_k rho_k^2 / (n - k), chi-square with LAGS degrees of freedom for white residuals.  A record that
fails it is not described by the model to within white noise: the warning says what the autocorrelation
suggests (a slow process the model lacks, an offset, or coloured measurement noise).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import List, Sequence, Tuple

import numpy as np

LAGS = 20  # the autocorrelation is tested up to this lag (20 ms at 1 kHz)
ALPHA = 1e-3  # a white record fails one channel's test this rarely


@dataclass
class Whiteness:
    """The portmanteau test of one channel of one record."""

    record: str
    channel: str
    Q: float
    lags: int
    p_value: float
    rho_1: float  # the lag-1 autocorrelation
    rho_last: float  # the autocorrelation at the last lag tested: near rho_1 for a slow misfit, near 0 for noise
    mean_over_rms: float  # the residuals' mean against their RMS
    mean_z: float  # the residuals' mean in standard errors of a mean of white noise
    white: bool

    def as_json(self) -> dict:
        """For params.json."""
        return asdict(self)


def ljung_box(residual: np.ndarray, lags: int = LAGS) -> Tuple[float, float, np.ndarray]:
    """(Q, p-value, rho_1..rho_lags) of a residual series."""
    from scipy.stats import chi2

    e = np.asarray(residual, dtype=float) - float(np.mean(residual))
    n = len(e)
    denom = float(e @ e)
    if n <= lags + 1 or denom == 0.0:
        return 0.0, 1.0, np.zeros(lags)
    rho = np.array([float(e[k:] @ e[:-k]) / denom for k in range(1, lags + 1)])
    Q = n * (n + 2) * float(np.sum(rho**2 / (n - np.arange(1, lags + 1))))
    return Q, float(chi2.sf(Q, lags)), rho


def check(name: str, channel: str, residual: np.ndarray) -> Whiteness:
    """The whiteness test of one channel's residuals."""
    Q, p, rho = ljung_box(residual)
    rms = float(np.sqrt(np.mean(np.square(residual)))) or 1.0
    mean, sd = float(np.mean(residual)), float(np.std(residual)) or 1.0
    return Whiteness(name, channel, Q, LAGS, p, float(rho[0]), float(rho[-1]), mean / rms,
                     mean * math.sqrt(len(residual)) / sd, p >= ALPHA)


OFFSET_Z = 5.0  # a mean this many standard errors from 0 is an offset, not the noise


def suggestion(w: Whiteness) -> str:
    """What a failed test's autocorrelation (and the residuals' mean) suggests."""
    if abs(w.mean_z) > OFFSET_Z:
        return (f"the residuals' mean is {w.mean_z:.3g} standard errors from 0: an offset of the reading (fit it "
                f"with --fit-offsets), or a process of the strip the model lacks (drift, back-relaxation)")
    slow = w.rho_1 > 0.2 and w.rho_last > 0.5 * w.rho_1  # still correlated at the last lag: not the noise
    if slow and abs(w.mean_over_rms) > 0.5:
        return ("a misfit of one sign: an offset of the reading, or a slow process of the strip the model lacks "
                "(drift, back-relaxation)")
    if slow:
        return ("a slowly varying misfit: a process of the strip the model lacks (back-relaxation, drift, "
                "hysteresis) or another model structure")
    return ("coloured measurement noise or a sensor's lag (a delay: fit it with --fit-delay; a low-pass, an "
            "amplifier's filter, mains hum): the 95 % intervals assume white noise and are then too narrow")


def model_check(records: Sequence, simulated: Sequence[dict]) -> Tuple[List[Whiteness], List[str]]:
    """Tests of every record's channels (current, and the deflection where recorded) and the warnings."""
    checks, warnings = [], []
    for r, sim in zip(records, simulated, strict=True):
        channels = [("i", r.i - sim["i"])] + ([("y_tip", r.y - sim["y_tip"])] if r.y is not None else [])
        for channel, res in channels:
            if getattr(r, "observed", None) is not None:  # the dropped samples left out
                res = res[r.observed]
            w = check(r.path.name, channel, res)
            checks.append(w)
            if not w.white:
                p = f"p = {w.p_value:.2g}" if w.p_value > 0 else f"p < {math.ulp(0.0):.0e}"
                warnings.append(f"model check: the {channel} residuals of {w.record} are not white (Ljung-Box "
                                f"Q = {w.Q:.4g} over {w.lags} lags, {p}; lag-1 autocorrelation {w.rho_1:.2f}): "
                                f"{suggestion(w)}")
    return checks, warnings
