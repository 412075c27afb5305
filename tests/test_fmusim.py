"""IPMC_native.fmu (FMI 2.0) and IPMC3.fmu (FMI 3.0) in fmusim, the simulator of modelica/Reference-FMUs: the
co-simulation interface against fmpy's numbers, the Model Exchange interface (fmusim's CVode) against the
co-simulation interface at the same instants.

fmusim is built from the Reference FMUs' source (tag v0.0.39, the last with it; libxml2, zlib/minizip and
sundials from the distribution); where it is absent ($IPMC_FMUSIM, PATH, /opt/fmusim) the tests skip.
"""
from __future__ import annotations

import csv
import subprocess

import numpy as np
import pytest
from fmpy import simulate_fmu
from hosts import fmusim


def _fmusim(fmu, out, stop=2.0, variables=("y_tip", "i"), interface="cs", extra=("--start-value", "V", "0.1714",
            "--start-value", "R_series", "10")) -> dict:
    exe = fmusim()
    if not exe:
        pytest.skip("fmusim is not installed (build it from modelica/Reference-FMUs v0.0.39, or set IPMC_FMUSIM)")
    args = [exe, "--interface-type", interface, "--stop-time", str(stop), "--output-interval", "1e-3",
            "--output-file", str(out), *extra]
    if interface == "me":
        args += ["--solver", "cvode", "--tolerance", "1e-10"]
    for v in variables:
        args += ["--output-variable", v]
    r = subprocess.run(args + [str(fmu)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-2000:])
    with open(out, newline="") as fh:
        rows = list(csv.reader(fh))
    return {name: np.array([float(row[k]) for row in rows[1:]]) for k, name in enumerate(rows[0])}


@pytest.mark.parametrize("ident", ["IPMC_native", "IPMC3"])
def test_fmusim_runs_the_native_plant_with_fmpys_numbers(fmu_dir, tmp_path, ident):
    got = _fmusim(fmu_dir / f"{ident}.fmu", tmp_path / "out.csv")
    ref = simulate_fmu(str(fmu_dir / "IPMC_native.fmu"), stop_time=2.0, output_interval=1e-3, step_size=1e-3,
                       start_values={"V": 0.1714, "R_series": 10.0}, output=["y_tip", "i"])
    n = min(len(got["time"]), len(ref))
    assert n >= 2000 and np.allclose(got["time"][:n], ref["time"][:n], rtol=0, atol=1e-9)
    # fmusim takes h = t_(k+1) - t_k from accumulated times: within the last bits of the exact step (N6)
    assert np.allclose(got["y_tip"][:n], ref["y_tip"][:n], rtol=1e-11, atol=1e-18)
    assert np.allclose(got["i"][:n], ref["i"][:n], rtol=1e-11, atol=1e-18)
    assert got["y_tip"][n - 1] > 1e-4


def test_fmusim_gives_ipmc3_and_ipmc_native_the_same_bits(fmu_dir, tmp_path):
    a = _fmusim(fmu_dir / "IPMC3.fmu", tmp_path / "a.csv")
    b = _fmusim(fmu_dir / "IPMC_native.fmu", tmp_path / "b.csv")
    assert np.array_equal(a["y_tip"], b["y_tip"]) and np.array_equal(a["i"], b["i"])


def _at_the_same_instants(me: dict, cs: np.ndarray, names=("y_tip", "i")) -> dict:
    """ME's error relative to the peak of CS, at each CS instant fmusim recorded (its first row there: the value
    before an event at that instant)."""
    at = np.minimum(np.searchsorted(me["time"], cs["time"] - 1e-9), len(me["time"]) - 1)
    same = np.abs(me["time"][at] - cs["time"]) < 1e-9
    # fmusim records a state event within its closeness tolerance of an output instant in that instant's place
    assert same.mean() > 0.999, same.mean()
    return {n: np.max(np.abs(me[n][at][same] - cs[n][same])) / np.max(np.abs(cs[n])) for n in names}


@pytest.mark.parametrize("ident", ["IPMC_native", "IPMC3"])
def test_fmusim_integrates_the_model_exchange_step_as_the_co_simulation_steps_it(fmu_dir, tmp_path, ident):
    """The 171.4 mV step, 40 s: fmusim's CVode (rtol 1e-10) within 1e-6 of the co-simulation FMU's peak."""
    me = _fmusim(fmu_dir / f"{ident}.fmu", tmp_path / "me.csv", stop=40.0, interface="me",
                 extra=("--start-value", "V", "0.1714"))
    cs = simulate_fmu(str(fmu_dir / f"{ident}.fmu"), fmi_type="CoSimulation", stop_time=40.0, output_interval=1e-3,
                      start_values={"V": 0.1714}, output=["y_tip", "i"])
    errors = _at_the_same_instants(me, cs)
    assert max(errors.values()) < 1e-6, errors
    assert me["y_tip"][-1] == pytest.approx(4.4998e-3, rel=1e-4)


