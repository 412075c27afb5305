"""Closed-loop control through the FMUs: quality, robustness, master behaviour, command line."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ipmc_fmu.controller.control import scenarios
from ipmc_fmu.controller.control.mpc import MPC
from ipmc_fmu.controller.control.prediction import PredictionModel
from ipmc_fmu.controller.cosim.master import Master, SystemDescription
from ipmc_fmu.controller.experiments.closed_loop import R_SHUNT, bench_system, parse_mismatch, run
from ipmc_fmu.models import IPMCParams
from ipmc_fmu.models.stepper import PlantStepper

ROOT = Path(__file__).resolve().parent.parent
NOMINAL = IPMCParams(R_series=R_SHUNT)


def late_rms(cols, t0=1.0):
    m = cols["time"] >= t0
    return float(np.sqrt(np.mean((cols["y_tip"][m] - cols["y_ref"][m]) ** 2)))


@pytest.mark.parametrize("R_series", [0.0, R_SHUNT, 40.0])
def test_prediction_model_is_the_plant_model(R_series):
    """The casadi discretisation of models.plant agrees with the FMU's integrator of the same equations.

    The model is built for the bench's shunt and told the series resistance at run time, as IPMC_MPC.fmu is.
    """
    model = PredictionModel.build(NOMINAL, 0.01)
    st = PlantStepper(NOMINAL.replace(R_series=R_series))
    x = np.zeros(6)
    for k in range(300):
        u = 1.5 * math.sin(2 * math.pi * 0.6 * k * 0.01)
        x = np.asarray(model.step(x, u, np.zeros(model.n_a), R_series)).ravel()
        for _ in range(10):
            a = st.advance(u, 1e-3)
    y_model, i_model = np.asarray(model.outputs(x, u, np.zeros(model.n_a), R_series)).ravel()
    assert y_model == pytest.approx(a.y_tip, rel=2e-3)
    assert i_model == pytest.approx(a.i, rel=2e-3)
    assert np.allclose(x[:4], st.x[:4], rtol=1e-3, atol=1e-9)


def test_mpc_tracks_the_thesis_sine_nominally(fmu_dir):
    r = run(fmu_dir, scenario="sine", controller="mpc", duration=4.0)
    s = r.summary
    assert s["completed"] and s["solver_failures"] == 0
    assert s["rms_error_m"] <= 6e-6  # 0.2 % of 3 mm
    assert late_rms(r.columns) == pytest.approx(s["rms_error_m"])
    assert s["V_peak"] <= NOMINAL.V_max
    assert np.all(np.abs(r.columns["V"]) <= NOMINAL.V_max)


def test_mpc_step_settles_fast_without_overshoot(fmu_dir):
    s = run(fmu_dir, scenario="step", controller="mpc", duration=2.0).summary
    assert s["settling_time_s"] <= 0.6
    assert s["overshoot_frac"] <= 0.02
    assert s["V_peak"] <= NOMINAL.V_max
    assert s["rms_error_m"] < 0.02 * scenarios.STEP_HEIGHT


@pytest.mark.parametrize("factor", [1.2, 0.8])
def test_mpc_is_offset_free_under_mismatch_and_realistic_sensor(fmu_dir, factor):
    mm = parse_mismatch([f"r_0={factor}", f"C_0={factor}", f"k_y={factor}"], NOMINAL)
    s = run(fmu_dir, scenario="sine", controller="mpc", duration=6.0, realistic=True, mismatch=mm).summary
    assert s["rms_error_m"] <= 30e-6  # 1 % of 3 mm
    assert s["V_peak"] <= NOMINAL.V_max


def test_open_loop_baseline_is_the_voltage_of_the_chapter4_model(fmu_dir):
    """The thesis's method: the voltage computed in advance from its control-oriented model (chapter 4) makes that
    model's own prediction track; on the strip (the physics FMU) it does not, where the MPC does."""
    from ipmc_fmu.controller.control import scenarios
    from ipmc_fmu.controller.control.controllers import chapter4_open_loop_voltage
    from ipmc_fmu.models.variants import chapter4_unit_step

    scen, Ts = scenarios.sine(), 0.01
    V = chapter4_open_loop_voltage(scen.reference, Ts, 12.0, NOMINAL.V_max)
    n = len(V)
    s = chapter4_unit_step((np.arange(n) + 1) * Ts)
    steps = np.diff(np.r_[0.0, V])
    predicted = np.array([float(np.dot(steps[:k + 1], s[k::-1])) for k in range(n)])  # superposed step responses
    ref = np.array([scen.reference((k + 1) * Ts) for k in range(n)])
    after = (np.arange(n) + 1) * Ts >= 1.0
    assert np.sqrt(np.mean((predicted - ref)[after] ** 2)) < 0.2e-3  # its own model follows the 3 mm sine
    ol = run(fmu_dir, scenario="sine", controller="open-loop", duration=4.0).summary
    mpc = run(fmu_dir, scenario="sine", controller="mpc", duration=4.0).summary
    assert ol["rms_error_m"] > 0.5e-3 and ol["rms_error_m"] > 100 * mpc["rms_error_m"], (ol["rms_error_m"],
                                                                                          mpc["rms_error_m"])


