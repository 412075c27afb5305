"""A learning layer for periodic references (`ipmc control --learn on`, docs/model.md C5): repetitive control
around the MPC, in the reference's harmonics.

Whatever the MPC's prediction model gets wrong about the strip (another strip, another model structure), on a
periodic reference the error it leaves repeats with the reference's period.  The layer adds a correction c(t) to
the reference the MPC is given, r'(t) = r(t) + c(t), and learns c once per period from the error e = r - y_meas
of the period that ended: c is a sum of the first HARMONICS harmonics of the reference's frequency, and each
period adds GAIN times the error's own harmonics, c <- c + GAIN e_H.  If the closed loop maps r' to y by T, the
error's harmonic h shrinks by |1 - GAIN T(j h w)| per period: for the MPC's loop T is near 1 at the reference's
low harmonics (it tracks its own model's prediction with preview), so the error falls by about half a period.
That holds while T's phase at the harmonic stays within 90 degrees; beyond it (a prediction model that does not
know the strip's bending mode, near it) the same step makes the error grow.  So the layer measures T at each
harmonic from its own steps (docs/model.md C8): the change of the correction between two periods and the change
of the error it caused give T(j h w) ~ -(E_k - E_k-1) / (c_k - c_k-1), taken when the change of the correction
stands out of the noise, and each step is GAIN E / T-estimate.  A harmonic's first estimate replaces the guess
T = 1 it starts from (C16: averaged with it, a loop past 90 degrees at that harmonic kept a phase near zero for
periods, and the step grew the error there); later estimates are averaged.  Harmonics above HARMONICS are not
learned (the truncation is the layer's low-pass filter). What the layer zeroes is the tip's error, not the
reading's: given the reading's delay behind the tip (the sensor's lag), it takes that delay out of each harmonic.
The MPC's constraints hold: the correction only moves the reference it tracks. Non-periodic references leave the
layer idle.
"""
from __future__ import annotations

import math
from typing import List, Optional

import numpy as np

HARMONICS = 13  # harmonics of the reference's frequency that are learned
GAIN = 0.5  # of the period's error added to the correction each period
SKIP_PERIODS = 1  # the start-up transient's periods, not learned from
SIGNIFICANCE = 3.0  # a harmonic is learned when it exceeds this many of its noise standard errors
RESIDUAL_FLOOR = 0.1  # of the period's RMS: the least the noise is taken to be once the harmonics are removed
RESPONSE_RANGE = (0.2, 20.0)  # a measured |T(j h w)| outside it is taken for noise, not the loop


class HarmonicLearning:
    """The correction c(t) to a periodic reference of `frequency` and how it learns it, period by period."""

    def __init__(self, frequency: float, harmonics: int = HARMONICS, gain: float = GAIN,
                 sensor_lag: float = 0.0) -> None:
        if not (math.isfinite(frequency) and frequency > 0):
            raise ValueError(f"the learning layer needs a periodic reference: frequency = {frequency!r} Hz")
        if not (math.isfinite(sensor_lag) and 0.0 <= sensor_lag <= 0.25 / frequency):
            raise ValueError(f"the learning layer's sensor lag = {sensor_lag!r} s must be finite, >= 0 and at most a "
                             f"quarter of the period ({0.25 / frequency:g} s)")
        self.frequency, self.w, self.period, self.gain = frequency, 2 * math.pi * frequency, 1.0 / frequency, gain
        self.sensor_lag = float(sensor_lag)  # the reading's delay behind the tip (s): the layer learns the tip's error
        self.h = np.arange(1, harmonics + 1)
        self.theta = np.zeros(len(self.h), dtype=complex)  # c(t) = Re sum theta_h e^{j h w t}
        self.response = np.ones(len(self.h), dtype=complex)  # the estimate of T(j h w), 1 until measured
        self.measured = np.zeros(len(self.h), dtype=bool)  # T(j h w) measured at least once
        self._last: Optional[tuple] = None  # (E, theta) of the period learned from last
        self._sum = np.zeros(len(self.h), dtype=complex)  # the running period's error harmonics
        self._read = np.zeros(len(self.h), dtype=complex)  # and the reading's
        self._count, self._index = 0, 0
        self.norms: List[float] = []  # |theta| at the end of each period learned from (m)
        self.error_rms: List[float] = []  # the error's RMS over each period (m)
        self._sq = 0.0

    def correction(self, t: float) -> float:
        """c(t) in m."""
        return float(np.real(self.theta @ np.exp(1j * self.h * self.w * t)))

    def observe(self, t: float, reference: float, reading: float) -> None:
        """One sample's reference and sensor reading at time t (samples uniform in time)."""
        index = int(math.floor(t / self.period + 1e-9))
        if index != self._index:  # the period that ended: learn from it
            self._learn()
            self._index = index
        error = reference - reading
        if not math.isfinite(error):
            return
        z = np.exp(-1j * self.h * self.w * t)
        self._sum += error * z
        self._read += reading * z
        self._sq += error * error
        self._count += 1

    def _learn(self) -> None:
        if self._count:
            self.error_rms.append(math.sqrt(self._sq / self._count))
            if self._index >= SKIP_PERIODS:
                # the period's error harmonics, of the tip: the reading lags the tip by sensor_lag, Y = Y_tip
                # e^(-j h w lag), so the tip's error is E - (e^(j h w lag) - 1) Y ~ E - j h w lag Y (C9)
                E_read = 2.0 * self._sum / self._count  # the reading's error
                E = E_read - 1j * self.h * (self.w * self.sensor_lag) * (2.0 * self._read / self._count)
                power = float(np.sum(np.abs(E) ** 2))
                # a harmonic within what noise of the period's RMS gives is not learned: the layer learns the
                # loop's repeating error, not the sensor's noise (the RMS of the tip's error: the reading's, with
                # the power of its harmonics replaced by the tip's)
                last = self.error_rms[-1]
                rms = math.sqrt(max(last * last + (power - float(np.sum(np.abs(E_read) ** 2))) / 2.0, 0.0))
                scale = SIGNIFICANCE * math.sqrt(2.0 / self._count)
                self._measure_response(E, scale * math.sqrt(max(rms * rms - power / 2.0, (RESIDUAL_FLOOR * rms) ** 2)))
                self.theta = self.theta + self.gain * np.where(np.abs(E) > scale * rms, E / self.response, 0.0)
                self.norms.append(float(np.linalg.norm(self.theta)))
        self._sum[:] = 0.0
        self._read[:] = 0.0
        self._count, self._sq = 0, 0.0

    def _measure_response(self, E: np.ndarray, noise: float) -> None:
        """The secant estimate of T(j h w) from the last two periods, where the correction's change stands out."""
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
        """What it learned: the correction's norm after each period learned from, its harmonics (m) and the loop's
        response it measured (amplitudes, response: the C layer's, when it learned)."""
        T = self.response if response is None else response
        return {"learning": {"frequency_Hz": self.w / (2 * math.pi), "harmonics": int(len(self.h)),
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
