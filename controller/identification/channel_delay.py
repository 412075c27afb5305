"""A delay between the two channels of a record: the deflection as a sensor with a lag reports it, the model's
deflection read d seconds late (linear interpolation between samples, rest before the record)."""
from __future__ import annotations

from typing import Tuple

import numpy as np


def delayed(x: np.ndarray, delay: float, dt: float) -> Tuple[np.ndarray, np.ndarray]:
    """(x(t - delay), its derivative in delay) on the samples t_k = (k + 1) dt of x (the last axis), with x = 0
    at t = 0 and before (the record starts from rest) and held after its end."""
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    ext = np.concatenate([np.zeros(x.shape[:-1] + (1,)), x], axis=-1)  # ext[k] = x at t = k dt
    u = np.arange(1, n + 1) - delay / dt  # where each sample is read, in steps
    j = np.clip(np.floor(u).astype(int), 0, n)
    frac = np.clip(u - j, 0.0, 1.0)
    lo, hi = ext[..., j], ext[..., np.minimum(j + 1, n)]
    return lo + frac * (hi - lo), -(hi - lo) / dt
