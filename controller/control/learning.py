"""A learning layer for periodic references (`ipmc control --learn on`, docs/model.md C5): repetitive control
around the MPC, in the reference's odd harmonics.

Whatever the MPC's prediction model gets wrong about the strip (another strip, another model structure), on a
periodic reference the error it leaves repeats with the reference's period.  The layer adds a correction c(t) to
the reference the MPC is given, r'(t) = r(t) + c(t), and learns c from the error e = r - y_meas: c is a sum of the
odd harmonics of the reference's frequency up to HARMONICS, and each half period adds GAIN times the error's own
harmonics over the half period that ended, c <- c + GAIN e_H.  Half a period is enough, and twice as fast as a
whole one, because the strip is odd in its voltage: driven by a zero-mean sine the loop's error is half-wave
antisymmetric, e(t + P/2) = -e(t), so it has only odd harmonics, and over half a period these are orthogonal to
each other (docs/model.md C18).  If the closed loop maps r' to y by T, the error's harmonic h shrinks by
|1 - GAIN T(j h w)| per half period: for the MPC's loop T is near 1 at the reference's low harmonics (it tracks
its own model's prediction with preview), so the error falls by about half each time.  That holds while T's
phase at the harmonic stays within 90 degrees; beyond it (a prediction model that does not know the strip's
bending mode, near it) the same step makes the error grow.  So the layer measures T at each
harmonic from its own steps (docs/model.md C8): the change of the correction between two half periods and the
change of the error it caused give T(j h w) ~ -(E_k - E_k-1) / (c_k - c_k-1), taken when the change of the
correction stands out of the noise, and each step is GAIN E / T-estimate.  A harmonic's first estimate replaces the
guess T = 1 it starts from (C16); later estimates are averaged.  Harmonics above HARMONICS are not learned (the
truncation is the layer's low-pass filter), nor are the even ones (a strip whose bending differs with the
voltage's sign leaves them in the error, C18).  What the layer zeroes is the tip's error, not the reading's: given
the reading's delay behind the tip (the sensor's lag), it takes that delay out of each harmonic.  The MPC's
constraints hold: the correction only moves the reference it tracks.  Non-periodic references leave the layer idle.
"""
from __future__ import annotations

import math
from typing import List, Optional

import numpy as np

HARMONICS = 13  # the highest harmonic of the reference's frequency that is learned (the odd ones up to it)
GAIN = 0.5  # of the half period's error added to the correction each half period
SKIP_WINDOWS = 2  # the start-up transient's half periods (its first period), not learned from
SIGNIFICANCE = 3.0  # a harmonic is learned when it exceeds this many of its noise standard errors
RESIDUAL_FLOOR = 0.1  # of the half period's RMS: the least the noise is taken to be once the harmonics are removed
RESPONSE_RANGE = (0.2, 20.0)  # a measured |T(j h w)| outside it is taken for noise, not the loop


def odd_harmonics(highest: int) -> np.ndarray:
    """The harmonics the layer learns: the odd ones, 1 .. highest."""
    return np.arange(1, highest + 1, 2)


