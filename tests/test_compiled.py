"""The compiled hot paths (C master loop, generated EKF and MPC iteration) against their Python paths."""
from __future__ import annotations

import numpy as np
import pytest

from ipmc_fmu.controller.compiled import cache
from ipmc_fmu.controller.control import scenarios
from ipmc_fmu.controller.control.compiled_functions import CompiledFunction, InterpretedFunction, compile_functions
from ipmc_fmu.controller.control.estimator import EKF
from ipmc_fmu.controller.control.mpc import MPC, Y_SCALE, MPCConfig, _spd_solve
from ipmc_fmu.controller.control.prediction import augmented, prediction
from ipmc_fmu.controller.cosim import fast_loop
from ipmc_fmu.controller.experiments.closed_loop import R_SHUNT, run
from ipmc_fmu.models.parameters import IPMCParams

needs_cc = pytest.mark.skipif(cache.compiler() is None, reason="no C compiler: only the Python paths exist here")
P = IPMCParams(R_series=R_SHUNT)


@pytest.fixture
def python_paths(monkeypatch):
    """IPMC_COMPILE=0 for what is built inside the test (the loop library is looked up again)."""
    monkeypatch.setenv("IPMC_COMPILE", "0")
    monkeypatch.setattr(fast_loop, "_LIB", [])
    yield
    monkeypatch.setattr(fast_loop, "_LIB", [])


@needs_cc
def test_a_compiler_gives_the_compiled_paths_and_ipmc_compile_0_the_python_ones(monkeypatch):
    mpc = MPC(P, MPCConfig(V_max=P.V_max))
    assert isinstance(mpc.iteration, CompiledFunction)
    assert isinstance(EKF(mpc.model)._fn["ekf_step"], CompiledFunction)
    monkeypatch.setenv("IPMC_COMPILE", "0")
    assert isinstance(MPC(P, MPCConfig(V_max=P.V_max)).iteration, InterpretedFunction)
    assert cache.shared_library("int f(void) { return 1; }", "probe") is None


def test_the_symbolic_cholesky_solves_a_positive_definite_system():
    import casadi as ca

    rng = np.random.default_rng(3)
    A = rng.normal(size=(12, 12))
    H = A @ A.T + 12 * np.eye(12)
    b = rng.normal(size=12)
    Hs, bs = ca.SX.sym("H", 12, 12), ca.SX.sym("b", 12)
    x = np.asarray(ca.Function("s", [Hs, bs], [_spd_solve(Hs, bs)])(H, b)).ravel()
    assert np.allclose(x, np.linalg.solve(H, b), rtol=1e-12, atol=1e-14)


def test_the_mpc_iteration_is_the_gauss_newton_step_of_its_prediction():
    """Y and J from the prediction's own (Y, h); U - U0 solves H delta = -g (numpy); excess as defined."""
    cfg = MPCConfig(V_max=P.V_max).for_model("physics")
    mpc = MPC(P, cfg)
    rng = np.random.default_rng(1)
    N = cfg.N
    x0 = np.array([2e-4, 0.3, 0.2, 1e-5, 1e-4, 1e-3])
    U_prev, d = rng.uniform(-1, 1, N), 2e-5
    a = np.array([0.1, -0.2, 0.05, 0.15, -0.1, 0.08, -0.12])[:mpc.model.n_a]
    ref, u_prev = rng.uniform(-2e-3, 2e-3, N), 0.3
    U0, U, Y, J, H, g, rate0, excess = mpc.iteration(x0, U_prev, a, d, ref, u_prev, [cfg.V_max, cfg.du_max, cfg.y_max],
                                                      P.R_series)
    assert np.array_equal(U0, np.r_[U_prev[1:], U_prev[-1]])
    Yp, hp = (np.asarray(v).ravel() for v in prediction(mpc.model, N)(x0, U0, a, d, P.R_series))
    assert np.allclose(Y, Yp / Y_SCALE, rtol=1e-12, atol=0)
    lag = np.subtract.outer(np.arange(N), np.arange(N))
    assert np.allclose(J, np.where(lag >= 0, hp[np.clip(lag, 0, N - 1)], 0.0) / Y_SCALE, rtol=1e-12, atol=0)
    D = np.eye(N) - np.eye(N, k=-1)
    assert np.allclose(rate0, D @ U0 - np.eye(N)[0] * u_prev, rtol=0, atol=1e-15)
    Hn = J.T @ mpc.W @ J + cfg.r_u * np.eye(N) + cfg.r_du * D.T @ D
    gn = J.T @ mpc.W @ (Y - ref / Y_SCALE) + cfg.r_u * U0 + cfg.r_du * D.T @ rate0
    assert np.allclose(H, Hn, rtol=1e-12) and np.allclose(g, gn, rtol=1e-12)
    assert np.allclose(U - U0, np.linalg.solve(Hn, -gn), rtol=1e-9, atol=1e-12)
    delta = U - U0
    assert np.allclose(excess, [np.max(np.abs(U)) - cfg.V_max, np.max(np.abs(rate0 + D @ delta)) - cfg.du_max,
                                np.max(np.abs(Y + J @ delta)) * Y_SCALE - cfg.y_max], rtol=1e-12, atol=1e-15)


