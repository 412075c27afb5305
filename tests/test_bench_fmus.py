"""LaserSensor.fmu, VoltageDriver.fmu and the open-loop bench SSP."""
from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hosts import (
    SSP_HOST_MODULES,
    c_host,
    libcosim_last,
    omsimulator,
    omsimulator_run,
    run_c_host,
    ssp_host_missing,
    unpack,
)

from ipmc_fmu.controller.cosim.fmu_instance import FMUError, FMUInstance
from ipmc_fmu.models.laser_sensor import LaserSensor, SensorParams, reading_lag
from ipmc_fmu.models.voltage_driver import DriverParams, VoltageDriver, waveform

ROOT = Path(__file__).resolve().parent.parent


def drive(slave: FMUInstance, inp: str, values, dt: float, outs) -> np.ndarray:
    vr_in, vr_out = slave.vr([inp]), slave.vr(outs)
    rows = []
    for v in values:
        slave.set_real_vr(vr_in, [float(v)])
        slave.step(dt)
        rows.append(slave.get_real_vr(vr_out))
    return np.array(rows)


def _instances(fmu: Path, prefix: str):
    """Fixture body: a factory of initialised instances, all closed afterwards."""
    made = []

    def make(**params):
        s = FMUInstance(fmu, f"{prefix}{len(made)}")
        s.initialize(start_values=params)
        made.append(s)
        return s
    yield make
    for s in made:
        s.close()


@pytest.fixture
def sensor(fmu_dir):
    yield from _instances(fmu_dir / "LaserSensor.fmu", "sensor")


@pytest.fixture
def driver(fmu_dir):
    yield from _instances(fmu_dir / "VoltageDriver.fmu", "driver")


def test_bench_fmus_validate(fmu_dir):
    from fmpy.validation import validate_fmu

    for name in ("LaserSensor", "VoltageDriver"):
        assert validate_fmu(str(fmu_dir / f"{name}.fmu")) == []
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
            assert "documentation/index.html" in z.namelist()
            root = ET.fromstring(z.read("modelDescription.xml"))
        assert root.find("CoSimulation").get("canSerializeFMUstate") == "true"


def test_sensor_lag_reaches_90_percent_after_the_response_time(sensor):
    s = sensor()
    dt = 1e-5
    y = drive(s, "y", np.full(600, 1e-3), dt, ["y_meas"])[:, 0]
    t90 = (np.argmax(y >= 0.9e-3 - 5e-6) + 1) * dt  # first reading at 90 % (to the 10 um resolution)
    assert t90 == pytest.approx(2e-3, abs=0.1e-3)
    assert y[-1] == pytest.approx(1e-3, abs=10e-6)


def test_the_readings_delay_behind_a_slow_input_is_reading_lag(sensor):
    """Stepped at 1 ms on the input of each step's end (a Gauss-Seidel master), the 2 ms sensor's reading of a 0.6 Hz
    sine is reading_lag(2e-3, 1e-3) = 0.462 ms late, measured from its phase (not tau = 0.869 ms, the continuous
    lag's): what the learning layer takes out of the error (controller.control.learning)."""
    s, h, w = sensor(resolution=0.0), 1e-3, 2 * math.pi * 0.6
    t = np.arange(1, 5001) * h  # the end of each step, where its reading belongs
    y = drive(s, "y", 1e-3 * np.sin(w * t), h, ["y_meas"])[:, 0]
    m = t >= 1 / 0.6  # after a period: the start-up's transient gone
    delay = -np.angle(np.mean(y[m] * np.exp(-1j * w * t[m])) / np.mean(np.sin(w * t[m]) * np.exp(-1j * w * t[m]))) / w
    assert delay == pytest.approx(reading_lag(2e-3, h), rel=0.01)
    assert reading_lag(2e-3, h) == pytest.approx(0.462e-3, abs=1e-6)
    assert reading_lag(2e-3, 1e-9) == pytest.approx(2e-3 / math.log(10), rel=1e-5)  # the continuous lag's tau
    assert reading_lag(2e-3, h, response_model=2) == 2e-3 and reading_lag(0.0, h) == 0.0


