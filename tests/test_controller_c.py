"""The controller as C: its QP solver against qpOASES, IPMC_MPC.fmu against the Python master, the library's example."""
from __future__ import annotations

import ctypes
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Optional

import numpy as np
import pytest
from bench_loop import plant_loop

from ipmc_fmu.controller.compiled import cache
from ipmc_fmu.controller.control.c_controller import CSRC
from ipmc_fmu.controller.cosim.master import Master, SystemDescription
from ipmc_fmu.controller.experiments.closed_loop import bench_system, run
from ipmc_fmu.models.laser_sensor import reading_lag

needs_cc = pytest.mark.skipif(cache.compiler() is None, reason="no C compiler: the C controller cannot be built here")
# IPMC_MPC.fmu's start values on the bench: the reference and the bench's shunt (the FMU's default is the plant's 0)
SCENARIOS = {"sine": ({"scenario": 2, "amplitude": 3e-3, "frequency": 0.6, "R_series": 10.0}, 20.0),
             "step": ({"scenario": 1, "amplitude": 4.5e-3, "R_series": 10.0}, 5.0)}


def _qp_library():
    lib = cache.load_library('#include "ipmcctl_qp.c"\n', "test_qp", "-O2",
                             {n: (CSRC / n).read_text() for n in ("ipmcctl_qp.c", "ipmcctl_qp.h")})
    if lib is None:
        pytest.skip("the QP solver could not be compiled")
    return lib


def _solve(lib, H, g, A, lb, ub, lba, uba):
    P = ctypes.POINTER(ctypes.c_double)
    n, m = len(g), len(lba)
    arrs = [np.asfortranarray(x, dtype=float) for x in (H, g, A if m else np.zeros((1, n)), lb, ub,
                                                         lba if m else np.zeros(1), uba if m else np.zeros(1))]
    z, it = np.zeros(n), ctypes.c_int()
    rc = lib.ipmcctl_qp_solve(n, m, *[a.ctypes.data_as(P) for a in arrs], 1000, z.ctypes.data_as(P), ctypes.byref(it))
    return rc, z


@needs_cc
def test_the_qp_solver_finds_what_qpoases_finds_on_random_problems():
    import casadi as ca

    lib, rng = _qp_library(), np.random.default_rng(11)
    for _ in range(200):
        n, m = int(rng.integers(1, 13)), int(rng.integers(0, 41))
        B = rng.normal(size=(n, n))
        H, g = B @ B.T + 0.05 * np.eye(n), rng.normal(size=n) * 5
        A = rng.normal(size=(m, n))
        lb, ub = -rng.uniform(0.1, 1, n), rng.uniform(0.1, 1, n)
        lba, uba = -rng.uniform(0.1, 1, m), rng.uniform(0.1, 1, m)
        lb[rng.random(n) < 0.2] = -np.inf  # absent sides
        rc, z = _solve(lib, H, g, A, lb, ub, lba, uba)
        qp = ca.conic("q", "qpoases", {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(m, n)},
                      {"printLevel": "none"})
        ref = np.asarray(qp(h=H, g=g, a=A, lbx=lb, ubx=ub, lba=lba, uba=uba)["x"]).ravel()
        assert rc == 0
        assert np.max(np.abs(z - ref)) < 1e-9


@needs_cc
def test_the_qp_solver_reports_an_infeasible_problem_and_a_non_convex_one():
    lib = _qp_library()
    H, g = np.eye(2), np.zeros(2)
    A = np.array([[1.0, 0.0]])
    assert _solve(lib, H, g, A, [-1, -1], [1, 1], [2.0], [3.0])[0] == 1  # x0 >= 2 against x0 <= 1
    assert _solve(lib, -np.eye(2), g, A, [-1, -1], [1, 1], [-1.0], [1.0])[0] == 3