def test_the_filter_step_is_the_extended_kalman_filter_written_out():
    """predict_update against the EKF equations in numpy on the model's (f, A) and (h, H)."""
    mpc = MPC(P, MPCConfig(V_max=P.V_max))
    ekf = EKF(mpc.model)
    f, h = augmented(mpc.model)
    rng = np.random.default_rng(7)
    factors = np.array([0.6, -0.1, 0.2, 0.1, -0.05, 0.15, -0.12])[:ekf.n_a]  # r_0's near a_limit: the update clips it
    ekf.z = z = np.r_[2e-4, 0.3, 0.2, 1e-5, 1e-4, 1e-3, factors, 1e-5]
    n = len(z)
    A0 = rng.normal(size=(n, n)) * 1e-4
    ekf.P = Pm = np.diag(np.diag(ekf.P)) + A0 @ A0.T
    u, y, i = 0.4, 3e-4, 2e-3
    ekf.predict_update(u, y, i)
    zf, A = (np.asarray(v) for v in f(z, u, P.R_series))
    zf, Pf = zf.ravel(), A @ Pm @ A.T + ekf.Q
    hv, H = (np.asarray(v) for v in h(zf, u, P.R_series))
    S = H @ Pf @ H.T + ekf.R
    K = np.linalg.solve(S, H @ Pf).T
    zu = zf + K @ (np.array([y, i]) - hv.ravel())
    a_slots = slice(ekf.n_x, ekf.n_x + ekf.n_a)  # the log-factors
    zu[a_slots] = np.clip(zu[a_slots], -ekf.cfg.a_limit, ekf.cfg.a_limit)
    IKH = np.eye(n) - K @ H
    Pu = IKH @ Pf @ IKH.T + K @ ekf.R @ K.T
    assert zu[6] == ekf.cfg.a_limit  # the clip acted
    assert np.allclose(ekf.z, zu, rtol=1e-10, atol=1e-18)
    assert np.allclose(ekf.P, Pu, rtol=1e-8, atol=1e-22)


@needs_cc
def test_compiled_and_interpreted_functions_agree_to_the_last_bits():
    mpc = MPC(P, MPCConfig(V_max=P.V_max))
    G = prediction(mpc.model, 20)
    fns = compile_functions({"g": G}, "test_g")
    assert isinstance(fns["g"], CompiledFunction)
    slow = InterpretedFunction(G)
    rng = np.random.default_rng(2)
    for _ in range(20):
        args = (rng.normal(size=6) * [1e-4, 0.3, 0.3, 1e-5, 1e-3, 1e-2], rng.uniform(-4, 4, 20),
                rng.uniform(-0.5, 0.5, mpc.model.n_a), rng.normal() * 1e-5, rng.choice([0.0, 10.0, 33.0]))
        for c, s in zip(fns["g"](*args), slow(*args), strict=True):
            assert np.allclose(c, s, rtol=1e-14, atol=0)