def test_sensor_dead_time_delays_by_the_response_time(sensor):
    s = sensor(response_model=2)
    dt = 1e-4
    y = drive(s, "y", np.full(40, 1e-3), dt, ["y_meas"])[:, 0]
    first = (np.argmax(y > 0) + 1) * dt
    assert first == pytest.approx(2e-3 + dt, abs=1e-9 + dt)  # the input reaches the output 2 ms later
    assert np.all(y[: int(round(2e-3 / dt)) - 1] == 0.0)


def test_sensor_quantises_to_10_um_and_scales_to_4_V(sensor):
    s = sensor(response_time=0.0)
    ramp = np.linspace(-1e-3, 1e-3, 2001)
    out = drive(s, "y", ramp, 1e-3, ["y_meas", "v_out"])
    steps = np.unique(np.round(np.diff(out[:, 0]), 12))
    assert set(steps) <= {0.0, 1e-5}
    assert np.max(np.abs(out[:, 0] - ramp)) <= 5e-6 + 1e-12
    assert np.allclose(out[:, 1], out[:, 0] * 4.0 / 10e-3)


def test_sensor_saturates_and_flags_outside_the_range(sensor):
    s = sensor(response_time=0.0)
    for y, expect, ok in ((9e-3, 9e-3, True), (12e-3, 10e-3, False), (-15e-3, -10e-3, False)):
        s.set({"y": y})
        s.step(1e-3)
        assert s.get(["y_meas"])[0] == pytest.approx(expect)
        assert s.get_bool(["in_range"]) == [ok]
        assert abs(s.get(["v_out"])[0]) <= 4.0 + 1e-12