@needs_cc
def test_the_qp_solver_answers_only_qps_that_have_an_answer(fmu_dir, monkeypatch):
    """QPs of a closed loop whose tip runs past the sensor's range (a strip twice as stiff as the model's, half as
    damped, stepped to 9.9 mm with a slow command): every one the solver answers keeps every constraint, and every
    one it calls infeasible is (scipy's HiGHS on the constraints alone); where qpOASES answers, the same answer."""
    from scipy.optimize import linprog

    from ipmc_fmu.controller.control import mpc as mpc_module
    from ipmc_fmu.controller.control.mpc import MPCConfig
    from ipmc_fmu.controller.experiments.closed_loop import RunSettings
    from ipmc_fmu.models import IPMCParams

    lib = _qp_library()  # compiled before the run turns compiling off
    monkeypatch.setenv("IPMC_COMPILE", "0")  # the Python path: its QPs pass through _qp_solver, recorded here
    kept, original = [], mpc_module.MPC._qp_solver

    def recording(self, with_outputs):
        qp = original(self, with_outputs)

        def call(**kw):
            sol = qp(**kw)
            kept.append(({k: np.array(v, dtype=float) for k, v in kw.items()}, qp.stats()["success"],
                         np.asarray(sol["x"], dtype=float).ravel()))
            return sol
        call.stats = qp.stats
        return call
    monkeypatch.setattr(mpc_module.MPC, "_qp_solver", recording)
    p0 = IPMCParams()
    run(fmu_dir, RunSettings(scenario="step", step_height=9.9e-3, duration=3.0, mpc=MPCConfig(du_max=0.01),
                                mismatch={"k_y": 2.0 * p0.k_y, "zeta": 0.4 * p0.zeta}))
    infeasible = 0
    assert len(kept) > 200
    for q, qpoases_ok, ref in kept:
        rc, z = _solve(lib, q["h"], q["g"], q["a"], q["lbx"], q["ubx"], q["lba"], q["uba"])
        assert rc in (0, 1), rc
        if rc == 0:
            ax = q["a"] @ z
            worst = max(np.max(q["lbx"] - z), np.max(z - q["ubx"]), np.max(q["lba"] - ax), np.max(ax - q["uba"]))
            assert worst <= 1e-7, worst
            if qpoases_ok:
                assert np.max(np.abs(z - ref)) <= 1e-6 * max(1.0, np.max(np.abs(ref)))
        else:
            infeasible += 1
            lp = linprog(np.zeros(len(q["g"])), A_ub=np.vstack([q["a"], -q["a"]]), b_ub=np.r_[q["uba"], -q["lba"]],
                         bounds=list(zip(q["lbx"], q["ubx"], strict=True)), method="highs")
            assert lp.status == 2, lp.message  # HiGHS: infeasible too
    assert infeasible > 10  # the loop did reach QPs without an answer


def _closed_loop_with_the_fmu(fmu_dir: Path, start: dict, stop: float, step: float = 1e-3,
                              record: Optional[dict] = None, realistic: bool = False) -> dict:
    """The nominal (or realistic) bench with IPMC_MPC.fmu stepped first in place of the master's controller."""
    d = bench_system(realistic, 1, "native").to_dict()
    d["step_size"] = step
    d["components"].insert(0, {"name": "mpc", "fmu": "IPMC_MPC.fmu", "start": start})
    d["connections"] += [["mpc.V_cmd", "driver.V_cmd"], ["sensor.y_meas", "mpc.y_meas"],
                         ["ipmc.v_shunt", "mpc.v_shunt"]]
    d["controller"] = None
    d["record"].update({"V_mpc": "mpc.V_cmd", "t_sample": "mpc.t_sample", **(record or {})})
    res = Master(SystemDescription.from_dict(d, fmu_dir), fmu_dir).run(stop)
    assert res.error is None, res.error
    return res.columns


