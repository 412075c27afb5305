"""What a run says it learned (#33 point 3, in part): the filter's adapted parameters and offset in summary.json,
the error per period, and control.png's title naming the plant, the instruments and the mismatch."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ipmc_fmu.controller.control.prediction import DEFAULT_ADAPTED
from ipmc_fmu.controller.experiments.closed_loop import RunSettings, run, run_title, write_run
from ipmc_fmu.controller.reporting.plots import windows_rms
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


def test_the_error_per_period_counts_every_whole_period_of_the_record():
    """A 20 s record of 1 ms steps (rows at the steps' ends, as a run writes them) of a 0.6 Hz reference, its error
    k over the k-th period: twelve windows, of RMS 1 .. 12, the k-th starting at (k - 1) / 0.6 s."""
    dt, period = 1e-3, 1 / 0.6
    t = dt * np.arange(1, 20001)
    e = np.ceil(t / period - 1e-9)
    starts, rms = windows_rms(t, e, period)
    assert starts == pytest.approx(period * np.arange(12)) and rms == pytest.approx(np.arange(1, 13), abs=1e-12)
    starts, rms = windows_rms(t[:-1], e[:-1], period)  # a step short of the twelfth: eleven whole periods
    assert rms == pytest.approx(np.arange(1, 12), abs=1e-12)