def test_sensor_noise_is_reproducible_by_seed(sensor):
    def record(seed):
        return drive(sensor(noise_sigma=5e-6, seed=seed), "y", np.full(300, 2e-3), 1e-3, ["y_meas"])[:, 0]
    a, b, c = record(7), record(7), record(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.std(a[50:]) == pytest.approx(5e-6, rel=0.3)


def test_sensor_state_restore_continues_the_noise_exactly(sensor):
    s = sensor(noise_sigma=5e-6, seed=3)
    drive(s, "y", np.full(50, 1e-3), 1e-3, ["y_meas"])
    st = s.get_state()
    a = drive(s, "y", np.full(50, 2e-3), 1e-3, ["y_meas"])
    s.set_state(s.deserialize(s.serialize(st), st[1]))
    b = drive(s, "y", np.full(50, 2e-3), 1e-3, ["y_meas"])
    assert np.array_equal(a, b)


def test_sensor_rejects_bad_parameters(fmu_dir):
    s = FMUInstance(fmu_dir / "LaserSensor.fmu", "bad")
    with pytest.raises(FMUError, match="response_model = 5 is outside the allowed range"):
        s.initialize(start_values={"response_model": 5})
    s.close()


def test_driver_saturates_slews_and_quantises(driver):
    d = driver(V_sat=1.0, slew_rate=100.0)
    out = drive(d, "V_cmd", np.full(30, 5.0), 1e-3, ["V"])[:, 0]
    assert np.allclose(np.diff(out[:12]), 0.1, atol=1e-9) or out[0] == pytest.approx(0.1)  # 100 V/s * 1 ms
    assert out[-1] == pytest.approx(1.0, abs=20.0 / 2**16)  # saturated at V_sat
    q = driver(bits=8, dac_range=1.0)
    vals = drive(q, "V_cmd", np.linspace(-0.5, 0.5, 400), 1e-3, ["V"])[:, 0]
    lsb = 2.0 / 2**8
    assert np.allclose(vals / lsb, np.round(vals / lsb), atol=1e-9)
    assert len(np.unique(np.round(vals, 12))) < 140  # 0.5 V / lsb = 64 codes each side


def test_driver_zero_order_hold_at_the_update_rate(driver):
    d = driver(update_rate=100.0)  # 10 ms
    out = drive(d, "V_cmd", np.linspace(0, 1, 50), 1e-3, ["V"])[:, 0]
    changes = np.nonzero(np.diff(out))[0] + 1
    assert np.all(np.diff(changes) == 10)


@pytest.mark.parametrize("mode,amplitude,frequency,offset", [(2, 0.15, 0.6, 0.0), (3, 0.2, 2.0, 0.05)])
def test_driver_waveforms_have_the_configured_amplitude_and_frequency(driver, mode, amplitude, frequency, offset):
    d = driver(mode=mode, amplitude=amplitude, frequency=frequency, offset=offset)
    dt = 1e-3
    v = drive(d, "V_cmd", np.zeros(10000), dt, ["V"])[:, 0]
    lsb = 20.0 / 2**16
    assert (v.max() - v.min()) / 2 == pytest.approx(amplitude, abs=lsb)
    assert (v.max() + v.min()) / 2 == pytest.approx(offset, abs=lsb)
    spectrum = np.abs(np.fft.rfft(v - v.mean()))
    f_peak = np.fft.rfftfreq(len(v), dt)[np.argmax(spectrum)]
    assert f_peak == pytest.approx(frequency, abs=1 / (len(v) * dt))


def test_driver_step_waveform_starts_at_start_time(driver):
    d = driver(mode=1, amplitude=0.1714, start_time=0.005)
    v = drive(d, "V_cmd", np.zeros(10), 1e-3, ["V"])[:, 0]
    assert np.all(v[:4] == 0.0) and v[-1] == pytest.approx(0.1714, abs=20.0 / 2**16)


@pytest.mark.parametrize("name,inp,value,out", [("LaserSensor", "y", 3.3e-3, "y_meas"),
                                                ("VoltageDriver", "V_cmd", 0.5, "V")])
def test_bench_fmus_run_in_the_c_host_and_libcosim(fmu_dir, tmp_path, name, inp, value, out):
    fmu = fmu_dir / f"{name}.fmu"
    guid, vrs = unpack(fmu, tmp_path / "fmu")
    last = run_c_host(c_host(tmp_path), tmp_path / "fmu", name, guid, vrs[inp], value, 1e-3, 100, [vrs[out]])[-1, 1]
    model = LaserSensor(SensorParams()) if name == "LaserSensor" else VoltageDriver(DriverParams())
    ref = [model.step(value, 1e-3) for _ in range(100)][-1]
    assert last == pytest.approx(ref[0] if name == "LaserSensor" else ref, rel=1e-12)
    assert libcosim_last(fmu, vrs[inp], value, [vrs[out]], 0.1)[0] == pytest.approx(last, rel=1e-12)


@pytest.mark.slow
def test_ssp_runs_both_thesis_experiments(fmu_dir):
    from ipmc_fmu.controller.experiments.open_loop import simulate

    ssp = fmu_dir / "OpenLoopBench.ssp"
    step = simulate(ssp, "step")
    assert step["time"][-1] >= 40.0 - 1e-3 - 1e-9  # fmpy steps while t < stop_time
    assert step["sensor.y_meas"][-1] == pytest.approx(4.5e-3, abs=20e-6)  # the sensor reads about 4.5 mm
    assert step["driver.V"][-1] == pytest.approx(0.1714, abs=20.0 / 2**16)
    sine = simulate(fmu_dir / "OpenLoopBench_sine.ssp", "sine")
    late = sine["time"] > 10
    V = sine["driver.V"][late]
    assert (V.max() - V.min()) / 2 == pytest.approx(0.150, abs=1e-3)
    y = sine["ipmc.y_tip"][late]
    assert 0.2e-3 < (y.max() - y.min()) / 2 < 0.5e-3  # the model's amplitude (docs/model.md: vs 3 mm measured)


def test_ipmc_simulate_writes_csv_and_png_matching_the_ssp(fmu_dir, tmp_path):
    from ipmc_fmu.controller.cli.main import main
    from ipmc_fmu.controller.experiments.open_loop import simulate
    from ipmc_fmu.controller.reporting.results import read_csv

    assert main(["--dist", str(fmu_dir), "simulate", "--bench", "step", "--duration", "2", "--out",
                 str(tmp_path)]) == 0
    cols = read_csv(tmp_path / "results.csv")
    assert (tmp_path / "bench.png").stat().st_size > 10000
    ref = simulate(fmu_dir / "OpenLoopBench.ssp", "step", stop_time=2.0)
    assert np.array_equal(cols["y_meas"], ref["sensor.y_meas"])
    assert np.array_equal(cols["i"], ref["ipmc.i"])
    assert {"time", "y_tip", "y_meas", "V", "i"} <= set(cols)


def test_driver_state_restore_is_exact_and_bad_parameters_are_named(driver, fmu_dir):
    d = driver(mode=2, amplitude=0.3, frequency=2.0, slew_rate=50.0)
    drive(d, "V_cmd", np.zeros(77), 1e-3, ["V"])
    st = d.get_state()
    a = drive(d, "V_cmd", np.zeros(200), 1e-3, ["V"])
    d.set_state(d.deserialize(d.serialize(st), st[1]))
    assert np.array_equal(a, drive(d, "V_cmd", np.zeros(200), 1e-3, ["V"]))
    bad = FMUInstance(fmu_dir / "VoltageDriver.fmu", "bad")
    with pytest.raises(FMUError, match="bits = 40 is outside the allowed range"):
        bad.initialize(start_values={"bits": 40})
    with pytest.raises(FMUError, match="not finite"):
        bad.set({"V_cmd": float("inf")})
    bad.close()


@pytest.mark.parametrize("name,inp,starts", [
    ("LaserSensor", "y", [{"noise_sigma": 5e-6, "seed": k} for k in range(4)]),
    ("VoltageDriver", "V_cmd", [{"slew_rate": 10.0 * (k + 1)} for k in range(4)]),
])
def test_several_bench_instances_in_one_process_stay_independent(fmu_dir, name, inp, starts):
    out = "y_meas" if name == "LaserSensor" else "V"
    signal = np.linspace(0, 2e-3 if name == "LaserSensor" else 1.0, 100)
    alone = []
    for k, st in enumerate(starts):
        s = FMUInstance(fmu_dir / f"{name}.fmu", f"alone{k}")
        s.initialize(start_values=st)
        alone.append(drive(s, inp, signal, 1e-3, [out]))
        s.close()
    together = [FMUInstance(fmu_dir / f"{name}.fmu", f"t{k}") for k in range(len(starts))]
    for s, st in zip(together, starts, strict=True):
        s.initialize(start_values=st)
    res = [np.empty((len(signal), 1)) for _ in together]
    for j, v in enumerate(signal):
        for k, s in enumerate(together):
            res[k][j] = drive(s, inp, [v], 1e-3, [out])[0]
    for s in together:
        s.close()
    for a, b in zip(alone, res, strict=True):
        assert np.array_equal(a, b)
    assert len({float(r[-1, 0]) for r in res}) > 1


@pytest.mark.parametrize("mode", [1, 2, 3])
def test_a_huge_driver_step_ends_in_bounded_time_with_the_same_output(fmu_dir, mode):
    from timing import fastest, timed

    start = {"mode": mode, "amplitude": 0.15, "frequency": 0.6, "slew_rate": 5e6}

    def trial():
        s = FMUInstance(fmu_dir / "VoltageDriver.fmu", "huge")
        s.initialize(start_values=start)
        elapsed, _ = timed(lambda: s.step(1e7 + 0.25))  # 1e11 DAC updates at 10 kS/s
        out = s.get(["V"])[0]
        s.close()
        return elapsed, out

    elapsed, huge = fastest(trial)
    assert elapsed < 0.05, elapsed
    # independent of the stepping: with a 5 V/us slew the output is the last update's quantised waveform value
    p = DriverParams(**start)
    t_end = 1e7 + 0.25
    last = math.ceil((t_end - 1e-12 * t_end) * p.update_rate) - 1
    lsb = 2 * p.dac_range / 2**p.bits
    assert huge == pytest.approx(round(waveform(p, last / p.update_rate, 0.0) / lsb) * lsb, abs=1e-12)


SSP_HOSTS = textwrap.dedent("""
    import json, sys
    ssp, host, T = sys.argv[1], sys.argv[2], 2.0
    if host == "fmpy":  # as shipped: no parameter_set argument
        from fmpy.ssp.simulation import simulate_ssp
        r = simulate_ssp(ssp, stop_time=T, step_size=1e-3)
        out = [float(r["driver.V"][-1]), float(r["ipmc.y_tip"][-1]), float(r["sensor.y_meas"][-1])]
    elif host == "ecospy":
        from ecospy import EcosSimulation
        with EcosSimulation(step_size=1e-3, ssp_path=ssp) as sim:
            sim.init()
            sim.step_until(T)
            out = [sim.get_real("driver::V"), sim.get_real("ipmc::y_tip"), sim.get_real("sensor::y_meas")]
    else:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimObserver import CosimObserver
        ex = CosimExecution.from_ssp_file(ssp_path=ssp, step_size=int(1e6))
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        ex.simulate_until(target_time=int(T * 1e9))
        idx = {s.name.decode(): s.index for s in ex.slave_infos()}
        def last(comp, name):
            ref = {v.name.decode(): v.reference for v in ex.slave_variables(idx[comp])}[name]
            return obs.last_real_values(idx[comp], [ref])[0]
        out = [last("driver", "V"), last("ipmc", "y_tip"), last("sensor", "y_meas")]
    print("RESULT", json.dumps(out))
""")


@pytest.mark.slow
@pytest.mark.parametrize("experiment", ["step", "sine"])
def test_the_shipped_ssps_run_their_experiment_unchanged_in_fmpy_libcosim_and_ecos(fmu_dir, experiment):
    """No host is told a parameter: each SSP's driver starts in its experiment (fmpy.ssp ignores bindings)."""
    from ipmc_fmu.fmu_src.build.ssp import SSP_FILES
    from ipmc_fmu.models.experiments import EXPERIMENTS

    ssp = fmu_dir / SSP_FILES[experiment]
    results = {}
    for host in SSP_HOST_MODULES:
        reason = ssp_host_missing(host)
        if reason:  # .ci/run installs them all
            print(f"SKIPPED host {host}: {reason}")
            continue
        r = subprocess.run([sys.executable, "-c", SSP_HOSTS, str(ssp), host], capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0, (host, r.stderr[-3000:])
        results[host] = json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT"))[7:])
    assert "fmpy" in results and len(results) >= 2, results
    if {"libcosimpy", "ecospy"} <= set(results):  # the two C++ masters step alike
        assert results["libcosimpy"] == pytest.approx(results["ecospy"], rel=1e-9)
    p = {k.split(".", 1)[1]: v for k, (_, v) in EXPERIMENTS[experiment]["parameters"].items()}
    want_V = p["amplitude"] * (1.0 if experiment == "step" else math.sin(2 * math.pi * p["frequency"] * 2.0))
    for host, (V, y_tip, y_meas) in results.items():
        assert V == pytest.approx(want_V, abs=2e-3), (host, V)  # the DAC's 16-bit steps and a 1 ms lag
        assert abs(y_tip) > (1e-3 if experiment == "step" else 1e-4), (host, y_tip)  # not the zeros of before
        # fmpy.ssp steps Jacobi-style and records at the step's start: a few ms of lag (<= 3 ms x |dy/dt|)
        assert y_tip == pytest.approx(results["fmpy"][1], abs=4e-6), (host, results)
        assert y_meas == pytest.approx(y_tip, abs=20e-6), (host, y_meas)


@pytest.mark.slow
@pytest.mark.parametrize("experiment", ["step", "sine"])
def test_the_shipped_ssps_run_as_shipped_in_omsimulator_to_their_stop_time(fmu_dir, experiment, tmp_path):
    """OpenModelica's co-simulation engine: the SSP imported as it is (a Lua script sets no parameter, no time)."""
    from ipmc_fmu.fmu_src.build.ssp import SSP_FILES
    from ipmc_fmu.models.experiments import EXPERIMENTS

    exe = omsimulator()
    if not exe:
        pytest.skip("OMSimulator is not installed (build v2.1.3 from source, or set IPMC_OMSIMULATOR)")
    head, table = omsimulator_run(exe, fmu_dir / SSP_FILES[experiment], tmp_path)
    col = {name: head.index(name) for name in ("ipmc.y_tip", "driver.V")}
    assert table[-1, 0] == pytest.approx(EXPERIMENTS[experiment]["stop_time"], abs=1e-9)  # the SSD's stop time
    at2 = table[np.argmin(np.abs(table[:, 0] - 2.0))]
    fmpy_run = subprocess.run([sys.executable, "-c", SSP_HOSTS, str(fmu_dir / SSP_FILES[experiment]), "fmpy"],
                              capture_output=True, text=True, timeout=600)
    V, y_tip, _ = json.loads(next(ln for ln in fmpy_run.stdout.splitlines() if ln.startswith("RESULT"))[7:])
    assert at2[col["driver.V"]] == pytest.approx(V, abs=2e-3)
    assert at2[col["ipmc.y_tip"]] == pytest.approx(y_tip, abs=4e-6)  # as the other hosts (Jacobi lag)