@pytest.mark.slow
def test_the_tuned_pid_gives_the_figures_its_tuning_documents(fmu_dir):
    """PIDGains (benchmarks/tune_pid.py, on models.stepper) through the FMUs: 356 um on the sine, 41 % overshoot."""
    sine = run(fmu_dir, scenario="sine", controller="pid").summary
    step = run(fmu_dir, scenario="step", controller="pid").summary
    assert sine["rms_error_m"] == pytest.approx(355.8e-6, rel=0.02)
    assert step["overshoot_frac"] == pytest.approx(0.41, abs=0.02)


def test_pid_baseline_runs(fmu_dir):
    s = run(fmu_dir, scenario="sine", controller="pid", duration=2.0).summary
    assert s["completed"] and math.isfinite(s["rms_error_m"]) and s["V_peak"] <= NOMINAL.V_max


def test_solver_failure_falls_back_to_the_shifted_plan(fmu_dir, monkeypatch):
    """The Python path (no compiler): an injected failure every fifth solve."""
    import ipmc_fmu.controller.control.controllers as controllers

    monkeypatch.setattr(controllers, "SYMBOLIC_QP_MAX", 0)  # the Python classes, not the C library
    calls = {"n": 0}
    real = MPC._solve_fast

    def flaky(self, *args):
        calls["n"] += 1
        if calls["n"] % 5 == 0:
            raise RuntimeError("injected solver failure")
        return real(self, *args)

    monkeypatch.setattr(MPC, "_solve_fast", flaky)
    s = run(fmu_dir, scenario="sine", controller="mpc", duration=2.0).summary
    assert s["completed"]
    assert s["solver_failures"] == calls["n"] // 5 > 0
    assert s["rms_error_m"] < 50e-6  # the shifted plan bridges the missing solves


def test_the_c_controller_counts_an_infeasible_qp_and_applies_the_shifted_plan(fmu_dir):
    """An output limit of 0.2 mm against the 3 mm sine, with slow moves: some QPs are infeasible, the loop goes on."""
    from ipmc_fmu.controller.control.mpc import MPCConfig

    s = run(fmu_dir, scenario="sine", controller="mpc", duration=2.0, plant="native",
            mpc=MPCConfig(V_max=IPMCParams().V_max, y_max=0.2e-3, du_max=0.05)).summary
    assert s["completed"] and s["solver_failures"] > 5 and s["constrained_solves"] >= s["solver_failures"]
    assert np.isfinite(s["rms_error_m"]) and s["V_peak"] <= IPMCParams().V_max


