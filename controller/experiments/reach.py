"""What the strip can follow, and saying when a run asks for more (the command saturated, the reference beyond it).

`reach` is the settled tip at V_max (a step beyond it cannot be held); `follow_amplitude` the tip's settled
amplitude when a sine of V_max at the reference's frequency drives the strip (a sine reference beyond it cannot be
tracked, whatever the controller).  `SaturationWatch` counts the samples whose command sits at +-V_max during a run
and warns once when more than SATURATION_LIMIT of them have so far.
"""
from __future__ import annotations

import math
from typing import Callable, Optional

import numpy as np

from ipmc_fmu.models.parameters import IPMCParams

SATURATION_LIMIT = 0.05  # of the samples: a run whose command is at +-V_max more often is warned
SATURATED = 0.99  # of V_max: a command this close to the limit counts as saturated
WATCH_AFTER = 1.0  # s of the run before the watch judges (the start-up transient may saturate briefly)


def reach(nominal: IPMCParams) -> float:
    """The largest settled tip deflection of the nominal strip at V_max (m): beyond it a reference is out of reach."""
    from ipmc_fmu.models.stepper import PlantStepper

    return abs(PlantStepper(nominal).advance(nominal.V_max, 1e4).y_tip)  # bounded time for any step


def follow_amplitude(nominal: IPMCParams, frequency: float) -> float:
    """The settled tip amplitude (m) under V_max sin(2 pi f t): the largest sine of frequency f the strip follows.

    The strip (with its series resistance) is stepped with the sine held over 40 steps per period, long enough for
    the migration laws and the charge to settle (30 s, at least 20 periods); the amplitude is the fundamental's
    over the last 5 periods.
    """
    from ipmc_fmu.models.stepper import PlantStepper

    per_period = 40
    dt = 1.0 / (per_period * frequency)
    n = per_period * max(20, int(math.ceil(30.0 * frequency)))
    stepper = PlantStepper(nominal)
    phase = 2 * math.pi * (np.arange(n) + 0.5) / per_period  # the sine at each hold's middle
    y = np.array([stepper.advance(nominal.V_max * math.sin(ph), dt).y_tip for ph in phase])
    last = slice(n - 5 * per_period, n)
    ends = 2 * math.pi * (np.arange(n) + 1.0)[last] / per_period
    a, b = (2.0 * float(np.mean(y[last] * f(ends))) for f in (np.sin, np.cos))
    return math.hypot(a, b)


class SaturationWatch:
    """A controller's stand-in that counts its saturated commands and warns once (warn(text)) when too many."""

    def __init__(self, controller, V_max: float, warn: Optional[Callable[[str], None]], advice: Callable[[], str]):
        self.controller, self.V_max, self.warn, self.advice = controller, V_max, warn, advice
        self.samples, self.saturated, self.warned = 0, 0, False

    def __getattr__(self, name: str):  # sample_time, last_solve_ms, summary(): the controller's own
        return getattr(self.controller, name)

    def __call__(self, t: float, meas):
        u = self.controller(t, meas)
        self.samples += 1
        self.saturated += abs(u) >= SATURATED * self.V_max
        if (self.warn is not None and not self.warned and t >= WATCH_AFTER
                and self.saturated > SATURATION_LIMIT * self.samples):
            self.warned = True
            self.warn(f"at t = {t:.3g} s the command has been at +-{self.V_max:g} V in "
                      f"{100 * self.saturated / self.samples:.0f} % of the samples so far (more than "
                      f"{100 * SATURATION_LIMIT:.0f} %): {self.advice()}")
        return u