@needs_cc
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_the_mpc_fmu_gives_the_python_masters_voltages(fmu_dir, scenario):
    """The same voltage sequence within 1e-9 V on the nominal bench with ideal instruments (the same C inside)."""
    start, stop = SCENARIOS[scenario]
    python = run(fmu_dir, scenario=scenario, controller="mpc", plant="native", duration=stop)
    fmu = _closed_loop_with_the_fmu(fmu_dir, start, stop)
    assert len(fmu["V_mpc"]) == len(python.columns["V_cmd"]) == int(stop * 1000)
    assert np.max(np.abs(fmu["V_mpc"] - python.columns["V_cmd"])) <= 1e-9
    assert np.max(np.abs(fmu["y_tip"] - python.columns["y_tip"])) <= 1e-12
    assert np.unique(fmu["t_sample"]).size == round(stop / 0.01)  # one sample per 10 ms


@needs_cc
@pytest.mark.parametrize("realistic", [False, True], ids=["nominal", "realistic"])
def test_the_mpc_fmu_learns_as_the_python_master_learns(fmu_dir, realistic):
    """learn = 1 on the sine (10 s, six periods, the nominal bench; the realistic one with the sensor's lag given
    as sensor_lag): the same voltages within 1e-9 V as `ipmc control --learn on`, and the same correction (the same
    C layer inside, ipmcctl_step_learning)."""
    python = run(fmu_dir, scenario="sine", controller="mpc", plant="native", duration=10.0, learn=True,
                 realistic=realistic)
    lag = python.summary["learning"]["sensor_lag_s"]
    assert lag == (reading_lag(2e-3, 1e-3) if realistic else 0.0)
    fmu = _closed_loop_with_the_fmu(fmu_dir, {**SCENARIOS["sine"][0], "learn": 1, "sensor_lag": lag}, 10.0,
                                    record={"norm": "mpc.learning_norm"}, realistic=realistic)
    assert len(fmu["V_mpc"]) == len(python.columns["V_cmd"]) == 10000
    assert np.max(np.abs(fmu["V_mpc"] - python.columns["V_cmd"])) <= 1e-9
    norms = python.summary["learning"]["norm_per_period_m"]
    assert len(norms) == 4 and norms[-1] > 0  # periods 2-5 learned from (the first is the start-up's)
    assert fmu["norm"][-1] == pytest.approx(norms[-1], rel=1e-9)
    off = run(fmu_dir, scenario="sine", controller="mpc", plant="native", duration=10.0, realistic=realistic)
    assert np.max(np.abs(off.columns["V_cmd"] - python.columns["V_cmd"])) > 1e-6  # it did move the reference


@needs_cc
@pytest.mark.parametrize("step", [2e-3, 5e-3, 3e-3])
def test_the_mpc_fmu_samples_at_its_sample_time_whatever_the_communication_step(fmu_dir, step):
    cols = _closed_loop_with_the_fmu(fmu_dir, SCENARIOS["sine"][0], 1.0, step)
    # each step's sample time: the first communication point at or after the last multiple of 10 ms
    t0 = np.r_[0.0, cols["time"][:-1]]
    instants = np.ceil(np.arange(0.0, 1.0, 0.01) / step - 1e-9) * step  # where each sample falls
    expected = instants[np.searchsorted(instants, t0 + 1e-12, side="right") - 1]
    assert np.allclose(cols["t_sample"], expected, rtol=0, atol=1e-12)


