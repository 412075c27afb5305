"""The command's staircase over a sample (MPCConfig.command_steps, docs/model.md C17): predicted as the plant
receives it, applied so by the master and by the C library's host, the same in C and in Python."""
from __future__ import annotations

import numpy as np
import pytest
from bench_loop import plant_loop
from scipy.linalg import expm

from ipmc_fmu.controller.compiled import cache
from ipmc_fmu.controller.control import controllers, scenarios
from ipmc_fmu.controller.control.estimator import LoopDelays
from ipmc_fmu.controller.control.mpc import MPCConfig
from ipmc_fmu.controller.control.prediction import PredictionModel
from ipmc_fmu.controller.experiments.closed_loop import run
from ipmc_fmu.models.experiments import R_SHUNT
from ipmc_fmu.models.parameters import IPMCParams
from ipmc_fmu.models.stepper import PlantStepper
from ipmc_fmu.models.variants import VARIANTS, load_fitted

needs_cc = pytest.mark.skipif(cache.compiler() is None, reason="no C compiler: the C controller cannot be built here")
TS = 0.01
P = IPMCParams(R_series=R_SHUNT)


def _moved_plant() -> PlantStepper:
    """The plant 40 ms into a 2 V step and 10 ms back at 0.5 V: every state away from rest."""
    st = PlantStepper(P)
    st.advance(2.0, 0.04)
    st.advance(0.5, 0.01)
    return st


def _levels(u_last: float, u: float, S: int) -> list:
    return [u_last + (u - u_last) * (i + 1) / S for i in range(S)]


@pytest.mark.parametrize("S", [1, 2, 5, 10])
def test_the_physics_prediction_of_a_staircase_is_the_plant_stepped_through_it(S):
    """One sample of the prediction from the plant's state equals PlantStepper (the FMUs' scheme) driven by the
    staircase's S levels of Ts / S each, in the prediction's sub-steps (at most 5 ms, a whole number per level), to
    1e-9 of each state's scale."""
    st = _moved_plant()
    model = PredictionModel.build(P, TS, command_steps=S)
    u_last, u = 0.5, 1.7
    x = list(st.x) + ([u_last] if S > 1 else [])
    predicted = np.array(model.step(x, u, np.zeros(model.n_a), R_SHUNT)).ravel()
    per = model.n_sub // S
    assert model.n_sub == {1: 2, 2: 2, 5: 5, 10: 10}[S]
    for level in _levels(u_last, u, S):
        for _ in range(per):
            st.advance(level, TS / S / per)
    scale = np.maximum(np.abs(st.x), 1e-12)
    assert np.all(np.abs(predicted[:6] - st.x) <= 1e-9 * scale + 1e-18), (predicted[:6], st.x)
    if S > 1:
        assert predicted[6] == u  # the next sample's staircase starts from this one's command
    held = np.array(PredictionModel.build(P, TS).step(list(_moved_plant().x), u, np.zeros(model.n_a),
                                                      R_SHUNT)).ravel()
    if S > 1:  # the staircase is not the held command: the test can tell them apart
        assert np.max(np.abs(held[:6] - st.x) / scale) > 1e-3


@pytest.mark.parametrize("name", ["xiao", "kanno", "mallavarapu_leo"])
def test_a_literature_tip_model_steps_through_the_staircase_exactly(name):
    """A voltage-driven tip model's states after one sample of the staircase equal the continuous model's exact
    solution (scipy's expm of its state space over each level), to 1e-10 relative."""
    vp = load_fitted("A")[name]["params"]
    S, u_last, u = 5, -0.4, 1.3
    model = PredictionModel.build(P, TS, variant=name, variant_params=vp, command_steps=S)
    A, B, _ = (np.atleast_2d(np.asarray(m, dtype=float)) for m in VARIANTS[name].state_space(vp, P.L))
    n = A.shape[0]
    z0 = np.linspace(1e-4, 3e-4, n)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A, B.ravel()
    E = expm(M * TS / S)
    z = z0.copy()
    for level in _levels(u_last, u, S):
        z = E[:n, :n] @ z + E[:n, n] * level
    x = np.r_[np.zeros(4), z0, u_last]
    predicted = np.array(model.step(x, u, np.zeros(model.n_a), R_SHUNT)).ravel()
    assert np.allclose(predicted[4:4 + n], z, rtol=1e-10, atol=1e-16), (predicted[4:4 + n], z)
    assert predicted[-1] == u


