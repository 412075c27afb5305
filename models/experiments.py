"""The thesis's bench experiments (section 5.5): the open-loop driver settings and the closed-loop bench.

Open loop (the SSPs OpenLoopBench*.ssp): the driver's waveform of each experiment.  Closed loop (`ipmc
control` and the SSPs ClosedLoop_*.ssp): the instruments of the nominal bench, the shunt, and each
scenario's reference, so that the Python master and every SSP host run the same loop.
"""
from __future__ import annotations

from typing import Dict

from .laser_sensor import SensorParams, reading_lag
from .parameters import IPMCParams

STEP_SIZE = 1e-3

# Thesis experiments (section 5.5): the 171.4 mV step (Fig. 25) and the 150 mV, 0.6 Hz sine (Figs. 26-27).
EXPERIMENTS: Dict[str, Dict] = {
    "step": {"stop_time": 40.0, "parameters": {"driver.mode": ("Integer", 1), "driver.amplitude": ("Real", 0.1714),
                                               "driver.start_time": ("Real", 0.0)}},
    "sine": {"stop_time": 20.0, "parameters": {"driver.mode": ("Integer", 2), "driver.amplitude": ("Real", 0.150),
                                               "driver.frequency": ("Real", 0.6),
                                               "driver.start_time": ("Real", 0.0)}},
}

# The deflection control tests of section 5.5: a 4.5 mm step (Fig. 25), a 3 mm, 0.6 Hz sine (Figs. 26-27)
STEP_HEIGHT = 4.5e-3  # m
SINE_AMPLITUDE = 3e-3  # m
SINE_FREQUENCY = 0.6  # Hz
R_SHUNT = 10.0  # Ohm, the current-measuring resistor of thesis 5.3
IDEAL_DAC_BITS = 32  # the driver's finest DAC: 4.7 nV steps over +-10 V

# start values of the nominal closed-loop bench: ideal instruments (no lag, no quantisation), the shunt in series
NOMINAL_BENCH: Dict[str, Dict[str, float]] = {
    "driver": {"mode": 0, "V_sat": IPMCParams().V_max, "bits": IDEAL_DAC_BITS},
    "ipmc": {"R_series": R_SHUNT},
    "sensor": {"response_time": 0.0, "resolution": 0.0},
}

# With a Jacobi master (fmpy.ssp, libcosim, Ecos, OMSimulator, `ipmc control --coupling jacobi`) each connection
# of the closed loop delays its signal by one communication step: the sensor's reading reaches the controller one
# step old, the shunt voltage (straight from the plant) fresh, and the command reaches the plant two steps after
# the sample (the controller's output, then the driver's).  The MPC predicts over them (docs/model.md B3).
JACOBI_DELAY_STEPS: Dict[str, int] = {"y": 1, "i": 0, "u": 2}


def jacobi_delays(step: float) -> Dict[str, float]:
    """The closed loop's delays (s) with a Jacobi master at communication step `step`."""
    return {k: n * step for k, n in JACOBI_DELAY_STEPS.items()}


def reading_delay(sensor: Dict[str, float], step: float, jacobi: bool) -> float:
    """The delay of a bench's sensor reading behind the tip (s): the sensor of these start values stepped at `step`,
    one step more with a Jacobi master (it steps the sensor on the tip of the step's start)."""
    s = SensorParams(**sensor)
    return reading_lag(s.response_time, step, s.response_model) + (jacobi_delays(step)["y"] if jacobi else 0.0)


# the closed-loop scenarios: length and reference (kind, amplitude, frequency)
CLOSED_LOOP: Dict[str, Dict] = {
    "step": {"stop_time": 5.0, "reference": ("step", STEP_HEIGHT, 0.0)},
    "sine": {"stop_time": 20.0, "reference": ("sine", SINE_AMPLITUDE, SINE_FREQUENCY)},
}
