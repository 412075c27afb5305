"""Voltage source of the bench: NI PCI-6014 analog output / function generator (thesis 5.4-5.5).

The DAC updates at `update_rate` (zero-order hold between updates); each update takes
the command (the input V_cmd, or the built-in waveform), saturates it to
[-V_sat, V_sat] and quantises it to `bits` over [-dac_range, dac_range].  The analog
output follows the held value at most at `slew_rate`.
Defaults (NI PCI-6014 data sheet): 16-bit, +-10 V output range, 10 kS/s update
rate per channel; slew rate 5 V/us (E-series analog output, typical).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict

from .backend import nearest, ops
from .parameters import IntegerSpec, ParamSpec, check_integer, check_parameter

EXTERNAL, STEP, SINE, SQUARE = 0, 1, 2, 3
WAVEFORMS = {"external": EXTERNAL, "step": STEP, "sine": SINE, "square": SQUARE}

DRIVER_PARAMETERS: Dict[str, ParamSpec] = {
    "V_sat": ParamSpec("V", 0.0, True, 1e3, "output saturation: |V| <= V_sat"),
    # lower bounds of a real DAC: a full scale of 1 uV, an update every 1000 s, 1 nV/s; below them the LSB
    # (2 dac_range / 2^bits), the update period or the full-scale slew time is no longer a finite number
    "dac_range": ParamSpec("V", 1e-6, False, 1e3, "DAC full scale: codes span [-dac_range, dac_range]"),
    "update_rate": ParamSpec("Hz", 1e-3, False, 1e9, "DAC update rate (zero-order hold between updates)"),
    "slew_rate": ParamSpec("V/s", 1e-9, False, 1e12, "largest rate of change of the output"),
    "amplitude": ParamSpec("V", -1e3, False, 1e3, "waveform amplitude (step height)"),
    "frequency": ParamSpec("Hz", 0.0, False, 1e6, "waveform frequency (sine, square)"),
    "offset": ParamSpec("V", -1e3, False, 1e3, "waveform offset"),
    "start_time": ParamSpec("s", 0.0, False, 1e9, "waveform start time (0 V before)"),
}

DRIVER_INTEGERS: Dict[str, IntegerSpec] = {
    "bits": IntegerSpec(1, 32, "DAC resolution in bits"),
    "mode": IntegerSpec(EXTERNAL, SQUARE, "0 = external V_cmd, 1 = step, 2 = sine, 3 = square"),
}


@dataclass(frozen=True)
class DriverParams:
    """Parameters of the voltage driver (SI units)."""

    V_sat: float = 10.0
    bits: int = 16
    dac_range: float = 10.0
    update_rate: float = 10e3
    slew_rate: float = 5e6
    mode: int = EXTERNAL
    amplitude: float = 0.0
    frequency: float = 0.0
    offset: float = 0.0
    start_time: float = 0.0

    def validated(self) -> "DriverParams":
        """Return self after checking every parameter."""
        for name, spec in DRIVER_PARAMETERS.items():
            check_parameter(name, getattr(self, name), spec)
        for name, ispec in DRIVER_INTEGERS.items():
            check_integer(name, getattr(self, name), ispec)
        return self


DRIVER_IO = {
    "V_cmd": ("V", "commanded voltage (input; ignored in waveform modes)"),
    "V": ("V", "voltage applied to the strip"),
}


# The formulas of the driver, written once for floats and casadi symbols (VoltageDriver_native.fmu's C is generated
# from them, fmu_src/build/instruments_native.py): the waveform, one DAC update's code, the slew between updates.

def waveform_value(mode, amplitude, frequency, offset, start_time, t, V_cmd):
    """The command at time t: the input (external mode) or the built-in waveform (step, sine, square)."""
    o = ops(mode, amplitude, frequency, offset, start_time, t, V_cmd)
    s = o.sin(2.0 * math.pi * frequency * (t - start_time))
    wave = o.where(mode == STEP, offset + amplitude,
                   o.where(mode == SINE, offset + amplitude * s, offset + o.where(s >= 0.0, amplitude, -amplitude)))
    return o.where(mode == EXTERNAL, V_cmd, o.where(t < start_time, 0.0, wave))


def latch(cmd, limit, lsb):
    """The DAC's output for a command: saturated to +-limit, on the nearest code that lies inside it."""
    o = ops(cmd, limit, lsb)
    code = nearest(o, o.clip(cmd, -limit, limit) / lsb)
    return o.where(o.fabs(code * lsb) > limit, code - o.sign(code), code) * lsb


