"""The learning layer for periodic references (controller/control/learning.py, docs/model.md C5)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ipmc_fmu.controller.compiled import cache
from ipmc_fmu.controller.control.learning import HarmonicLearning
from ipmc_fmu.controller.control.mpc import R_DU_LITERATURE
from ipmc_fmu.controller.experiments.closed_loop import RunSettings, run


def _learn_a_loop(gain: float, delay: float, periods: int, f: float = 0.6, also=None, lag: float = 0.0,
                  sensor_lag: float = 0.0) -> HarmonicLearning:
    """The layer on a loop whose output is gain times the reference it is given, delay s late (no noise), read lag s
    later still (the layer told sensor_lag); also(t, r, reading, y): called with each sample's reference, reading
    and output."""
    layer, Ts = HarmonicLearning(f, sensor_lag=sensor_lag), 0.01
    ref = lambda t: 3e-3 * math.sin(2 * math.pi * f * t) + 0.5e-3 * math.sin(6 * math.pi * f * t)  # noqa: E731
    y_of = lambda tt: gain * (ref(tt - delay) + layer.correction(tt - delay))  # noqa: E731
    for tk in np.arange(0, periods / f, Ts):
        y = y_of(tk - lag)
        layer.observe(tk, ref(tk), y)
        if also is not None:
            also(tk, ref(tk), y, y_of(tk))
    return layer


def test_it_learns_what_a_loop_of_known_gain_and_delay_leaves():
    """A loop whose output is 0.8 times the reference it is given, 50 ms late: the layer measures that response,
    0.8 e^(-j h w 0.05), at the sine's harmonics 1 and 3, and then the error falls by 1 - 0.5 per half period,
    (1 - 0.5)^2 per period, to below 1 % of the first in 12 periods."""
    f = 0.6
    layer = _learn_a_loop(0.8, 0.05, 14, f)
    first, last = layer.error_rms[1], layer.error_rms[-1]
    assert last < 0.01 * first, layer.error_rms
    assert list(layer.h) == [1, 3, 5, 7, 9, 11, 13]  # the odd harmonics
    for k, h in enumerate((1, 3)):  # independent: the loop's response, from its gain and delay (to 0.05: a half
        # period's first 50 ms, 6 % of it, still answer the correction of the one before)
        assert layer.response[k] == pytest.approx(0.8 * np.exp(-1j * 2 * math.pi * h * f * 0.05), abs=0.05)
    assert layer.error_rms[-1] / layer.error_rms[-2] == pytest.approx(0.25, abs=0.05)
    assert len(layer.norms) == len(layer.error_rms) - 1 and layer.norms[-1] > 0  # the first period not learned


def test_it_learns_where_the_loops_phase_has_turned_past_90_degrees():
    """The same loop 0.3 s late: its phase at the third harmonic is 3.4 rad, where a step of the error itself
    (the layer without its measured response) makes the error grow; with it the error falls below 1 % in 14
    periods, by (1 - 0.5)^2 a period."""
    f = 0.6
    layer = _learn_a_loop(0.8, 0.3, 16, f)
    assert abs(np.angle(np.exp(-1j * 2 * math.pi * 3 * f * 0.3))) > math.pi / 2  # the premise
    assert layer.error_rms[-1] < 0.01 * layer.error_rms[1], layer.error_rms
    assert layer.error_rms[-1] / layer.error_rms[-2] == pytest.approx(0.25, abs=0.05)
    assert layer.response[1] == pytest.approx(0.8 * np.exp(-1j * 2 * math.pi * 3 * f * 0.3), abs=0.03)


def test_its_first_estimate_of_the_loop_is_taken_as_it_not_averaged_with_the_guess():
    """On the loop 0.3 s late, once the layer has measured the response at harmonics 1 and 3 (after four periods:
    at the third, the loop's phase past 90 degrees, the steps of the guess T = 1 first grow the error), the estimate
    is the loop's own (0.8 e^(-j h w 0.3), to 0.03), so the next period's error falls by (1 - GAIN)^2 = 0.25;
    averaged with the starting guess (C8's layer), that estimate kept a phase near zero at the third harmonic and
    the error grew for a period (1.38x, docs/model.md C16)."""
    f = 0.6
    layer = _learn_a_loop(0.8, 0.3, 4, f)
    assert list(layer.measured) == [True, True] + [False] * 5  # the reference has no 5th harmonic, nor above
    for k, h in enumerate((1, 3)):
        assert layer.response[k] == pytest.approx(0.8 * np.exp(-1j * 2 * math.pi * h * f * 0.3), abs=0.03)
    rms = _learn_a_loop(0.8, 0.3, 6, f).error_rms
    assert rms[4] / rms[3] == pytest.approx(0.25, abs=0.05), rms


def test_it_zeroes_the_tips_error_not_that_of_a_reading_which_lags_it():
    """The loop of the test above read 2 ms late (a sensor's lag): told the lag, the layer takes the tip's error at
    the fundamental below 1 um (0.6 um after 16 periods: the half periods' steps of the correction, 50 ms late in
    the loop, leave it; the layer learning whole periods left 0.3); not told, it zeroes the reading's error and
    leaves the tip 3 mm * w * 2 ms = 22.6 um off there (the reading's lag, to first order)."""
    f, lag = 0.6, 2e-3
    w = 2 * math.pi * f

    def tip_error_at_fundamental(sensor_lag: float) -> float:
        last = []  # the last period's (t, r - tip)
        _learn_a_loop(0.8, 0.05, 16, f, lag=lag, sensor_lag=sensor_lag,
                      also=lambda t, r, y, tip: last.append((t, r - tip)) if t >= 15 / f else None)
        t, e = np.array(last).T
        return float(abs(2 * np.mean(e * np.exp(-1j * w * t))))

    assert tip_error_at_fundamental(lag) < 1e-6
    assert tip_error_at_fundamental(0.0) == pytest.approx(3e-3 * w * lag, rel=0.03)


def test_a_sensor_lag_out_of_range_is_refused():
    for bad in (-1e-3, float("nan"), 0.5):  # 0.5 s: more than a quarter of the 0.6 Hz period
        with pytest.raises(ValueError, match="sensor lag"):
            HarmonicLearning(0.6, sensor_lag=bad)


def test_noise_alone_is_not_learned():
    layer = HarmonicLearning(0.6)
    rng = np.random.default_rng(3)
    for tk in np.arange(0, 20 / 0.6, 0.01):
        layer.observe(tk, 0.0, rng.normal(0, 5e-6))
    # a harmonic passes the 3-sigma floor by chance now and then (about 1 % of them; each a step of about
    # 0.5 * 3 * 5 um * sqrt(2 / 83) = 1.2 um over a half period's 83 samples): what it learns stays well below the
    # noise (5 um)
    assert max(layer.norms) < 3e-6 and len(set(layer.norms)) <= 5, layer.norms


def test_a_reference_with_no_period_leaves_it_idle(fmu_dir):
    off = run(fmu_dir, RunSettings(scenario="step", duration=1.0))
    on = run(fmu_dir, RunSettings(scenario="step", duration=1.0, learn=True))
    assert on.summary["learning"] is None
    assert np.array_equal(on.columns["V_cmd"], off.columns["V_cmd"], equal_nan=True)


@pytest.mark.slow
@pytest.mark.parametrize("model", ["kanno", "xiao", "asaka", "mallavarapu_leo"])
def test_a_wrong_prediction_model_is_corrected_on_the_sine(fmu_dir, model):
    """Each literature tip model (kanno's four real poles, xiao's first order, asaka's current-driven model,
    mallavarapu_leo's second order) predicting for the physics plant, --realistic: over the last five periods of
    20 s the layer takes the error down more than ten times (xiao's loop past 90 degrees at the 11th and 13th
    harmonics: the layer before it measured the loop left 384 of 399 um; mallavarapu_leo's 35.3 of 284 um, 8x,
    while a harmonic's first estimate was averaged with the guess 1, C16), and the summary shows it converge and
    what it measured."""
    def last5(r):
        t, c = r.columns["time"], r.columns
        m = t >= t[-1] - 5 / 0.6
        return float(np.sqrt(np.mean((c["y_tip"][m] - c["y_ref"][m]) ** 2)))

    off = run(fmu_dir, RunSettings(realistic=True, prediction_model=model))
    on = run(fmu_dir, RunSettings(realistic=True, prediction_model=model, learn=True))
    assert last5(on) < last5(off) / 10, (last5(on), last5(off))
    assert on.summary["mpc"]["r_du"] == R_DU_LITERATURE  # the weights for a model without the bending mode
    L = on.summary["learning"]
    assert L["frequency_Hz"] == 0.6 and len(L["norm_per_period_m"]) >= 10 and L["harmonics"] == [1, 3, 5, 7, 9, 11, 13]
    assert L["error_rms_per_period_m"][-1] < 0.2 * L["error_rms_per_period_m"][2]
    measured = [g != 1.0 for g in L["loop_response_gain"]]
    assert measured[0] and sum(measured) >= 4 and all(0.2 < g < 20 for g in L["loop_response_gain"])


@pytest.mark.skipif(cache.compiler() is None, reason="no C compiler: the C controller cannot be built here")
def test_the_c_layer_learns_what_the_python_layer_learns():
    """ipmcctl_step_learning (dist/ipmc_controller/, IPMC_MPC.fmu) against HarmonicLearning on one error sequence:
    a sine's error in its first and third harmonics with noise, over 12 periods: the same periods, error RMS,
    norms and harmonics to 1e-12 (the same steps; the floor's decisions alike)."""
    from ipmc_fmu.controller.control import c_controller
    from ipmc_fmu.controller.control.mpc import MPCConfig
    from ipmc_fmu.models import IPMCParams

    cfg = MPCConfig()
    ctl = c_controller.CController(c_controller.load(c_controller.generate_sources(IPMCParams(), cfg)), cfg)
    ctl.set_learning(0.6, 5, 0.5)
    layer, rng, w = HarmonicLearning(0.6, 5), np.random.default_rng(8), 2 * math.pi * 0.6
    for tk in np.arange(0, 12 / 0.6, cfg.Ts):
        r = 3e-3 * math.sin(w * tk)
        y = r - (2e-5 * math.sin(w * tk + 0.3) + 4e-6 * math.sin(3 * w * tk) + rng.normal(0, 2e-6))
        layer.observe(tk, r, y)
        ctl.step_learning(tk, r, y, 0.0, np.zeros(cfg.N))
        periods, learned, rms, norm = ctl.learning_state()
        assert (periods, learned) == (len(layer.error_rms), len(layer.norms))
        if learned:
            assert rms == pytest.approx(layer.error_rms[-1], rel=1e-12)
            assert norm == pytest.approx(layer.norms[-1], rel=1e-12)
            assert ctl.learning_amplitudes() == pytest.approx([abs(v) for v in layer.theta], rel=1e-12)
            assert ctl.learning_response() == pytest.approx(layer.response, rel=1e-12)
    # the error does not answer (no loop): at the fundamental the measured response, noise over a 10 um change, is
    # below RESPONSE_RANGE and set aside, so the 21 half periods learned from (the first two are the start-up's; the
    # 24th has not ended) add 21 * 0.5 of its 2e-5 m
    assert learned == 10 and ctl.learning_amplitudes()[0] == pytest.approx(21 * 0.5 * 2e-5, rel=0.02), learned


@pytest.mark.skipif(cache.compiler() is None, reason="no C compiler: the C controller cannot be built here")
def test_the_c_layer_measures_the_loop_as_the_python_layer_does():
    """On the loop 0.3 s late of the test above, read 1 ms late (its output made of the Python layer's correction),
    the C layer's corrections and measured responses stay those of the Python layer to 1e-12, and the error falls
    the same."""
    from ipmc_fmu.controller.control import c_controller
    from ipmc_fmu.controller.control.mpc import MPCConfig
    from ipmc_fmu.models import IPMCParams

    cfg = MPCConfig()
    ctl = c_controller.CController(c_controller.load(c_controller.generate_sources(IPMCParams(), cfg)), cfg)
    ctl.set_learning(0.6, 13, 0.5, 1e-3)
    layer = _learn_a_loop(0.8, 0.3, 16, lag=1e-3, sensor_lag=1e-3,
                          also=lambda t, r, y, tip: ctl.step_learning(t, r, y, 0.0, np.zeros(cfg.N)))
    assert len(layer.h) == 7 and cfg.Ts == 0.01  # the loop's layer and samples are the C's
    periods, learned, rms, norm = ctl.learning_state()
    assert (periods, learned) == (len(layer.error_rms), len(layer.norms)) and rms == pytest.approx(
        layer.error_rms[-1], rel=1e-9)
    assert ctl.learning_amplitudes() == pytest.approx([abs(v) for v in layer.theta], rel=1e-9, abs=1e-15)
    assert ctl.learning_response() == pytest.approx(layer.response, rel=1e-9)
    assert rms < 0.01 * layer.error_rms[1]