class HarmonicLearning:
    """The correction c(t) to a periodic reference of `frequency` and how it learns it, half period by half period."""

    def __init__(self, frequency: float, harmonics: int = HARMONICS, gain: float = GAIN,
                 sensor_lag: float = 0.0) -> None:
        if not (math.isfinite(frequency) and frequency > 0):
            raise ValueError(f"the learning layer needs a periodic reference: frequency = {frequency!r} Hz")
        if not (math.isfinite(sensor_lag) and 0.0 <= sensor_lag <= 0.25 / frequency):
            raise ValueError(f"the learning layer's sensor lag = {sensor_lag!r} s must be finite, >= 0 and at most a "
                             f"quarter of the period ({0.25 / frequency:g} s)")
        self.frequency, self.w, self.period, self.gain = frequency, 2 * math.pi * frequency, 1.0 / frequency, gain
        self.window = 0.5 * self.period  # what it learns from at a time
        self.sensor_lag = float(sensor_lag)  # the reading's delay behind the tip (s): the layer learns the tip's error
        self.harmonics = int(harmonics)  # the highest harmonic learned
        self.h = odd_harmonics(harmonics)
        n = len(self.h)
        self.theta = np.zeros(n, dtype=complex)  # c(t) = Re sum theta_h e^{j h w t}
        self.response = np.ones(n, dtype=complex)  # the estimate of T(j h w), 1 until measured
        self.measured = np.zeros(n, dtype=bool)  # T(j h w) measured at least once
        self._last: Optional[tuple] = None  # (E, theta) of the half period learned from last
        self._sum = np.zeros(n, dtype=complex)  # the running half period's error harmonics
        self._read = np.zeros(n, dtype=complex)  # and the reading's
        self._count, self._index, self._sq = 0, 0, 0.0
        self._period_sq, self._period_count = 0.0, 0  # the running period's squared errors
        self.norms: List[float] = []  # |theta| at the end of each period learned in (m)
        self.error_rms: List[float] = []  # the error's RMS over each period (m)

    def correction(self, t: float) -> float:
        """c(t) in m."""
        return float(np.real(self.theta @ np.exp(1j * self.h * self.w * t)))

    def observe(self, t: float, reference: float, reading: float) -> None:
        """One sample's reference and sensor reading at time t (samples uniform in time)."""
        index = int(math.floor(t / self.window + 1e-9))
        if index != self._index:  # the half period that ended: learn from it
            self._learn()
            if index // 2 != self._index // 2:  # and the period
                self._end_period()
            self._index = index
        error = reference - reading
        if not math.isfinite(error):
            return
        z = np.exp(-1j * self.h * self.w * t)
        self._sum += error * z
        self._read += reading * z
        self._sq += error * error
        self._count += 1

    def _end_period(self) -> None:
        if self._period_count:
            self.error_rms.append(math.sqrt(self._period_sq / self._period_count))
            if self._last is not None:  # learned from in this period or before
                self.norms.append(float(np.linalg.norm(self.theta)))
        self._period_sq, self._period_count = 0.0, 0

    def _learn(self) -> None:
        if self._count:
            self._period_sq += self._sq
            self._period_count += self._count
            if self._index >= SKIP_WINDOWS:
                # the half period's error harmonics, of the tip: the reading lags the tip by sensor_lag, Y = Y_tip
                # e^(-j h w lag), so the tip's error is E - (e^(j h w lag) - 1) Y ~ E - j h w lag Y (C9)
                E_read = 2.0 * self._sum / self._count  # the reading's error
                E = E_read - 1j * self.h * (self.w * self.sensor_lag) * (2.0 * self._read / self._count)
                power = float(np.sum(np.abs(E) ** 2))
                # a harmonic within what noise of the half period's RMS gives is not learned: the layer learns the
                # loop's repeating error, not the sensor's noise (the RMS of the tip's error: the reading's, with
                # the power of its harmonics replaced by the tip's)
                ms = self._sq / self._count
                rms = math.sqrt(max(ms + (power - float(np.sum(np.abs(E_read) ** 2))) / 2.0, 0.0))
                scale = SIGNIFICANCE * math.sqrt(2.0 / self._count)
                self._measure_response(E, scale * math.sqrt(max(rms * rms - power / 2.0, (RESIDUAL_FLOOR * rms) ** 2)))
                self.theta = self.theta + self.gain * np.where(np.abs(E) > scale * rms, E / self.response, 0.0)
        self._sum[:] = 0.0
        self._read[:] = 0.0
        self._count, self._sq = 0, 0.0

    def _measure_response(self, E: np.ndarray, noise: float) -> None:
        """The secant estimate of T(j h w) from the last two half periods, where the correction's change stands out."""
        if self._last is not None:
            dE, dc = E - self._last[0], self.theta - self._last[1]
            moved = np.abs(dc) > SIGNIFICANCE * noise  # well out of the noise: a quotient of noise is no estimate
            T = -dE / np.where(moved, dc, 1.0)
            take = moved & (np.abs(T) > RESPONSE_RANGE[0]) & (np.abs(T) < RESPONSE_RANGE[1])
            # the first estimate replaces the guess 1; later ones are averaged (C16)
            self.response = np.where(take, np.where(self.measured, 0.5 * (self.response + T), T), self.response)
            self.measured |= take
        self._last = (E, self.theta)

    def follow(self, periods: int, learned: int, error_rms: float, norm: float) -> None:
        """Record what the C layer (ipmcctl_step_learning, the same steps) has learned, as observe would."""
        if periods > len(self.error_rms):
            self.error_rms.append(error_rms)
        if learned > len(self.norms):
            self.norms.append(norm)

    def summary(self, amplitudes: Optional[List[float]] = None, response: Optional[np.ndarray] = None) -> dict:
        """What it learned: the correction's norm after each period, its harmonics (m) and the loop's response it
        measured (amplitudes, response: the C layer's, when it learned)."""
        T = self.response if response is None else response
        return {"learning": {"frequency_Hz": self.w / (2 * math.pi), "harmonics": [int(h) for h in self.h],
                             "gain": self.gain, "sensor_lag_s": self.sensor_lag,
                             "norm_per_period_m": list(self.norms),
                             "error_rms_per_period_m": list(self.error_rms),
                             "amplitudes_m": (amplitudes if amplitudes is not None
                                              else [float(abs(v)) for v in self.theta]),
                             "loop_response_gain": [float(abs(v)) for v in T],
                             "loop_response_phase_rad": [float(np.angle(v)) for v in T]}}


def for_reference(frequency: Optional[float], sensor_lag: float = 0.0) -> Optional[HarmonicLearning]:
    """A layer for a reference of this frequency whose reading lags the tip by sensor_lag s, or None (no period)."""
    return HarmonicLearning(frequency, sensor_lag=sensor_lag) if frequency else None