@needs_cc
@pytest.mark.parametrize("plant", ["native", "python"])
def test_the_compiled_closed_loop_records_what_the_python_loop_records(fmu_dir, monkeypatch, plant):
    """The MPC on the sine through the bench: C loop + C controller library against the Python paths.

    The Python path's controller is the same algorithm with qpOASES for the constrained QP and numpy for its
    blocking: their QP solutions agree to 1e-14 V, but a rounding-level difference can take the other branch at
    the 1e-9 constraint-excess tolerance, and the loop carries that on: they agree to 10 nm and 0.1 mV.
    """
    fast = run(fmu_dir, controller="mpc", scenario="sine", duration=1.5, plant=plant)
    monkeypatch.setenv("IPMC_COMPILE", "0")
    monkeypatch.setattr(fast_loop, "_LIB", [])
    try:
        slow = run(fmu_dir, controller="mpc", scenario="sine", duration=1.5, plant=plant)
    finally:
        monkeypatch.setattr(fast_loop, "_LIB", [])
    for name in ("time", "y_ref"):
        assert np.array_equal(fast.columns[name], slow.columns[name]), name
    for name, tol in (("y_tip", 1e-8), ("y_meas", 1e-8), ("V_cmd", 1e-4), ("V", 1e-4), ("i", 1e-7)):
        assert np.max(np.abs(fast.columns[name] - slow.columns[name])) < tol, name
    assert fast.summary["realtime_factor"] > slow.summary["realtime_factor"]


def test_the_python_master_loop_runs_without_a_compiler(fmu_dir, python_paths):
    r = run(fmu_dir, controller="pid", scenario="sine", duration=1.0, plant="native")
    assert fast_loop._LIB == [None] and r.summary["completed"]
    ref = np.array([scenarios.make("sine", None).reference(t) for t in r.columns["time"]])
    assert np.array_equal(r.columns["y_ref"], ref) and len(r.columns["time"]) == 1000


@needs_cc
def test_a_cached_library_that_does_not_load_is_compiled_again(tmp_path, monkeypatch):
    monkeypatch.setenv("IPMC_CACHE_DIR", str(tmp_path))
    src = "int ipmc_probe_value(void) { return 42; }\n"
    path = cache.shared_library(src, "probe")
    assert path.parent == tmp_path and path.is_file()
    path.write_bytes(b"\x7fELF cut short")  # a file cut short, e.g. when the disk filled
    lib = cache.load_library(src, "probe")
    assert lib.ipmc_probe_value() == 42
    assert not any(p.name.startswith(".probe-") for p in tmp_path.iterdir())  # no temporary folder left


