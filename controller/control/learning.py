"""A learning layer for periodic references (`ipmc control --learn on`, docs/model.md C5): repetitive control
around the MPC, in the reference's harmonics.

Whatever the MPC's prediction model gets wrong about the strip (another strip, another model structure), on a
periodic reference the error it leaves repeats with the reference's period.  The layer adds a correction c(t) to
the reference the MPC is given, r'(t) = r(t) + c(t), and learns c once per period from the error e = r - y_meas
of the period that ended: c is a sum of the first HARMONICS harmonics of the reference's frequency, and each
period adds GAIN times the error's own harmonics, c <- c + GAIN e_H.  If the closed loop maps r' to y by T, the
error's harmonic h shrinks by |1 - GAIN T(j h w)| per period: for the MPC's loop T is near 1 at the reference's
low harmonics (it tracks its own model's prediction with preview), so the error falls by about half a period.
Higher harmonics, where T's phase turns, are not learned (the truncation is the layer's low-pass filter).  The
MPC's constraints hold: the correction only moves the reference it tracks.  Non-periodic references leave the
layer idle.
"""
from __future__ import annotations

import math
from typing import List, Optional

import numpy as np

HARMONICS = 5  # harmonics of the reference's frequency that are learned
GAIN = 0.5  # of the period's error added to the correction each period
SKIP_PERIODS = 1  # the start-up transient's periods, not learned from
SIGNIFICANCE = 3.0  # a harmonic is learned when it exceeds this many of its noise standard errors


class HarmonicLearning:
    """The correction c(t) to a periodic reference of `frequency` and how it learns it, period by period."""

    def __init__(self, frequency: float, harmonics: int = HARMONICS, gain: float = GAIN) -> None:
        if not (math.isfinite(frequency) and frequency > 0):
            raise ValueError(f"the learning layer needs a periodic reference: frequency = {frequency!r} Hz")
        self.frequency, self.w, self.period, self.gain = frequency, 2 * math.pi * frequency, 1.0 / frequency, gain
        self.h = np.arange(1, harmonics + 1)
        self.theta = np.zeros(len(self.h), dtype=complex)  # c(t) = Re sum theta_h e^{j h w t}
        self._sum = np.zeros(len(self.h), dtype=complex)  # the running period's error harmonics
        self._count, self._index = 0, 0
        self.norms: List[float] = []  # |theta| at the end of each period learned from (m)
        self.error_rms: List[float] = []  # the error's RMS over each period (m)
        self._sq = 0.0

    def correction(self, t: float) -> float:
        """c(t) in m."""
        return float(np.real(self.theta @ np.exp(1j * self.h * self.w * t)))

    def observe(self, t: float, error: float) -> None:
        """One sample's error r - y_meas at time t (samples uniform in time)."""
        index = int(math.floor(t / self.period + 1e-9))
        if index != self._index:  # the period that ended: learn from it
            self._learn()
            self._index = index
        if not math.isfinite(error):
            return
        self._sum += error * np.exp(-1j * self.h * self.w * t)
        self._sq += error * error
        self._count += 1

    def _learn(self) -> None:
        if self._count:
            self.error_rms.append(math.sqrt(self._sq / self._count))
            if self._index >= SKIP_PERIODS:
                E = 2.0 * self._sum / self._count  # the period's error harmonics
                # a harmonic within what noise of the period's RMS gives is not learned: the layer learns the
                # loop's repeating error, not the sensor's noise
                floor = SIGNIFICANCE * self.error_rms[-1] * math.sqrt(2.0 / self._count)
                self.theta = self.theta + self.gain * np.where(np.abs(E) > floor, E, 0.0)
                self.norms.append(float(np.linalg.norm(self.theta)))
        self._sum[:] = 0.0
        self._count, self._sq = 0, 0.0

    def follow(self, periods: int, learned: int, error_rms: float, norm: float) -> None:
        """Record what the C layer (ipmcctl_step_learning, the same steps) has learned, as observe would."""
        if periods > len(self.error_rms):
            self.error_rms.append(error_rms)
        if learned > len(self.norms):
            self.norms.append(norm)

    def summary(self, amplitudes: Optional[List[float]] = None) -> dict:
        """What it learned: the correction's norm after each period learned from, its harmonics (m; amplitudes:
        the C layer's |theta_h|, when it learned)."""
        return {"learning": {"frequency_Hz": self.w / (2 * math.pi), "harmonics": int(len(self.h)),
                             "gain": self.gain, "norm_per_period_m": list(self.norms),
                             "error_rms_per_period_m": list(self.error_rms),
                             "amplitudes_m": (amplitudes if amplitudes is not None
                                              else [float(abs(v)) for v in self.theta])}}


def for_reference(frequency: Optional[float]) -> Optional[HarmonicLearning]:
    """A layer for a reference of this frequency, or None (a reference with no period)."""
    return HarmonicLearning(frequency) if frequency else None
