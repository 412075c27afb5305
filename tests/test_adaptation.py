"""The filter's adapted factors on a strip the controller does not know (issue #33 point 1, docs/model.md C11,
C13, C14)."""
from __future__ import annotations

import numpy as np
import pytest

from ipmc_fmu.controller.control.estimator import EKF, EKFConfig
from ipmc_fmu.controller.control.prediction import DEFAULT_ADAPTED, PredictionModel
from ipmc_fmu.controller.experiments.closed_loop import R_SHUNT, RunSettings, run
from ipmc_fmu.models import IPMCParams
from ipmc_fmu.models.stepper import PlantStepper

NOMINAL = IPMCParams(R_series=R_SHUNT)


def _sine(fmu_dir, **factors: float) -> dict:
    """The realistic 20 s sine with the learning layer, on a plant whose parameters are these factors off."""
    mismatch = {name: getattr(NOMINAL, name) * f for name, f in factors.items()}
    return run(fmu_dir, RunSettings(duration=20.0, realistic=True, learn=True, mismatch=mismatch)).summary


@pytest.mark.slow
@pytest.mark.parametrize("factors", [{"R_p": 0.8}, {"R_p": 1.2}, {"r_1": 0.8}, {"r_1": 1.2}, {"beta_r": 0.8},
                                     {"beta_r": 1.2}, {"r_0": 0.8}, {"r_0": 1.2}],
                         ids=lambda f: ",".join(f"{k}={v}" for k, v in f.items()))
def test_a_strip_off_in_a_parameter_of_the_series_law_or_the_polymer_tracks_as_the_matched_one(fmu_dir, factors):
    """R_p, r_1, beta_r or r_0 20 % off (with r_0, C_0 and k_y adapted alone, the first three 22 % off: 11-45 um
    against 2.2 um; r_0 x0.8 with C11's priors 3.3-5.7 um, C13): within 1.5x the matched run's RMS (issue #33's
    bound), and the series law's factors end within 3 % of the plant's."""
    matched = _sine(fmu_dir)["rms_error_m"]
    summary = _sine(fmu_dir, **factors)
    assert summary["rms_error_m"] <= 1.5 * matched, (summary["rms_error_m"], matched)
    for name in set(factors) & {"r_1", "beta_r"}:
        assert summary["adapted"][name]["factor"] == pytest.approx(factors[name], rel=0.03)


def test_the_filter_adapts_seven_factors_with_r_0s_prior_broader_the_series_laws_narrower_and_r_1s_walk_slower():
    """The physics prediction's filter: seven factors (E's since C14), r_0's prior 2.5 times the others', R_p's,
    r_1's and beta_r's 0.3 times (C13), r_1's walk 0.3 times; a literature tip model's filter keeps its two factors
    and no scaling."""
    physics = EKF(PredictionModel.build(NOMINAL, 0.01), compile_code=False)
    nx, cfg = physics.n_x, EKFConfig()
    assert DEFAULT_ADAPTED == ("r_0", "C_0", "k_y", "R_p", "r_1", "beta_r", "E") and physics.n_a == 7
    spread = [physics.P[nx + j, nx + j] ** 0.5 for j in range(7)]
    walk = [physics.Q[nx + j, nx + j] ** 0.5 for j in range(7)]
    assert spread == pytest.approx([2.5 * cfg.a_spread, cfg.a_spread, cfg.a_spread] + [0.3 * cfg.a_spread] * 3
                                   + [cfg.a_spread], rel=1e-12)
    assert walk == pytest.approx([cfg.q_a] * 4 + [0.3 * cfg.q_a, cfg.q_a, cfg.q_a], rel=1e-12)
    literature = EKF(PredictionModel.build(NOMINAL, 0.01, variant="xiao", variant_params=(30.0, 3.0)),
                     compile_code=False)
    assert literature.n_a == 2 and literature.cfg.sigma_y == 8e-6 and literature.cfg.sigma_i == 2e-6
    assert [literature.P[literature.n_x + j, literature.n_x + j] for j in range(2)] == [cfg.a_spread ** 2] * 2


def test_the_prediction_with_e_adapted_steps_as_the_plants_mode_at_that_stiffness():
    """E's factor moves the prediction's bending mode: one sample from a deflected, still state, the prediction with
    log-factor a on E gives the plant's own step on a strip of stiffness E e^a (the mode's exponential with its
    squarings fixed for up to twice the nominal frequency, stepper.substep_coefficients' omega_max)."""
    model = PredictionModel.build(NOMINAL, 0.01)
    j = model.adapted.index("E")
    x0 = [0.0, 0.0, 0.0, 0.0, 1e-3, 0.0]  # the tip 1 mm out, no charge: the mode rings back
    for a_E in (-0.7, -0.3, 0.0, 0.4, 0.7):
        a = np.zeros(model.n_a)
        a[j] = a_E
        predicted = np.asarray(model.step(x0, 0.0, a, NOMINAL.R_series)).ravel()
        plant = PlantStepper(NOMINAL.replace(E=NOMINAL.E * np.exp(a_E)))
        plant.reset(x0)
        plant.advance(0.0, 0.01)
        assert predicted[4:] == pytest.approx(plant.x[4:], rel=1e-9, abs=1e-15), a_E


def _step(fmu_dir, **factors: float) -> dict:
    mismatch = {name: getattr(NOMINAL, name) * f for name, f in factors.items()}
    return run(fmu_dir, RunSettings(scenario="step", duration=5.0, realistic=True, mismatch=mismatch)).summary


@pytest.mark.slow
@pytest.mark.parametrize("factor", [0.76, 0.82, 1.25])
def test_a_strip_of_another_stiffness_steps_as_the_matched_one(fmu_dir, factor):
    """E off (the bending mode 13 % slower at x0.76): the step settles within 1.1x the matched run's time and
    overshoots by at most 0.5 points more (with E not adapted, x0.76: 1.6x and 4.3 points over, C14); its factor
    ends within 5 %."""
    matched, summary = _step(fmu_dir), _step(fmu_dir, E=factor)
    assert summary["settling_time_s"] <= 1.1 * matched["settling_time_s"], (summary, matched)
    assert summary["overshoot_frac"] <= matched["overshoot_frac"] + 0.005
    assert summary["adapted"]["E"]["factor"] == pytest.approx(factor, rel=0.05)
