"""The learning layer for periodic references (controller/control/learning.py, docs/model.md C5)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ipmc_fmu.controller.control.learning import HarmonicLearning
from ipmc_fmu.controller.experiments.closed_loop import RunSettings, run


def test_it_learns_what_a_loop_of_known_gain_and_delay_leaves():
    """A loop whose output is 0.8 times the reference it is given, 50 ms late: the error of a sine and its third
    harmonic falls by (1 - 0.5 * 0.8 e^(-j h w 0.05)) per period, to below 1 % of the first in 12 periods."""
    f, Ts = 0.6, 0.01
    layer = HarmonicLearning(f)
    ref = lambda t: 3e-3 * math.sin(2 * math.pi * f * t) + 0.5e-3 * math.sin(6 * math.pi * f * t)  # noqa: E731
    t = np.arange(0, 14 / f, Ts)
    y_of = lambda tt: 0.8 * (ref(tt - 0.05) + layer.correction(tt - 0.05))  # noqa: E731
    for tk in t:
        layer.observe(tk, ref(tk) - y_of(tk))
    first, last = layer.error_rms[1], layer.error_rms[-1]
    assert last < 0.01 * first, layer.error_rms
    # independent: the fundamental's contraction per period, |1 - 0.5 * 0.8 e^{-j w 0.05}|
    rho = abs(1 - 0.5 * 0.8 * np.exp(-1j * 2 * math.pi * f * 0.05))
    assert layer.error_rms[6] / layer.error_rms[5] == pytest.approx(rho, abs=0.05)
    assert len(layer.norms) == len(layer.error_rms) - 1 and layer.norms[-1] > 0


def test_noise_alone_is_not_learned():
    layer = HarmonicLearning(0.6)
    rng = np.random.default_rng(3)
    for tk in np.arange(0, 20 / 0.6, 0.01):
        layer.observe(tk, rng.normal(0, 5e-6))
    # a harmonic passes the 3-sigma floor by chance now and then (about 1 % of them): what it learns stays well
    # below the noise (5 um)
    assert max(layer.norms) < 2e-6 and len(set(layer.norms)) <= 4, layer.norms


def test_a_reference_with_no_period_leaves_it_idle(fmu_dir):
    off = run(fmu_dir, RunSettings(scenario="step", duration=1.0))
    on = run(fmu_dir, RunSettings(scenario="step", duration=1.0, learn=True))
    assert on.summary["learning"] is None
    assert np.array_equal(on.columns["V_cmd"], off.columns["V_cmd"], equal_nan=True)


@pytest.mark.slow
def test_a_wrong_prediction_model_is_corrected_on_the_sine(fmu_dir):
    """kanno (four real poles) predicting for the physics plant, --realistic: over the last five periods of 20 s
    the layer takes the error down more than five times, and the summary shows it converge."""
    def last5(r):
        t, c = r.columns["time"], r.columns
        m = t >= t[-1] - 5 / 0.6
        return float(np.sqrt(np.mean((c["y_tip"][m] - c["y_ref"][m]) ** 2)))

    off = run(fmu_dir, RunSettings(realistic=True, prediction_model="kanno"))
    on = run(fmu_dir, RunSettings(realistic=True, prediction_model="kanno", learn=True))
    assert last5(on) < last5(off) / 5, (last5(on), last5(off))
    L = on.summary["learning"]
    assert L["frequency_Hz"] == 0.6 and len(L["norm_per_period_m"]) >= 10
    assert L["error_rms_per_period_m"][-1] < 0.3 * L["error_rms_per_period_m"][2]