def test_the_mpc_fmu_refuses_bad_parameters_and_inputs_in_a_child(fmu_dir):
    """Every refusal is fmi2Error with a message that names the value; the host process lives on."""
    script = textwrap.dedent(f"""
        from fmpy import read_model_description, extract
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi1 import FMICallException
        md = read_model_description({str(fmu_dir / "IPMC_MPC.fmu")!r})
        vr = {{v.name: v.valueReference for v in md.modelVariables}}
        where = extract({str(fmu_dir / "IPMC_MPC.fmu")!r})
        for case in ("scenario", "limits", "nan", "delays", "negative delay", "tiny R_series", "frequency",
                     "learn a step", "learn no frequency", "learn a long lag"):
            s = FMU2Slave(guid=md.guid, unzipDirectory=where, modelIdentifier="IPMC_MPC", instanceName="x")
            s.instantiate(loggingOn=True)
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            try:
                if case == "scenario":
                    s.setInteger([vr["scenario"]], [7])
                if case == "limits":
                    s.setReal([vr["du_max"]], [-1.0])
                if case == "delays":
                    s.setReal([vr["delay_u"], vr["delay_y"]], [0.008, 0.005])
                if case == "negative delay":
                    s.setReal([vr["delay_i"]], [-1e-3])
                if case == "tiny R_series":
                    s.setReal([vr["R_series"]], [5e-324])
                if case == "frequency":
                    s.setReal([vr["frequency"]], [1e308])
                if case.startswith("learn"):
                    s.setInteger([vr["learn"], vr["scenario"]], [1, 1 if case == "learn a step" else 2])
                if case == "learn no frequency":
                    s.setReal([vr["frequency"]], [0.0])
                if case == "learn a long lag":
                    s.setReal([vr["sensor_lag"]], [1.0])
                s.exitInitializationMode()
                if case == "nan":
                    s.setReal([vr["y_meas"]], [float("nan")])
                print("NOT REFUSED", case)
            except FMICallException:
                print("REFUSED", case, flush=True)
            s.freeInstance()
        print("ALIVE")
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    out = r.stdout  # fmpy's default logger prints the FMU's messages
    assert "REFUSED scenario" in out and "parameter scenario = 7 is outside the allowed range [0, 2]" in out
    assert "REFUSED limits" in out and "du_max = -1 V" in out
    assert "REFUSED nan" in out and "y_meas = nan is not finite" in out
    assert "REFUSED delays" in out and "delay_u + delay_y = 0.013 s" in out and "Ts = 0.01 s" in out
    assert "REFUSED negative delay" in out and "delay_i = -0.001" in out
    assert "REFUSED tiny R_series" in out and "R_series = 4.94066e-324 Ohm: must be 0" in out
    assert "REFUSED frequency" in out and "parameter frequency = 1e+308 Hz is outside the allowed range" in out
    assert "REFUSED learn a step" in out and "learn = 1 learns a periodic reference" in out and "scenario = 1" in out
    assert "REFUSED learn no frequency" in out and "frequency = 0 Hz" in out
    assert "REFUSED learn a long lag" in out and "sensor_lag = 1 s" in out and "(0.416667 s)" in out
    assert "NOT REFUSED" not in r.stdout and r.stdout.strip().endswith("ALIVE")


CLOCK_CHILD = textwrap.dedent("""
    import json, sys
    from fmpy import read_model_description, extract, simulate_fmu
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi1 import FMICallException
    fmu = sys.argv[1]
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu), modelIdentifier="IPMC_MPC", instanceName="x")
    s.instantiate(loggingOn=True)  # fmpy's logger prints the FMU's messages
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    out = {}
    try:
        s.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.02)
        out["long_step"] = "OK"
    except FMICallException as e:
        out["long_step"] = e.status
    out["solves_after_refusal"] = s.getInteger([vr["solves"]])[0]
    t, h, steps = 0.0, 1e-3, 120000  # a host that adds up its time: t += h, 120 s
    for _ in range(steps):
        s.setReal([vr["y_meas"]], [1e-3])
        s.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        t += h
    out["solves"] = s.getInteger([vr["solves"]])[0]
    s.terminate()
    s.freeInstance()
    r = simulate_fmu(fmu, output=["solves", "t_sample"])  # its DefaultExperiment, fmpy's defaults
    out["default_solves"], out["default_stop"] = float(r["solves"][-1]), float(r["time"][-1])
    out["default_step"] = float(r["time"][1] - r["time"][0])
    print(json.dumps(out))