@pytest.mark.parametrize("name", ["physics", "xiao", "asaka"])
@pytest.mark.parametrize("t1,rtol", [(0.004, 1e-9), (0.0037, 1e-6)])
def test_the_filters_flow_over_two_parts_of_a_sample_is_one_step(name, t1, rtol):
    """The loop-delay compensation's flow over [0, t1] and then [t1, Ts] of the staircase composes to the step (its
    pieces cut where the staircase steps): exactly where t1 is one of its steps' ends, to 1e-6 where a step is cut
    in two (two sub-steps of the scheme instead of one); the last command becomes u only at the sample's end."""
    vp = load_fitted("A")[name]["params"] if name != "physics" else ()
    model = PredictionModel.build(P, TS, variant=name, variant_params=vp, command_steps=5)
    x = np.r_[0.3 * np.array(_moved_plant().x)[:4], np.full(model.n_x - 5, 1e-4), 0.2] if name != "physics" else \
        np.r_[_moved_plant().x, 0.2]
    a, u = np.zeros(model.n_a), 1.1
    step = np.array(model.step(x, u, a, R_SHUNT)).ravel()
    half = np.array(model.flow(x, u, a, t1, R_SHUNT, 0.0)).ravel()
    assert half[-1] == 0.2
    whole = np.array(model.flow(half, u, a, TS - t1, R_SHUNT, t1)).ravel()
    scale = np.maximum(np.abs(step), 1e-12)
    assert np.all(np.abs(whole - step) <= rtol * scale + 1e-15), (whole, step)
    assert whole[-1] == u
    assert np.max(np.abs(half - step)[:-1] / scale[:-1]) > 1e-4  # half a sample is not the whole


