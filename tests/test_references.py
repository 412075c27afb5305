"""References the strip can follow, and saying when it cannot (#33 point 4): the reference's shape and the MPC's
limits and weights on the command line, a warning during and after a run whose command saturates, with the largest
sine the strip follows at that frequency, and `ipmc sweep --reference`."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ipmc_fmu.controller.cosim.fmu_instance import FMUInstance
from ipmc_fmu.controller.experiments.closed_loop import RunSettings, run
from ipmc_fmu.controller.experiments.reach import SATURATION_LIMIT, follow_amplitude
from ipmc_fmu.models import IPMCParams
from ipmc_fmu.models.experiments import R_SHUNT

IPMC = str(Path(sys.executable).parent / "ipmc")


def ipmc(*args):
    return subprocess.run([IPMC, *map(str, args)], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("frequency", [0.6, 2.0])
def test_the_largest_sine_is_the_one_V_max_drives_through_the_fmu(ipmc_fmu, frequency):
    """follow_amplitude (the stepper, 40 holds per period) against IPMC.fmu stepped at 1 kHz by a V_max sine."""
    p = IPMCParams(R_series=R_SHUNT)
    s = FMUInstance(ipmc_fmu, "sine")
    s.initialize(start_values={"R_series": R_SHUNT, "V": 0.0})
    vin, vout = s.vr(["V"]), s.vr(["y_tip"])
    dt, n = 1e-3, int(round(max(20 / frequency, 30.0) / 1e-3))
    y = np.zeros(n)
    for k in range(n):
        s.set_real_vr(vin, [p.V_max * math.sin(2 * math.pi * frequency * (k + 0.5) * dt)])
        s.step(dt)
        y[k] = s.get_real_vr(vout)[0]
    s.close()
    t = (np.arange(n) + 1) * dt
    last = t > t[-1] - 5 / frequency
    a, b = (2 * np.mean(y[last] * f(2 * math.pi * frequency * t[last])) for f in (np.sin, np.cos))
    assert follow_amplitude(p, frequency) == pytest.approx(math.hypot(a, b), rel=0.01)


def test_a_sine_beyond_the_strip_is_warned_during_and_after_the_run(fmu_dir):
    told = []
    r = run(fmu_dir, RunSettings(amplitude=0.009, duration=4.0, warn=told.append))
    s = r.summary
    assert s["reference"] == {"kind": "sine", "amplitude_m": 0.009, "frequency_Hz": 0.6}
    assert s["saturated_fraction"] > SATURATION_LIMIT and s["reachable"] is False
    assert s["follow_amplitude_m"] == pytest.approx(follow_amplitude(IPMCParams(R_series=R_SHUNT), 0.6))
    assert 0.006 < s["follow_amplitude_m"] < 0.009
    assert len(told) == 1 and "this strip follows a sine of at most 7.48 mm" in told[0], told
    # and one the strip follows easily is neither warned nor out of reach
    told.clear()
    r = run(fmu_dir, RunSettings(amplitude=0.002, frequency=0.3, duration=4.0, warn=told.append))
    assert r.summary["reachable"] is True and r.summary["saturated_fraction"] == 0.0 and not told
    assert r.summary["rms_error_m"] < 1e-6


def test_a_strip_weaker_than_table_1_is_told_what_it_can_follow(fmu_dir):
    """A strip identified at half Table 1's gain and twice its resistance, under the thesis's 3 mm sine at V_max 2 V:
    the static reach (tens of mm) calls it reachable; the sine at 0.6 Hz it is not."""
    weak = {**{k: getattr(IPMCParams(), k) for k in ("k_y", "r_0")}}
    weak = {"k_y": weak["k_y"] * 0.5, "r_0": weak["r_0"] * 2.0, "V_max": 2.0}
    told = []
    r = run(fmu_dir, RunSettings(params=weak, duration=4.0, warn=told.append))  # the MPC at the strip's 2 V
    s = r.summary
    assert s["mpc"]["V_max"] == 2.0 and s["reach_m"] > 0.003 and s["follow_amplitude_m"] < 0.003
    assert s["reachable"] is False and told and "lower --amplitude or --frequency, or raise --V-max" in told[0]


def test_the_step_height_sets_the_reference_and_its_metrics(fmu_dir):
    r = run(fmu_dir, RunSettings(scenario="step", step_height=0.002, duration=2.0))
    s, cols = r.summary, r.columns
    assert s["reference"] == {"kind": "step", "height_m": 0.002}
    assert np.all(cols["y_ref"][cols["time"] > 0] == 0.002)
    assert abs(cols["y_tip"][-1] - 0.002) < 2e-5 and s["overshoot_frac"] < 0.05 and s["settling_time_s"] < 1.0


def test_mpc_weights_and_limits_reach_the_controller(fmu_dir):
    base = run(fmu_dir, RunSettings(duration=2.0)).columns
    cfg = RunSettings().mpc.__class__
    slow = run(fmu_dir, RunSettings(duration=2.0, mpc=cfg(du_max=0.002))).columns
    assert np.max(np.abs(np.diff(slow["V_cmd"][::10]))) <= 0.002 + 1e-12 < np.max(np.abs(np.diff(base["V_cmd"][::10])))
    low = run(fmu_dir, RunSettings(duration=2.0, amplitude=0.006, mpc=cfg(V_max=1.0)))
    assert np.max(np.abs(low.columns["V_cmd"])) <= 1.0 + 1e-12 and low.summary["mpc"]["V_max"] == 1.0
    heavy = run(fmu_dir, RunSettings(duration=2.0, mpc=cfg(r_u=10.0))).summary
    assert heavy["mpc"]["r_u"] == 10.0 and heavy["rms_error_m"] > 10 * run(
        fmu_dir, RunSettings(duration=2.0)).summary["rms_error_m"]


@pytest.mark.parametrize("args,message", [
    (["--scenario", "step", "--amplitude", "0.002"], "--amplitude does not apply to the step scenario"),
    (["--step-height", "0.002"], "--step-height does not apply to the sine scenario"),
    (["--frequency", "60"], "--frequency = 60.0 Hz is not below half the controller's sample rate (50 Hz"),
    (["--amplitude", "nan"], "--amplitude = nan m is outside the allowed range (0, 1] m"),
    (["--V-max", "5"], "--V-max = 5.0 is outside the allowed range (0, 4] (the strip's V_max)"),
    (["--q", "0"], "--q = 0.0 is outside the allowed range (0, 1e+12]"),
    (["--r-du", "-1"], "--r-du = -1.0 is outside the allowed range [0, 1e+12]"),
    (["--controller", "pid", "--du-max", "0.1"], "--du-max applies to --controller mpc only"),
])
def test_a_bad_shape_or_limit_is_one_line_before_any_work(tmp_path, args, message):
    r = ipmc("--dist", tmp_path / "none", "control", *args, "--out", tmp_path / "o")
    assert r.returncode == 2 and r.stderr.startswith("ipmc: error: ") and message in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "none").exists()


@pytest.mark.slow
def test_ipmc_control_warns_on_the_console_and_records_it(fmu_dir, tmp_path):
    r = ipmc("--dist", fmu_dir, "control", "--amplitude", "0.009", "--duration", "3", "--no-progress",
             "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    during, after = [line for line in r.stderr.splitlines() if line.startswith("ipmc: warning: ")]
    assert "the command has been at +-4 V in" in during and "at most 7.48 mm" in during
    assert "out of reach" in after and "summary.json records reachable: false" in after
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["reachable"] is False and s["saturation_limit"] == SATURATION_LIMIT


@pytest.mark.slow
@pytest.mark.cluster
def test_ipmc_sweep_takes_a_reference_file(fmu_dir, tmp_path):
    pytest.importorskip("dask.distributed")
    ref = tmp_path / "ref.csv"
    ref.write_text("time,y_ref\n0,0\n0.5,0.002\n1.5,0.002\n")
    r = ipmc("--dist", fmu_dir, "sweep", "--reference", ref, "--samples", "2", "--spread", "r_0=0.1",
             "--workers", "1", "--no-progress", "--out", tmp_path / "w")
    assert r.returncode == 0, r.stderr
    campaign = json.loads((tmp_path / "w" / "campaign.json").read_text())
    assert campaign["scenario"] == "file" and "reference_sha256" in campaign, campaign
    s = json.loads((tmp_path / "w" / "summary.json").read_text())
    assert s["ok"] == 2 and s["percentiles"]["rms_error_m"]["p50"] < 50e-6