""")


@pytest.mark.slow  # 120000 steps through fmpy
def test_the_mpc_fmu_refuses_a_step_longer_than_ts_and_takes_every_sample_of_a_summing_host_clock(fmu_dir):
    """A communication step longer than Ts is fmi2Error naming both (nothing sampled; the instance goes on); a host
    that adds up its time (t += 1 ms over 120 s, off the sample instants by its round-off) gets all 12000 samples;
    `fmpy simulate` on the FMU's DefaultExperiment steps by Ts and samples every one."""
    import json

    r = subprocess.run([sys.executable, "-c", CLOCK_CHILD, str(fmu_dir / "IPMC_MPC.fmu")], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["long_step"] == 3, out  # fmi2Error
    assert "0.02 s is longer than IPMC_MPC's sample time Ts = 0.01 s" in r.stdout, r.stdout[-2000:]
    assert out["solves_after_refusal"] == 0.0
    assert out["solves"] == 12000, out
    assert out["default_step"] == pytest.approx(0.01) and out["default_stop"] == pytest.approx(10.0), out
    assert out["default_solves"] == 1000, out


def test_the_mpc_fmu_validates_and_declares_its_units(fmu_dir):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu_dir / "IPMC_MPC.fmu")) == []
    md = read_model_description(str(fmu_dir / "IPMC_MPC.fmu"))
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["y_meas"] == "m" and units["V_cmd"] == "V" and units["v_shunt"] == "V" and units["Ts"] == "s"
    assert "samples at Ts whatever the communication step" in md.description


@pytest.mark.slow  # compiles the large generated C several times (~40 s cold)
@needs_cc
def test_the_library_example_closes_the_loop_with_cc_alone(fmu_dir, tmp_path):
    """dist/ipmc_controller/ and the native plant's sources: the README's one cc line builds it; it tracks the sine."""
    import zipfile

    lib = fmu_dir / "ipmc_controller"
    with zipfile.ZipFile(fmu_dir / "IPMC_native.fmu") as z:
        for name in z.namelist():
            if name.startswith("sources/"):
                z.extract(name, tmp_path / "plant")
    src = [str(lib / n) for n in ("example_closed_loop.c", "ipmc_controller.c", "ipmcctl_qp.c", "ipmcctl_generated.c")]
    plant = tmp_path / "plant" / "sources"
    exe = tmp_path / "example"
    subprocess.run([cache.compiler(), "-O2", "-std=c99", "-Werror=implicit-function-declaration",
                    "-DCASADI_SYMBOL_EXPORT=", f"-I{lib}", f"-I{plant}", "-o",
                    str(exe), *src, str(plant / "ipmcn_model.c"), str(plant / "ipmcn_setup.c"), "-lm"], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=120, env={}).stdout.split()
    rms = float(out[out.index("rms_um") + 1])
    python = run(fmu_dir, scenario="sine", controller="mpc", plant="native").summary["rms_error_m"] * 1e6
    # the same controller on the same plant code; the bench adds the DAC's 24-bit quantiser
    assert rms < 5.0 and abs(rms - python) < 0.2 * python
    assert out[out.index("failures") + 1] == "0"


