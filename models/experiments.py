"""The thesis's open-loop bench experiments (section 5.5), as driver settings: the SSP's parameter sets."""
from __future__ import annotations

from typing import Dict

STEP_SIZE = 1e-3

# Thesis experiments (section 5.5): the 171.4 mV step (Fig. 25) and the 150 mV, 0.6 Hz sine (Figs. 26-27).
EXPERIMENTS: Dict[str, Dict] = {
    "step": {"stop_time": 40.0, "parameters": {"driver.mode": ("Integer", 1), "driver.amplitude": ("Real", 0.1714),
                                               "driver.start_time": ("Real", 0.0)}},
    "sine": {"stop_time": 20.0, "parameters": {"driver.mode": ("Integer", 2), "driver.amplitude": ("Real", 0.150),
                                               "driver.frequency": ("Real", 0.6),
                                               "driver.start_time": ("Real", 0.0)}},
}
