"""The covariance of a least-squares fit whose residuals are not white: the sandwich with batch means.

For residuals r = f(theta) - data with Jacobian J, theta's covariance is A^-1 Omega A^-1 with A = J'J and Omega the
long-run covariance of the scores g_t = J_t r_t.  Omega is estimated by batch means: the sums of g_t over blocks
of B consecutive samples of one record and channel are nearly independent when B is well above the residuals'
correlation length, and Omega = sum of their outer products (Kunsch 1989; the block idea of the bootstrap).  B is
chosen from the residuals themselves: BLOCK_FACTOR times their integrated autocorrelation time, at least
MIN_BLOCK samples.  For white noise of constant variance it agrees with s^2 (J'J)^-1 (also returned).
"""
from __future__ import annotations

import math
from typing import List, Tuple

import numpy as np

BLOCK_FACTOR = 10.0
MIN_BLOCK = 20
MAX_LAG = 2000  # samples: the autocorrelation is summed up to here at most


def correlation_time(r: np.ndarray) -> float:
    """The integrated autocorrelation time of r in samples: 1 + 2 sum of rho_k up to its first drop below 0.05."""
    e = r - r.mean()
    n = len(e)
    m = 1 << int(math.ceil(math.log2(2 * n)))
    f = np.fft.rfft(e, m)
    acf = np.fft.irfft(f * np.conj(f), m)[:min(n, MAX_LAG)]
    if acf[0] <= 0:
        return 1.0
    rho = acf / acf[0]
    below = np.nonzero(rho < 0.05)[0]
    stop = int(below[0]) if below.size else len(rho)
    return max(1.0, 1.0 + 2.0 * float(np.sum(rho[1:stop])))


def sandwich(J: np.ndarray, r: np.ndarray, segments: List[int]) -> Tuple[np.ndarray, float, np.ndarray]:
    """(covariance, the 95 % quantile for it, the white-noise covariance s^2 (J'J)^-1); J is (n, k)."""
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
    cov = Ainv @ omega @ Ainv
    return cov, float(student.ppf(0.975, max(blocks - k, 1))), white