@needs_cc
def test_the_c_controller_and_the_python_classes_compensate_the_same_loop_delays(monkeypatch):
    """With the Jacobi bench's delays the C library and the Python path give one voltage sequence, and the
    compensation tracks the delayed loop as tightly as the undelayed one; uncompensated it tracks far worse."""
    from ipmc_fmu.controller.control import controllers, scenarios
    from ipmc_fmu.controller.control.estimator import LoopDelays
    from ipmc_fmu.controller.control.mpc import MPCConfig
    from ipmc_fmu.models.experiments import R_SHUNT
    from ipmc_fmu.models.parameters import IPMCParams

    p, ref = IPMCParams(R_series=R_SHUNT), scenarios.sine().reference
    delays = LoopDelays(y=1e-3, i=0.0, u=2e-3)
    c_ctl = controllers.MPCController(p, ref, MPCConfig(V_max=p.V_max), delays=delays)
    assert c_ctl.c is not None
    u_c, rms_c = plant_loop(c_ctl, p, 300)
    monkeypatch.setattr(controllers, "enabled", lambda: False)
    py_ctl = controllers.MPCController(p, ref, MPCConfig(V_max=p.V_max), delays=delays)
    assert py_ctl.c is None
    u_py, rms_py = plant_loop(py_ctl, p, 300)
    assert np.max(np.abs(u_c - u_py)) <= 1e-9
    plain, rms_plain = plant_loop(controllers.MPCController(p, ref, MPCConfig(V_max=p.V_max)), p, 300)
    undelayed = plant_loop(controllers.MPCController(p, ref, MPCConfig(V_max=p.V_max)), p, 300, 0, 0)[1]
    print(f"RMS after 1 s: compensated {rms_c * 1e6:.3f} um, uncompensated {rms_plain * 1e6:.3f} um, "
          f"no delay {undelayed * 1e6:.3f} um")
    assert abs(rms_c - undelayed) < 0.1e-6
    assert rms_plain > 3 * rms_c


@pytest.mark.slow  # twelve 2 s loops, four in Python
@needs_cc
@pytest.mark.parametrize("reading,value", [("y_meas", 1e3), ("v_shunt", 1e3), ("y_meas", 0.05)])
def test_an_absurd_reading_is_set_aside_and_the_loop_tracks_on_in_c_and_in_python(monkeypatch, reading, value):
    """50 ms of y_meas = 1 km or 5 cm, or v_shunt = 1 kV, mid-sine: the C library and the Python path set the five
    samples aside (five solver failures, no filter restart), and from the sample after it the voltages are those
    of the run without the fault, in both (the same voltages, C and Python)."""
    from ipmc_fmu.controller.control import controllers, scenarios
    from ipmc_fmu.controller.control.mpc import MPCConfig
    from ipmc_fmu.models.experiments import R_SHUNT
    from ipmc_fmu.models.parameters import IPMCParams

    def fault(t, readings):
        return {**readings, reading: value} if 1.0 <= t < 1.05 - 1e-9 else readings

    p, ref = IPMCParams(R_series=R_SHUNT), scenarios.sine().reference
    runs = {}
    for path in ("c", "python"):
        if path == "python":
            monkeypatch.setattr(controllers, "enabled", lambda: False)
        for label, f in (("clean", None), ("fault", fault)):
            ctl = controllers.MPCController(p, ref, MPCConfig(V_max=p.V_max))
            assert (ctl.c is not None) == (path == "c")
            runs[path, label] = (plant_loop(ctl, p, 200, 0, 0, f)[0], ctl.summary())
    for path in ("c", "python"):
        (clean, s0), (faulty, s1) = runs[path, "clean"], runs[path, "fault"]
        assert s0["solver_failures"] == 0 and s1["solver_failures"] == 5 and s1["filter_restarts"] == 0, (path, s1)
        assert np.array_equal(clean[:100], faulty[:100])  # before the fault
        assert np.max(np.abs(faulty[105:] - clean[105:])) < 1e-3, path  # from the first sample after: 0.1 mV
    assert np.max(np.abs(runs["c", "fault"][0] - runs["python", "fault"][0])) <= 1e-6


