"""The covariance of a least-squares fit whose residuals are not white: two sandwiches, batch means and an
autoregressive noise model.

For residuals r = f(theta) - data with Jacobian J, theta's covariance is A^-1 Omega A^-1 with A = J'J and Omega the
long-run covariance of the scores g_t = J_t r_t.  Two estimates of Omega, each blind where the other sees:

* batch means: the sums of g_t over blocks of B consecutive samples of one record and channel are nearly
  independent when B is well above the residuals' correlation length, and Omega = sum of their outer products
  (Kunsch 1989; the block idea of the bootstrap).  B is chosen from the residuals themselves: BLOCK_FACTOR times
  their integrated autocorrelation time, at least MIN_BLOCK samples.  It needs no model of the noise and holds
  for noise whose variance follows the signal, but loses the correlation across the blocks' edges.
* an autoregressive model of each record's and channel's residuals (order by BIC up to MAX_ORDER, Levinson-Durbin
  on their autocovariance): r = w / A(z) with white w of variance s2, so Omega = s2 M'M with M the Jacobian
  filtered backwards in time by 1 / A(z).  Exact for noise low-passed by a filter (a sensor's lag) and for a tone,
  whatever the block length; blind to a variance that changes along the record.

For white noise of constant variance both agree with s^2 (J'J)^-1 (also returned).
"""
from __future__ import annotations

import math
from typing import List, Tuple

import numpy as np

# blocks of 20 correlation times: the batch means lose the correlation across the blocks' edges, a bias of about
# one correlation time per block (at 10, the intervals of R_p, r_0 and E under 20 ms noise were 5-10 % narrow)
BLOCK_FACTOR = 20.0
MIN_BLOCK = 20
MAX_LAG = 2000  # samples: the autocorrelation is summed up to here at most
MAX_ORDER = 60  # of the residuals' autoregressive model (a 50 Hz tone at 1 kHz takes some 40)


def autocovariance(r: np.ndarray, lags: int) -> np.ndarray:
    """The biased sample autocovariance of r (mean removed) at lags 0 .. lags - 1."""
    e = r - r.mean()
    n = len(e)
    m = 1 << int(math.ceil(math.log2(2 * n)))
    f = np.fft.rfft(e, m)
    return np.fft.irfft(f * np.conj(f), m)[:min(n, lags)] / n


def correlation_time(r: np.ndarray) -> float:
    """The integrated autocorrelation time of r in samples: 1 + 2 sum of rho_k up to its first drop below 0.05."""
    acf = autocovariance(r, MAX_LAG)
    if acf[0] <= 0:
        return 1.0
    rho = acf / acf[0]
    below = np.nonzero(rho < 0.05)[0]
    stop = int(below[0]) if below.size else len(rho)
    return max(1.0, 1.0 + 2.0 * float(np.sum(rho[1:stop])))


def autoregression(r: np.ndarray, max_order: int = MAX_ORDER) -> Tuple[np.ndarray, float]:
    """(A's coefficients a_0 = 1 .. a_p, the innovations' variance) of r's autoregressive model, p by BIC."""
    acf = autocovariance(r, max_order + 1)
    n, p_max = len(r), len(acf) - 1
    a, err = np.ones(1), float(acf[0])
    if err <= 0:
        return a, 0.0
    best = (n * math.log(err), a, err)
    for p in range(1, p_max + 1):  # Levinson-Durbin
        k = -(acf[p] + a[1:] @ acf[p - 1:0:-1]) / err
        a = np.r_[a, 0.0] + k * np.r_[a, 0.0][::-1]
        err *= 1.0 - k * k
        if err <= 0:
            break
        bic = n * math.log(err) + p * math.log(n)
        if bic < best[0]:
            best = (bic, a.copy(), err)
    return best[1], best[2]


def autoregressive_omega(J: np.ndarray, r: np.ndarray, segments: List[int]) -> np.ndarray:
    """Omega = sum over segments of s2 M'M, M = J filtered backwards in time by 1 / A(z) of the segment's model."""
    from scipy.signal import lfilter

    omega, pos = np.zeros((J.shape[1], J.shape[1])), 0
    for length in segments:
        seg_r, seg_J = r[pos:pos + length], J[pos:pos + length]
        pos += length
        a, s2 = autoregression(seg_r)
        M = lfilter([1.0], a, seg_J[::-1], axis=0)[::-1] if len(a) > 1 else seg_J
        omega += s2 * M.T @ M
    return omega


def sandwich(J: np.ndarray, r: np.ndarray, segments: List[int]) -> Tuple[np.ndarray, float, np.ndarray]:
    """(covariance, the 95 % quantile for it, the white-noise covariance s^2 (J'J)^-1); J is (n, k).

    The covariance's diagonal is the larger of the batch-means and the autoregressive sandwich's, each
    parameter's: an interval is as wide as the noise model that sees more of the noise says."""
    from scipy.stats import t as student

    n, k = J.shape
    try:
        Ainv = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        bad = np.full((k, k), np.inf)
        return bad, 1.96, bad
    white = float(r @ r) / max(n - k, 1) * Ainv
    sums, pos = [], 0
    for length in segments:
        seg_r, seg_J = r[pos:pos + length], J[pos:pos + length]
        pos += length
        used = seg_r != 0  # samples not observed carry no residual
        B = max(MIN_BLOCK, int(math.ceil(BLOCK_FACTOR * correlation_time(seg_r[used] if used.any() else seg_r))))
        g = seg_J * seg_r[:, None]
        nb = max(1, length // B)
        edges = np.linspace(0, length, nb + 1).astype(int)
        sums.append(np.add.reduceat(g, edges[:-1], axis=0))
    G = np.vstack(sums)
    blocks = len(G)
    omega = G.T @ G * blocks / max(blocks - k, 1)  # the blocks' degrees of freedom, as s^2's n - k
    batch = Ainv @ omega @ Ainv
    model = Ainv @ autoregressive_omega(J, r, segments) @ Ainv * n / max(n - k, 1)
    # the larger variance of each parameter, its covariances with the others scaled along (a covariance matrix)
    b = np.diag(batch)
    scale = np.sqrt(np.maximum(b, np.diag(model)) / np.where(b > 0, b, 1.0))
    cov = batch * np.outer(scale, scale)
    return cov, float(student.ppf(0.975, max(blocks - k, 1))), white