def _system_with_filter(fmu_dir: Path, tmp_path: Path, filter_start: dict) -> Path:
    """The bench description with a low-pass FMU inserted between driver and plant (edits only the JSON)."""
    d = bench_system().to_dict()
    d["components"].insert(1, {"name": "filter", "fmu": "LowPass.fmu", "start": filter_start})
    d["connections"] = [["driver.V", "filter.u"], ["filter.y", "ipmc.V"], ["ipmc.y_tip", "sensor.y"]]
    d["record"]["V_plant"] = "filter.y"
    for c in d["components"]:
        c["fmu"] = str(fmu_dir / c["fmu"])
    path = tmp_path / "system.json"
    path.write_text(json.dumps(d))
    return path


def test_master_runs_any_fmu_inserted_in_the_system_description(fmu_dir, lowpass_fmu, tmp_path):
    system = SystemDescription.load(_system_with_filter(fmu_dir, tmp_path, {"tau": 0.05}))
    master = Master(system)
    res = master.run(0.3, controller=lambda t, m: 1.0, sample_time=0.01)
    assert res.error is None
    t, v = res.columns["time"], res.columns["V_plant"]
    expected = 1.0 - np.exp(-t / 0.05)  # Gauss-Seidel: the filter sees the driver output of the same step
    assert np.max(np.abs(v - expected)) < 2e-3
    # and the MPC, which does not know the filter is there, still closes the loop through a 2 ms one
    (tmp_path / "fast").mkdir()
    fast = SystemDescription.load(_system_with_filter(fmu_dir, tmp_path / "fast", {"tau": 0.002}))
    r = run(fmu_dir, scenario="sine", controller="mpc", duration=2.0, system=fast)
    assert r.summary["completed"] and r.summary["rms_error_m"] < 100e-6


def test_an_fmu_error_stops_the_run_cleanly_with_results_so_far(fmu_dir, lowpass_fmu, tmp_path):
    from ipmc_fmu.controller.cli.main import main

    path = _system_with_filter(fmu_dir, tmp_path, {"tau": 0.01, "fail_after": 0.5})
    out = tmp_path / "run"
    code = main(["--dist", str(fmu_dir), "control", "--scenario", "sine", "--controller", "mpc", "--duration", "2",
                 "--system", str(path), "--out", str(out), "--no-progress"])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert not summary["completed"]
    assert "filter" in summary["error"] and "fmi2DoStep" in summary["error"] and "scheduled failure" in summary["error"]
    rows = np.genfromtxt(out / "results.csv", delimiter=",", names=True)
    assert rows["time"][-1] == pytest.approx(0.5)
    assert np.all(np.isfinite(rows["y_tip"]))


def test_ipmc_control_writes_results_summary_and_plot(fmu_dir, tmp_path):
    from ipmc_fmu.controller.cli.main import main

    out = tmp_path / "step"
    assert main(["--dist", str(fmu_dir), "control", "--scenario", "step", "--controller", "mpc", "--duration", "1.5",
                 "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in ("rms_error_m", "max_abs_error_m", "settling_time_s", "overshoot_frac", "V_peak", "solve_ms_median",
                "solve_ms_p95", "solve_ms_p99", "solve_ms_max", "solver_failures", "realtime_factor"):
        assert key in summary and summary[key] is not None
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert header == ["time", "y_ref", "y_tip", "y_meas", "V_cmd", "V", "i", "solve_ms"]
    assert (out / "control.png").stat().st_size > 10000


def test_ipmc_control_says_the_error_per_period_of_a_sine(fmu_dir, tmp_path, capsys):
    """A 3.5 s sine (two whole periods of 0.6 Hz): the console gives the first and the last period's RMS and the RMS
    over them, as summary.json's rms_error_per_period_m and the record's own samples of those periods give them."""
    from ipmc_fmu.controller.cli.main import main

    out = tmp_path / "sine"
    assert main(["--dist", str(fmu_dir), "control", "--scenario", "sine", "--duration", "3.5", "--out", str(out),
                 "--no-progress"]) == 0
    per = json.loads((out / "summary.json").read_text())["rms_error_per_period_m"]
    rows = np.genfromtxt(out / "results.csv", delimiter=",", names=True)
    e, t = rows["y_tip"] - rows["y_ref"], rows["time"]
    whole = t <= 2 / 0.6 + 1e-9
    assert len(per) == 2 and per[1] == pytest.approx(np.sqrt(np.mean(e[whole & (t > 1 / 0.6 + 1e-9)] ** 2)))
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("error per period"))
    assert line.startswith(f"error per period: {per[0] * 1e6:.2f} um in the first, {per[1] * 1e6:.2f} um in the "
                           f"last of 2; ") and line.endswith(" um over the last 2"), line
    # the periods' samples differ by one (1666 and 1667 of 1 ms), so the RMS over both is the record's to 1e-3
    assert float(line.split("; ")[1].split()[0]) == pytest.approx(np.sqrt(np.mean(e[whole] ** 2)) * 1e6, rel=1e-3)