def slew(V, held, rate, span):
    """The analog output after `span` seconds following the latched value at most at `rate`."""
    o = ops(V, held, rate, span)
    limit = rate * span
    return V + o.clip(held - V, -limit, limit)


def waveform(p: DriverParams, t: float, V_cmd: float) -> float:
    """The command at time t of a driver with parameters p."""
    return waveform_value(float(p.mode), p.amplitude, p.frequency, p.offset, p.start_time, t, V_cmd)


MAX_UPDATES = 20_000  # DAC updates stepped through per communication step at most (bounded time)
TIME_TOL = 1e-12  # relative: an update this close to a step's end belongs to the next step


class VoltageDriver:
    """Stateful DAC: command in, analog voltage out."""

    def __init__(self, p: DriverParams) -> None:
        self.p = p.validated()
        self.lsb = 2.0 * p.dac_range / (2 ** int(p.bits))
        # per-instance constants of the step (the step runs every communication step of every bench)
        self._limit = min(p.V_sat, p.dac_range)
        self._period = 1.0 / p.update_rate
        # updates the output needs to follow a latched value: the full-range slew time, plus two
        self._settle = int(math.ceil(2.0 * self._limit / p.slew_rate / self._period)) + 2
        self._external = p.mode == EXTERNAL
        self._slew_rate = p.slew_rate
        self.reset()

    def reset(self) -> None:
        """Output 0 V, no update done yet."""
        self.t = 0.0
        self.held = 0.0  # value latched at the last update
        self.V = 0.0  # analog output
        self.n_updates = 0

    def _latch(self, cmd: float) -> float:
        return latch(cmd, self._limit, self.lsb)

    def _slew(self, span: float) -> None:
        self.V = slew(self.V, self.held, self._slew_rate, span)

    def step(self, V_cmd: float, dt: float) -> float:
        """Advance by dt with V_cmd held; return the output voltage at the end."""
        if not (math.isfinite(V_cmd) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"driver input V_cmd = {V_cmd!r} V over dt = {dt!r} s: both must be finite, dt > 0")
        t_end = self.t + dt
        period = self._period
        eps = TIME_TOL * max(1.0, t_end)
        external = self._external
        self._skip_to_last_updates(t_end, period, eps)
        while True:  # every DAC update in [t, t_end), on the grid n / update_rate
            t_next = self.n_updates * period
            if t_next >= t_end - eps:  # an update at t_end belongs to the next step
                break
            self._slew(max(t_next - self.t, 0.0))
            self.t = max(self.t, t_next)
            self.held = self._latch(V_cmd if external else waveform(self.p, t_next, V_cmd))
            self.n_updates += 1
            if external:  # the command is held over the step: later updates latch the same code
                self.n_updates = max(self.n_updates, int(math.ceil((t_end - eps) / period)))
                break
        self._slew(t_end - self.t)
        self.t = t_end
        return self.V

    def _skip_to_last_updates(self, t_end: float, period: float, eps: float) -> None:
        """Bounded time for any step: past MAX_UPDATES updates, only the last ones are stepped through.

        The output follows each latched value within `settle` updates (the full-range slew time; one
        update with the default 5 V/us); the updates before those leave no trace in the result.
        """
        last = int(math.ceil((t_end - eps) / period)) - 1  # index of the last update in this step
        settle = self._settle
        if last - self.n_updates <= max(MAX_UPDATES, settle):
            return
        first = last - min(settle, MAX_UPDATES) + 1
        self.t = max(self.t, (first - 1) * period)
        self.held = self.held if self._external else self._latch(waveform(self.p, (first - 1) * period, 0.0))
        self.V = self.held
        self.n_updates = first

    def get_state(self) -> dict:
        """JSON-serialisable state."""
        return {"t": self.t, "held": self.held, "V": self.V, "n": self.n_updates}

    def set_state(self, s: dict) -> None:
        """Restore a state from get_state()."""
        self.t, self.held, self.V, self.n_updates = float(s["t"]), float(s["held"]), float(s["V"]), int(s["n"])