@pytest.mark.slow  # 2000 input events: ~3 s each
@pytest.mark.parametrize("ident", ["IPMC_native", "IPMC3"])
def test_fmusim_integrates_the_model_exchange_sine_as_the_co_simulation_steps_it(fmu_dir, tmp_path, ident):
    """The 150 mV, 0.6 Hz sine held every 10 ms (an input event each), 20 s: within 1e-5 of the peak.  The FMU
    asks for a restart of the integrator at each jump of its right-hand side (N8); fmusim restarts only then."""
    hold, T = 1e-2, 20.0
    tk = np.arange(0.0, T, hold)
    times = np.repeat(np.r_[tk, T], 2)[1:-1]
    volts = np.repeat(0.15 * np.sin(2 * np.pi * 0.6 * tk), 2)
    with open(tmp_path / "in.csv", "w") as fh:
        fh.write('"time","V"\n' + "".join(f"{float(t)!r},{float(v)!r}\n" for t, v in zip(times, volts, strict=True)))
    me = _fmusim(fmu_dir / f"{ident}.fmu", tmp_path / "me.csv", stop=T, interface="me",
                 extra=("--input-file", str(tmp_path / "in.csv")))
    signal = np.array(list(zip(times, volts, strict=True)), dtype=[("time", float), ("V", float)])
    cs = simulate_fmu(str(fmu_dir / f"{ident}.fmu"), fmi_type="CoSimulation", input=signal, stop_time=T,
                      output_interval=1e-3, output=["y_tip", "i"])
    errors = _at_the_same_instants(me, cs)
    assert max(errors.values()) < 1e-5, errors


# every other FMU of the project in fmusim's co-simulation: an input held, the outputs against fmpy's
OTHERS = {"IPMC": ("V", "0.1714", ("y_tip", "i")), "LaserSensor": ("y", "0.002", ("y_meas", "v_out")),
          "VoltageDriver": ("V_cmd", "0.5", ("V",)), "LaserSensor_native": ("y", "0.002", ("y_meas", "v_out")),
          "VoltageDriver_native": ("V_cmd", "0.5", ("V",))}


@pytest.mark.parametrize("ident", sorted(OTHERS))
def test_fmusim_runs_every_other_fmu_with_fmpys_numbers(fmu_dir, tmp_path, ident):
    name, value, outputs = OTHERS[ident]
    got = _fmusim(fmu_dir / f"{ident}.fmu", tmp_path / "out.csv", stop=0.5, variables=outputs,
                  extra=("--start-value", name, value))
    ref = simulate_fmu(str(fmu_dir / f"{ident}.fmu"), stop_time=0.5, output_interval=1e-3, step_size=1e-3,
                       start_values={name: float(value)}, output=list(outputs))
    n = min(len(got["time"]), len(ref))
    assert n >= 500
    for out in outputs:
        assert np.allclose(got[out][:n], ref[out][:n], rtol=1e-9, atol=1e-15), (out, got[out][:5], ref[out][:5])
    assert any(np.any(got[out][:n] != 0.0) for out in outputs)  # the FMU computed something


def test_fmusim_runs_the_mpc_on_a_closed_loops_measurements_with_the_loops_commands(fmu_dir, tmp_path):
    """IPMC_MPC alone in fmusim, its sine scenario chosen, fed the tip and current it was given in a loop wired by
    hand with IPMC_native in fmpy (a strip's, so the filter follows them; a constant reading with no current is no
    strip's, and the filter, lost, restarts with a warning, on which fmusim stops): it commands what it commanded
    in the loop."""
    from fmpy_loop import run_loop

    # IPMC_MPC and IPMC_native on their defaults, Gauss-Seidel at 1 ms in fmpy (tests/test_hand_wired.py's loop)
    rec, _ = run_loop(str(fmu_dir), "IPMC_native", "gauss-seidel", {"mpc": {"scenario": 2}, "plant": {}}, 1000)
    with open(tmp_path / "in.csv", "w") as fh:
        fh.write('"time","y_meas","i"\n' + "".join(f"{t!r},{y!r},{i!r}\n" for t, y, i in rec[:, :3].tolist()))
    got = _fmusim(fmu_dir / "IPMC_MPC.fmu", tmp_path / "out.csv", stop=1.0, variables=("V_cmd",),
                  extra=("--start-value", "scenario", "2", "--input-file", str(tmp_path / "in.csv")))
    n = min(len(got["time"]) - 1, len(rec))
    assert n >= 999
    # fmusim's row at t + 1 ms holds the command of the step from t
    assert np.allclose(got["V_cmd"][1:n + 1], rec[:n, 3], rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(rec[:, 3])) > 1.0  # the MPC drove the sine, not a held command
