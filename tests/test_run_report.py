"""What a run says it learned (#33 point 3, in part): the filter's adapted parameters and offset in summary.json,
the error per period, and control.png's title naming the plant, the instruments and the mismatch."""
from __future__ import annotations

import json

import pytest

from ipmc_fmu.controller.control.prediction import DEFAULT_ADAPTED
from ipmc_fmu.controller.experiments.closed_loop import RunSettings, run, run_title, write_run
from ipmc_fmu.models import IPMCParams


@pytest.mark.parametrize("compiled", ["1", "0"])
def test_the_adapted_parameters_are_the_mismatch_the_plant_has(fmu_dir, tmp_path, monkeypatch, compiled):
    """The plant's k_y 20 % high and beta_r 20 % low: the filter ends within 2 % of both factors (C and Python)."""
    monkeypatch.setenv("IPMC_COMPILE", compiled)
    p = IPMCParams()
    r = run(fmu_dir, RunSettings(duration=6.0, mismatch={"k_y": p.k_y * 1.2, "beta_r": p.beta_r * 0.8}))
    a = r.summary["adapted"]
    assert set(a) == set(DEFAULT_ADAPTED)
    assert a["k_y"]["factor"] == pytest.approx(1.2, rel=0.02) and a["beta_r"]["factor"] == pytest.approx(0.8, rel=0.02)
    assert a["k_y"]["value"] == pytest.approx(p.k_y * a["k_y"]["factor"])
    assert abs(r.summary["output_offset_m"]) < 50e-6
    periods = r.summary["rms_error_per_period_m"]
    assert len(periods) == 3 and periods[-1] < periods[0], periods  # 6 s of 0.6 Hz: 3 whole periods, settling
    paths = write_run(r, tmp_path)
    assert paths["png"].stat().st_size > 10_000
    assert json.loads(paths["summary"].read_text())["adapted"] == a


def test_the_title_names_what_ran():
    summary = {"controller": "mpc", "scenario": "sine", "plant": "native", "realistic": True,
               "mismatch": {"r_0": 91.3 * 1.2}, "parameters": {"values": {"r_0": 91.3}},
               "prediction_model": "xiao", "reference": {"kind": "sine", "amplitude_m": 0.003, "frequency_Hz": 0.6}}
    assert run_title(summary) == ("mpc on the 3 mm / 0.6 Hz sine\nplant native, realistic instruments, mismatch "
                                  "r_0 x1.2, prediction model xiao")
    step = {**summary, "controller": "pid", "realistic": False, "mismatch": {},
            "reference": {"kind": "step", "height_m": 0.0045}}
    assert run_title(step) == "pid on the 4.5 mm step\nplant native, ideal instruments, mismatch none"