LOOP_CHILD = textwrap.dedent("""
    import json, sys
    from fmpy import read_model_description, extract
    from fmpy.fmi2 import FMU2Slave
    dist, reading, value = sys.argv[1], sys.argv[2], float(sys.argv[3])
    def open_(name, start):
        path = dist + "/" + name + ".fmu"
        md = read_model_description(path)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=name, instanceName=name)
        s.instantiate(loggingOn=True)  # fmpy's logger prints the FMU's messages
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        for k, v in start.items():
            (s.setInteger if isinstance(v, int) else s.setReal)([vr[k]], [v])
        s.exitInitializationMode()
        return s, vr
    mpc, mv = open_("IPMC_MPC", {"scenario": 2, "R_series": 10.0})  # the bench's shunt, on both
    plant, pv = open_("IPMC_native", {"R_series": 10.0})
    y, vs, volts = 0.0, 0.0, []
    for k in range(2000):  # Gauss-Seidel at 1 ms: the controller, then the plant
        t = k * 1e-3
        read = {"y_meas": y, "v_shunt": vs}
        if reading in read and 1.0 <= t < 1.05 - 1e-9:
            read[reading] = value
        mpc.setReal([mv["y_meas"], mv["v_shunt"]], [read["y_meas"], read["v_shunt"]])
        mpc.doStep(t, 1e-3)
        V = mpc.getReal([mv["V_cmd"]])[0]
        volts.append(V)
        plant.setReal([pv["V"]], [V])
        plant.doStep(t, 1e-3)
        y, vs = plant.getReal([pv["y_tip"], pv["v_shunt"]])
    print(json.dumps({"V": volts, "failures": mpc.getInteger([mv["solver_failures"]])[0]}))
""")


@pytest.mark.slow  # three fmpy loops of 2000 steps
def test_the_mpc_fmu_sets_an_absurd_reading_aside_says_so_once_and_tracks_on(fmu_dir):
    """IPMC_MPC.fmu wired by hand to IPMC_native.fmu: 50 ms of y_meas = 1 km or v_shunt = 1 kV cost five solver
    failures and one warning, and from the sample after them the voltages are those of the clean run."""
    import json

    runs = {}
    for reading, value in (("none", 0.0), ("y_meas", 1e3), ("v_shunt", 1e3)):
        r = subprocess.run([sys.executable, "-c", LOOP_CHILD, str(fmu_dir), reading, repr(value)],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
        out = json.loads(r.stdout.strip().splitlines()[-1])
        runs[reading, value] = (np.array(out["V"]), out["failures"], r.stdout.count("set aside while it lasts"))
    clean = runs["none", 0.0][0]
    assert runs["none", 0.0][1:] == (0, 0)
    for key in (("y_meas", 1e3), ("v_shunt", 1e3)):
        volts, failures, warnings = runs[key]
        assert failures == 5 and warnings == 1, (key, failures, warnings)
        assert np.max(np.abs(volts[1050:] - clean[1050:])) < 1e-3, key


def test_loop_delays_out_of_range_are_refused_with_the_limit():
    from ipmc_fmu.controller.control.estimator import LoopDelays

    with pytest.raises(ValueError, match="u \\+ y = 0.012 s must not exceed the sample time Ts = 0.01 s"):
        LoopDelays(y=0.004, u=0.008).validated(0.01)
    with pytest.raises(ValueError, match="loop delay i = nan s must be a finite number >= 0"):
        LoopDelays(i=float("nan")).validated(0.01)


@needs_cc
@pytest.mark.parametrize("learn", [False, True], ids=["plain", "learning"])
def test_the_c_master_of_the_benchmark_closes_the_loop_and_tracks(fmu_dir, learn):
    """benchmarks/bench_controller.py as the README runs it, shortened: its C master steps IPMC_MPC.fmu and the
    native bench for 5 s of the sine without a refused step, and tracks within 1 um (0.27 um in 60 s)."""
    import re

    root = Path(__file__).resolve().parent.parent
    r = subprocess.run([sys.executable, str(root / "benchmarks" / "bench_controller.py"), "--dist", str(fmu_dir),
                        "--seconds", "5", "--repeats", "1"] + (["--learn"] if learn else []),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    rms = float(re.search(r"tracking RMS ([0-9.]+) um", r.stdout).group(1))
    assert 0 < rms < 1.0, r.stdout
