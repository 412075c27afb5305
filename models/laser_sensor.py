"""OMRON Z4M-W40 laser displacement sensor of the bench (thesis section 5.2).

Published data (thesis 5.2 and the OMRON Z4M catalogue): measuring range 40 +- 10 mm
(here: deflection +-10 mm about the nominal distance), analog output -4..+4 V over
that range (0.4 V/mm), resolution 10 um at the 2 ms response-time setting.

Response: the catalogue's "response time" is the time the output needs to follow a
step.  Two models are offered: a first-order lag whose output reaches 90 % of a
step after `response_time` (default, tau = T / ln 10: the sensor averages
internally, so its output moves smoothly), or a pure dead time of `response_time`
(the "observable delay" of thesis section 5.5).  Noise (optional, Gaussian, seeded)
is added after the response, then the reading is saturated to the range and
quantised to the resolution.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Dict, Tuple

import numpy as np

from .backend import nearest, ops
from .parameters import IntegerSpec, ParamSpec, check_integer, check_parameter

LAG, DEAD_TIME = 1, 2

SENSOR_PARAMETERS: Dict[str, ParamSpec] = {
    "range": ParamSpec("m", 0.0, True, 1.0, "half measuring range: readings saturate at +-range (Z4M-W40: 10 mm)"),
    "resolution": ParamSpec("m", 0.0, False, 1e-3, "quantisation step of the reading (10 um at 2 ms response)"),
    "response_time": ParamSpec("s", 0.0, False, 1.0, "response time (2 ms setting)"),
    "v_full": ParamSpec("V", 0.0, True, 100.0, "analog output at +range (Z4M: 4 V)"),
    "noise_sigma": ParamSpec("m", 0.0, False, 1e-2, "standard deviation of Gaussian measurement noise"),
}

SENSOR_INTEGERS: Dict[str, IntegerSpec] = {
    "response_model": IntegerSpec(LAG, DEAD_TIME,
                                  "1 = first-order lag (90 % of a step after response_time), 2 = dead time"),
    "seed": IntegerSpec(0, 2**31 - 1, "seed of the noise generator (same seed, same noise)"),
}


SENSOR_IO = {
    "y": ("m", "true deflection at the measuring spot (input)"),
    "y_meas": ("m", "measured deflection: response, noise, saturation, quantisation"),
    "v_out": ("V", "analog output voltage, -v_full..+v_full over -range..+range"),
}
LN10 = math.log(10.0)
TIME_TOL = 1e-12  # s: an input this close to the dead time's horizon is seen
EXACT_STEPS = 2.0**52  # a reading of more resolution steps than this is not quantised (float spacing)


# The formulas of the sensor, written once for floats and casadi symbols (LaserSensor_native.fmu's C is generated
# from them, fmu_src/build/instruments_native.py): the lag over one step and the reading of the internal state.

def lag(z, y, dt, response_time):
    """The first-order lag after dt with y held (exact; 90 % of a step after response_time; none at 0)."""
    o = ops(z, y, dt, response_time)
    # a response time so short that tau underflows to 0 (5e-324 s) is a lag of none: exp(-dt / tau) = 0
    tau = o.fmax(o.where(response_time > 0.0, response_time, 1.0) / LN10, 5e-324)
    return o.where(response_time > 0.0, y + (z - y) * o.exp(-dt / tau), y)


def read(z, noise, range_, resolution, v_full):
    """(y_meas, v_out, in_range) of the internal state z plus noise: saturated to +-range, quantised."""
    o = ops(z, noise, range_, resolution, v_full)
    clipped = o.clip(z + noise, -range_, range_)
    steps = clipped / o.where(resolution > 0.0, resolution, 1.0)
    # a resolution below the float spacing of the reading (e.g. 5e-324 m) does not quantise
    y_meas = o.where(resolution > 0.0, o.where(o.fabs(steps) < EXACT_STEPS, nearest(o, steps) * resolution, clipped),
                     clipped)
    return y_meas, y_meas * v_full / range_, o.where(o.fabs(z) <= range_, 1.0, 0.0)


def reading_lag(response_time: float, step: float, response_model: int = LAG) -> float:
    """The reading's delay behind a slow input (s) when stepped at `step` with the input held at the step's end."""
    if response_model != LAG:
        return float(response_time)
    if not response_time > 0.0:
        return 0.0
    # z_k+1 = (1 - a) y_k+1 + a z_k (lag over one step): (1 - a) / (1 - a z^-1), whose delay at low
    # frequencies is a / (1 - a) steps; it tends to tau = response_time / ln 10 as the step shrinks
    a = math.exp(-step * LN10 / response_time)
    return step * a / (1.0 - a)


@dataclass(frozen=True)
class SensorParams:
    """Parameters of the laser sensor (SI units)."""

    range: float = 10e-3
    resolution: float = 10e-6
    response_time: float = 2e-3
    v_full: float = 4.0
    noise_sigma: float = 0.0
    response_model: int = LAG
    seed: int = 0

    def validated(self) -> "SensorParams":
        """Return self after checking every parameter."""
        for name, spec in SENSOR_PARAMETERS.items():
            check_parameter(name, getattr(self, name), spec)
        for name, ispec in SENSOR_INTEGERS.items():
            check_integer(name, getattr(self, name), ispec)
        return self


class LaserSensor:
    """Stateful sensor: feed the true deflection per step, read the measurement."""

    def __init__(self, p: SensorParams) -> None:
        self.p = p.validated()
        self.reset()

    def reset(self) -> None:
        """Back to power-on: output 0, noise generator reseeded."""
        self.t = 0.0
        self.z = 0.0  # lag state, or the delayed input
        self.history: deque = deque()  # (time the value started, value) for the dead time
        self.rng = np.random.Generator(np.random.PCG64(int(self.p.seed)))
        self.noise = 0.0

    def step(self, y: float, dt: float) -> Tuple[float, float, bool]:
        """Advance by dt with the true deflection y held; return (y_meas, v_out, in_range)."""
        if not (math.isfinite(y) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"sensor input y = {y!r} m over dt = {dt!r} s: both must be finite, dt > 0")
        p = self.p
        if p.response_model == LAG:
            self.z = lag(self.z, y, dt, p.response_time)
        else:
            self.history.append((self.t, y))
            t_seen = self.t + dt - p.response_time
            while len(self.history) > 1 and self.history[1][0] <= t_seen + TIME_TOL:
                self.history.popleft()
            self.z = self.history[0][1] if self.history[0][0] <= t_seen + TIME_TOL else 0.0
        self.t += dt
        self.noise = float(self.rng.normal(0.0, p.noise_sigma)) if p.noise_sigma > 0 else 0.0
        return self.reading()

    def reading(self) -> Tuple[float, float, bool]:
        """(y_meas, v_out, in_range) for the current internal state."""
        p = self.p
        y_meas, v_out, in_range = read(self.z, self.noise, p.range, p.resolution, p.v_full)
        return y_meas, v_out, bool(in_range)

    def checkpoint(self) -> tuple:
        """The state as it is, for rewind: only what a step changes (the noise generator's state when it draws)."""
        return (self.t, self.z, self.noise, tuple(self.history) if self.history else None,
                self.rng.bit_generator.state if self.p.noise_sigma > 0 else None)

    def rewind(self, mark: tuple) -> None:
        """Back to the state of a checkpoint, exactly."""
        self.t, self.z, self.noise, history, rng = mark
        self.history = deque(history or ())
        if rng is not None:
            self.rng.bit_generator.state = rng

    def get_state(self) -> Dict[str, Any]:
        """Everything needed to continue bit-exactly (JSON-serialisable)."""
        return {"t": self.t, "z": self.z, "noise": self.noise, "history": [list(h) for h in self.history],
                "rng": self.rng.bit_generator.state}

    def set_state(self, s: Dict[str, Any]) -> None:
        """Restore a state from get_state()."""
        self.t, self.z, self.noise = float(s["t"]), float(s["z"]), float(s["noise"])
        self.history = deque((float(a), float(b)) for a, b in s["history"])
        self.rng.bit_generator.state = s["rng"]