@needs_cc
@pytest.mark.parametrize("delays", [(0, 0), (1, 2)])
def test_the_c_controller_and_the_python_classes_give_one_staircase(monkeypatch, delays):
    """xiao's prediction with its staircase (the default for a literature model, 5 steps), with and without the
    Jacobi bench's loop delays: the C library and the Python path give one voltage sequence, and the C library's
    ipmcctl_command gives the levels the Python controller gives."""
    ref = scenarios.sine().reference
    d = LoopDelays(y=delays[0] * 1e-3, u=delays[1] * 1e-3)

    def make():
        return controllers.MPCController(P, ref, MPCConfig(V_max=P.V_max), prediction_model="xiao", delays=d)

    c_ctl = make()
    assert c_ctl.c is not None and c_ctl.command_steps == 5
    u_c, rms_c = plant_loop(c_ctl, P, 150, *delays)
    since = [j * 1e-3 for j in range(10)]
    assert [c_ctl.c.command(s) for s in since] == [c_ctl.levels()[j // 2] for j in range(10)]
    assert c_ctl.levels()[-1] == u_c[-1] and c_ctl.levels()[0] != u_c[-1]
    monkeypatch.setattr(controllers, "enabled", lambda: False)
    py_ctl = make()
    assert py_ctl.c is None
    u_py, rms_py = plant_loop(py_ctl, P, 150, *delays)
    assert np.max(np.abs(u_c - u_py)) <= 1e-9
    assert abs(rms_c - rms_py) <= 1e-9


def test_the_master_applies_the_staircase_and_records_it(fmu_dir):
    """In `ipmc control` with a literature model the driver receives, over each 10 ms sample, five levels of 2 ms
    from the last command to the new one; the physics prediction's command is held."""
    ctl = run(fmu_dir, scenario="sine", duration=0.3, prediction_model="xiao", progress=False)
    assert ctl.summary["mpc"]["command_steps"] == 5
    V = np.asarray(ctl.columns["V_cmd"]).reshape(-1, 10)
    driver = np.asarray(ctl.columns["V"]).reshape(-1, 10)
    moved = 0
    for k in range(1, len(V)):
        u_last, u = V[k - 1, -1], V[k, -1]
        expected = np.repeat(_levels(u_last, u, 5), 2)
        assert np.allclose(V[k], expected, rtol=0, atol=1e-12)
        moved += abs(u - u_last) > 1e-3
    assert moved > 10
    assert np.max(np.abs(driver[5:] - V[5:])) < 1e-3  # the driver follows every level (its DAC's step only)
    held = run(fmu_dir, scenario="sine", duration=0.3, progress=False)
    assert held.summary["mpc"]["command_steps"] == 1
    H = np.asarray(held.columns["V_cmd"]).reshape(-1, 10)
    assert np.all(H == H[:, :1])


def test_command_steps_that_do_not_fit_the_sample_are_refused_with_the_limit(fmu_dir):
    """--command-steps outside 1..10, or not dividing the sample's communication steps, is refused, naming it."""
    with pytest.raises(ValueError, match=r"--command-steps = 11 must be a whole number from 1 .* to 10"):
        run(fmu_dir, prediction_model="xiao", mpc=MPCConfig(command_steps=11), progress=False)
    with pytest.raises(ValueError, match=r"--command-steps = 0 must be"):
        run(fmu_dir, prediction_model="xiao", mpc=MPCConfig(command_steps=0), progress=False)
    with pytest.raises(ValueError, match=r"--command-steps = 3 does not divide the sample's 10 communication steps"):
        run(fmu_dir, prediction_model="xiao", mpc=MPCConfig(command_steps=3), progress=False)
    # a literature model's default adapts to a sample of 3 ms: three steps, not five
    ctl = run(fmu_dir, prediction_model="xiao", duration=0.1, mpc=MPCConfig(Ts=0.003), progress=False)
    assert ctl.summary["mpc"]["command_steps"] == 3


@pytest.mark.slow  # four 20 s runs, ideal instruments
def test_with_the_staircase_a_literature_models_loop_repeats_in_the_reference_period(fmu_dir):
    """xiao's loop without learning on ideal instruments: with the command held over the 10 ms samples its error
    repeats only every third period of the 0.6 Hz sine (the plant mixes the sample rate down, C12); with the
    staircase every period from the sixth has the same error to 0.2 um."""
    def per_period(steps: int) -> np.ndarray:
        ctl = run(fmu_dir, scenario="sine", prediction_model="xiao", mpc=MPCConfig(command_steps=steps),
                  progress=False)
        return np.asarray(ctl.summary["rms_error_per_period_m"][5:]) * 1e6

    stair, held = per_period(5), per_period(1)
    print("per period from the 6th, staircase:", np.round(stair, 2), "held:", np.round(held, 2))
    assert np.ptp(stair) < 0.2
    assert np.ptp(held) > 1.0


@pytest.mark.slow  # builds an IPMC_MPC.fmu with xiao's prediction
@needs_cc
def test_an_mpc_fmu_built_with_a_staircase_gives_the_python_masters_voltages(fmu_dir, tmp_path):
    """IPMC_MPC.fmu built with xiao's prediction (five steps a sample) and stepped by the master before the plant
    drives the plant with the staircase the Python master applies: the same voltages within 1e-9 V."""
    from ipmc_fmu.controller.control.c_controller import generate_sources
    from ipmc_fmu.controller.cosim.master import Master, SystemDescription
    from ipmc_fmu.controller.experiments.closed_loop import bench_system
    from ipmc_fmu.fmu_src.build import ipmc_mpc

    for f in fmu_dir.glob("*.fmu"):
        (tmp_path / f.name).symlink_to(f)
    (tmp_path / "IPMC_MPC.fmu").unlink()
    cfg = MPCConfig(V_max=IPMCParams().V_max, command_steps=5)
    files = generate_sources(IPMCParams(), cfg, variant="xiao", variant_params=load_fitted("A")["xiao"]["params"])
    ipmc_mpc.build(files, tmp_path, log=lambda *_: None)
    stop = 2.0
    python = run(fmu_dir, scenario="sine", prediction_model="xiao", plant="native", duration=stop, progress=False)
    d = bench_system(False, 1, "native").to_dict()
    d["components"].insert(0, {"name": "mpc", "fmu": "IPMC_MPC.fmu",
                               "start": {"scenario": 2, "amplitude": 3e-3, "frequency": 0.6, "R_series": 10.0}})
    d["connections"] += [["mpc.V_cmd", "driver.V_cmd"], ["sensor.y_meas", "mpc.y_meas"],
                         ["ipmc.v_shunt", "mpc.v_shunt"]]
    d["controller"] = None
    d["record"].update({"V_mpc": "mpc.V_cmd"})
    fmu = Master(SystemDescription.from_dict(d, tmp_path), tmp_path).run(stop)
    assert fmu.error is None, fmu.error
    V = np.asarray(fmu.columns["V_mpc"])
    assert np.max(np.abs(V - python.columns["V_cmd"])) <= 1e-9
    steps = V.reshape(-1, 10)
    assert np.sum(np.abs(steps[:, 1] - steps[:, 2]) > 1e-6) > 50  # the FMU's output moves inside its samples
