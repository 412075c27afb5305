"""The filter's adapted factors on a strip the controller does not know (issue #33 point 1, docs/model.md C11)."""
from __future__ import annotations

import pytest

from ipmc_fmu.controller.control.estimator import EKF, EKFConfig
from ipmc_fmu.controller.control.prediction import DEFAULT_ADAPTED, PredictionModel
from ipmc_fmu.controller.experiments.closed_loop import R_SHUNT, RunSettings, run
from ipmc_fmu.models import IPMCParams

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


def test_the_filter_adapts_six_factors_with_r_0s_prior_broader_the_series_laws_narrower_and_r_1s_walk_slower():
    """The physics prediction's filter: six factors, r_0's prior 2.5 times the others', R_p's, r_1's and beta_r's
    0.3 times (C13), r_1's walk 0.3 times; a literature tip model's filter keeps its two factors and no scaling."""
    physics = EKF(PredictionModel.build(NOMINAL, 0.01), compile_code=False)
    nx, cfg = physics.n_x, EKFConfig()
    assert DEFAULT_ADAPTED == ("r_0", "C_0", "k_y", "R_p", "r_1", "beta_r") and physics.n_a == 6
    spread = [physics.P[nx + j, nx + j] ** 0.5 for j in range(6)]
    walk = [physics.Q[nx + j, nx + j] ** 0.5 for j in range(6)]
    assert spread == pytest.approx([2.5 * cfg.a_spread, cfg.a_spread, cfg.a_spread] + [0.3 * cfg.a_spread] * 3,
                                   rel=1e-12)
    assert walk == pytest.approx([cfg.q_a] * 4 + [0.3 * cfg.q_a, cfg.q_a], rel=1e-12)
    literature = EKF(PredictionModel.build(NOMINAL, 0.01, variant="xiao", variant_params=(30.0, 3.0)),
                     compile_code=False)
    assert literature.n_a == 2 and literature.cfg.sigma_y == 8e-6 and literature.cfg.sigma_i == 2e-6
    assert [literature.P[literature.n_x + j, literature.n_x + j] for j in range(2)] == [cfg.a_spread ** 2] * 2