def test_a_failing_compiler_leaves_the_python_path_with_a_note(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("IPMC_CACHE_DIR", str(tmp_path))
    fake = tmp_path / "cc"
    fake.write_text("#!/bin/sh\necho 'cc: out of licences' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    assert cache.shared_library("int x;", "probe_fail") is None
    assert "out of licences" in capsys.readouterr().err
    fns = compile_functions({"g": prediction(MPC(P, MPCConfig(V_max=P.V_max)).model, 3)}, "probe_fail_g")
    assert isinstance(fns["g"], InterpretedFunction)


@needs_cc
def test_two_controllers_of_different_configurations_in_one_process_keep_their_own_code():
    """Their libraries export the same names; each call must reach its own library's function."""
    a = MPC(P, MPCConfig(V_max=P.V_max, N=20))
    b = MPC(P.replace(R_p=200.0), MPCConfig(V_max=3.0, N=12, blocks=(1,) * 12))
    for mpc in (a, b):
        N = mpc.cfg.N
        args = (np.array([2e-4, 0.3, 0.2, 1e-5, 1e-4, 1e-3]), np.linspace(-1, 1, N), np.zeros(mpc.model.n_a), 0.0,
                np.full(N, 1e-3), 0.1, np.array([mpc.cfg.V_max, mpc.cfg.du_max, mpc.cfg.y_max]), mpc.R_series)
        ref = InterpretedFunction(mpc.iteration_function)(*args)
        for c, s in zip(mpc.iteration(*args), ref, strict=True):
            assert c.shape == s.shape and np.allclose(c, s, rtol=1e-12, atol=1e-300)


def test_a_long_horizon_iteration_in_numpy_matches_the_generated_one(monkeypatch):
    """Beyond SYMBOLIC_QP_MAX the QP is built and solved in numpy: the same Gauss-Newton step as the symbols give."""
    from ipmc_fmu.controller.control.mpc import MPC, MPCConfig
    from ipmc_fmu.models import IPMCParams

    p, N = IPMCParams(R_series=10.0), 24
    rng = np.random.default_rng(5)
    monkeypatch.setattr(MPC, "symbolic_qp_max", 100)
    symbolic = MPC(p, MPCConfig(N=N))
    monkeypatch.setattr(MPC, "symbolic_qp_max", 10)
    numeric = MPC(p, MPCConfig(N=N))
    assert type(numeric.iteration).__name__ == "_Iteration" and type(symbolic.iteration).__name__ != "_Iteration"
    x0 = np.zeros(symbolic.model.n_x)
    a = np.ones(symbolic.model.n_a)
    for _ in range(3):
        args = (x0, rng.normal(0, 0.5, N), a, 1e-5, 1e-3 * np.sin(np.arange(N) * 0.05), 0.2, np.array([4.0, 0.5, 1e-2]),
                p.R_series)
        for s, n in zip(symbolic.iteration(*args), numeric.iteration(*args), strict=True):
            np.testing.assert_allclose(n, s, rtol=1e-9, atol=1e-12)


def _open_loop_bench(coupling: str):
    from ipmc_fmu.controller.cosim.master import SystemDescription
    from ipmc_fmu.models.experiments import NOMINAL_BENCH

    return SystemDescription.from_dict({
        "step_size": 1e-3, "coupling": coupling,
        "components": [{"name": "driver", "fmu": "VoltageDriver.fmu", "start": {"mode": 1, "amplitude": 0.1714}},
                       {"name": "ipmc", "fmu": "IPMC_native.fmu", "start": NOMINAL_BENCH["ipmc"]},
                       {"name": "sensor", "fmu": "LaserSensor.fmu", "start": NOMINAL_BENCH["sensor"]}],
        "connections": [["driver.V", "ipmc.V"], ["ipmc.y_tip", "sensor.y"]],
        "record": {"V": "driver.V", "y_tip": "ipmc.y_tip", "y_meas": "sensor.y_meas"}})


@pytest.mark.parametrize("compiled", [True, False])
def test_jacobi_coupling_delays_each_connection_by_exactly_one_step(fmu_dir, monkeypatch, compiled):
    """Driver -> plant -> ideal sensor: the plant's record is Gauss-Seidel's one step later, the sensor's two."""
    from ipmc_fmu.controller.cosim.master import Master

    if not compiled:
        monkeypatch.setenv("IPMC_COMPILE", "0")
    monkeypatch.setattr(fast_loop, "_LIB", [])
    try:
        gs, jac = [Master(_open_loop_bench(c), fmu_dir).run(0.5).columns for c in ("gauss-seidel", "jacobi")]
        used = list(fast_loop._LIB)
    finally:
        monkeypatch.setattr(fast_loop, "_LIB", [])
    assert (used[0] is not None) == (compiled and cache.compiler() is not None)
    assert np.array_equal(jac["V"], gs["V"])  # no input: the driver is the same
    assert np.array_equal(jac["y_tip"][1:], gs["y_tip"][:-1]) and jac["y_tip"][0] == 0.0
    assert np.array_equal(jac["y_meas"][2:], gs["y_tip"][:-2]) and gs["y_tip"][100] > 1e-5


def test_a_jacobi_controller_reaches_its_output_one_step_later(fmu_dir):
    """The command of a sample at t is the driver's input from t + h on, as an FMU controller's output would be."""
    from ipmc_fmu.controller.cosim.master import Master, SystemDescription

    d = _open_loop_bench("jacobi").to_dict()
    d["components"][0]["start"] = {"mode": 0, "bits": 32}
    d["controller"] = {"inputs": {}, "output": "driver.V_cmd"}
    res = Master(SystemDescription.from_dict(d), fmu_dir).run(0.05, lambda t, m: 0.1 + t, 0.01)
    # step j (from j h) of a Jacobi master: the driver holds the command of the sample before step j - 1
    j = np.arange(len(res.columns["time"]))
    expected = np.where(j >= 1, 0.1 + np.floor((j - 1) / 10) * 0.01, 0.0)
    lsb = 20.0 / 2**32  # the 32-bit DAC's code step over +-10 V: the output is within half of one
    assert np.allclose(res.columns["V"], expected, rtol=0, atol=lsb / 2)
    gs = Master(SystemDescription.from_dict({**d, "coupling": "gauss-seidel"}), fmu_dir).run(0.05, lambda t, m: 0.1 + t,
                                                                                              0.01)
    assert np.allclose(gs.columns["V"], 0.1 + np.floor(j / 10) * 0.01, rtol=0, atol=lsb / 2)  # at once