@pytest.mark.slow  # ~3-6 s: the full suite's
def test_ipmc_control_compare_writes_a_table(fmu_dir, tmp_path):
    from ipmc_fmu.controller.cli.main import main

    assert main(["--dist", str(fmu_dir), "control", "--scenario", "sine", "--compare", "--duration", "1.5",
                 "--out", str(tmp_path), "--no-progress"]) == 0
    table = (tmp_path / "comparison.md").read_text().splitlines()
    assert [row.split("|")[1].strip() for row in table[2:] if row.startswith("|")] == ["mpc", "pid", "open-loop"]
    assert "rms_error (um)" in table[0] and "compare.png" in table[-1]  # the errors in um, the plot named
    assert (tmp_path / "compare.png").is_file()


def test_reference_file_scenario_and_its_errors(fmu_dir, tmp_path):
    good = tmp_path / "ref.csv"
    good.write_text("time,y_ref\n0,0\n0.5,0.001\n1.5,0.001\n")
    r = run(fmu_dir, scenario="file", controller="mpc", reference_file=good)
    assert r.summary["duration_s"] == pytest.approx(1.5)
    assert abs(r.columns["y_tip"][-1] - 1e-3) < 20e-6
    for text, message in (("t,y\n0,0\n1,1\n", "missing column 'time'"),
                          ("time,y_ref\n0,0\n1,1\n0.5,2\n", "data row 3: time must increase"),
                          ("time,y_ref\n0,0\n1,nan\n", "data row 2: non-numeric")):
        bad = tmp_path / "bad.csv"
        bad.write_text(text)
        with pytest.raises(ValueError, match=message) as err:
            scenarios.from_file(bad)
        assert str(bad) in str(err.value)


def test_mismatch_arguments_are_checked():
    assert parse_mismatch(["r_0=1.2"], NOMINAL) == {"r_0": pytest.approx(1.2 * NOMINAL.r_0)}
    with pytest.raises(ValueError, match="expected NAME=FACTOR"):
        parse_mismatch(["q=2"], NOMINAL)
    with pytest.raises(ValueError, match="R_p = -351.0 Ohm is outside"):
        parse_mismatch(["R_p=-1"], NOMINAL)


def test_ipmc_control_coupling_jacobi_runs_the_loop_of_the_ssp_hosts_and_records_it(fmu_dir, tmp_path):
    """The command line's --coupling reaches the master: the run is the Jacobi loop, and summary.json says so."""
    from ipmc_fmu.controller.cli.main import main

    out = tmp_path / "jacobi"
    assert main(["--dist", str(fmu_dir), "control", "--plant", "native", "--coupling", "jacobi", "--duration", "1",
                 "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    direct = run(fmu_dir, scenario="sine", controller="mpc", plant="native", duration=1.0, coupling="jacobi")
    gs = run(fmu_dir, scenario="sine", controller="mpc", plant="native", duration=1.0)
    assert summary["coupling"] == "jacobi" and gs.summary["coupling"] == "gauss-seidel"
    assert summary["rms_error_m"] == direct.summary["rms_error_m"] != gs.summary["rms_error_m"]
