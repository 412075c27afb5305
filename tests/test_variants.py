"""Model variants (issue 7, in progress): published chapter-4 coefficients, literature models fitted to the physics."""
from __future__ import annotations

import numpy as np
import pytest

from ipmc_fmu.models import IPMCParams
from ipmc_fmu.models.trajectory import simulate_record
from ipmc_fmu.models.variants import CHAPTER4, VARIANTS, chapter4_tip, fit_variant

DT, N = 1e-2, 4000


@pytest.fixture(scope="module")
def step_records():
    p = IPMCParams()
    recs = []
    for V0 in (0.1, 0.1714, 0.3):
        V = np.full(N, V0)
        s = simulate_record(V, DT, p)
        recs.append((V, s["i"], s["y_tip"]))
    return recs


def test_chapter4_coefficients_are_the_published_ones():
    assert (CHAPTER4["q2"]["c"], CHAPTER4["q2"]["a"]) == (7.99, -5.55)  # (4.8)
    assert (CHAPTER4["q3"]["c"], CHAPTER4["q3"]["a"]) == (0.171, -0.123)  # (4.10)
    assert (CHAPTER4["q4"]["c"], CHAPTER4["q4"]["a"]) == (-0.063, 0.043)  # (4.11)
    assert (CHAPTER4["q5"]["c"], CHAPTER4["q5"]["a"]) == (-0.008, 0.01)  # (4.12)
    t = np.array([1.0, 35.0])
    assert np.allclose(chapter4_tip(t), [(7.99 - 5.55) * 1e-3, (7.99 - 5.55 * 35.0**-0.2) * 1e-3])
    assert np.isnan(chapter4_tip(np.array([0.0]))[0])


# the "171.4 mV step" column of docs/models.md (relative RMS error against the physics model)
REPORTED_STEP_ERROR = {"kanno": 0.0003, "xiao": 0.010, "mallavarapu_leo": 0.010, "asaka": 0.011, "chapter4": 0.14}


# kanno's four-pole fit takes ~15 s, mallavarapu_leo's ~4 s: in the full suite, not the inner loop
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in ("kanno", "mallavarapu_leo") else n
                                  for n in sorted(VARIANTS)])
def test_each_variant_reproduces_the_physics_step_within_its_error(step_records, name):
    v = VARIANTS[name]
    params, err = fit_variant(name, step_records, DT, IPMCParams().L)
    assert err < 0.02  # relative RMS over the three step voltages
    V, i, y = step_records[1]
    y_var = v.response(V, i, DT, params, IPMCParams().L)
    step_err = np.sqrt(np.mean((y_var - y) ** 2)) / np.max(np.abs(y))
    assert step_err <= REPORTED_STEP_ERROR[name] * 1.05 + 5e-5  # the table's figure holds
    assert y_var[-1] == pytest.approx(y[-1], rel=0.05)


def test_chapter4_step_error_is_the_reported_one(step_records):
    t = np.arange(1, N + 1) * DT
    y = step_records[1][2]
    m = t > 0.16
    err = np.sqrt(np.mean((chapter4_tip(t[m]) - y[m]) ** 2)) / np.max(y)
    assert err <= REPORTED_STEP_ERROR["chapter4"] * 1.05


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_the_fmu_stepping_of_each_variant_equals_its_record_response(name):
    from ipmc_fmu.models.variants import VariantStepper, load_fitted

    p = IPMCParams()
    params = load_fitted("A")[name]["params"]
    rng = np.random.default_rng(3)
    V = np.repeat(rng.uniform(-0.5, 0.5, 20), 50)
    s = simulate_record(V, DT, p)
    ref = VARIANTS[name].response(V, s["i"], DT, params, p.L)
    st = VariantStepper(name, params, p.L)
    ys = [st.step(v, i, DT) for v, i in zip(V, s["i"], strict=True)]
    assert np.max(np.abs(np.array(ys) - ref)) <= 1e-8 * np.max(np.abs(ref))  # two exact discretisations


def test_shipped_variant_parameters_are_the_fits_of_the_physics_model(step_records):
    from ipmc_fmu.models.variants import load_fitted

    stored = load_fitted("A")
    for name in ("xiao", "asaka"):  # quick ones; the generator refits all (python -m models.variants)
        params, err = fit_variant(name, step_records, DT, IPMCParams().L)
        assert np.allclose(params, stored[name]["params"], rtol=1e-3)
        assert err == pytest.approx(stored[name]["fit_error"], rel=1e-2)


@pytest.mark.parametrize("name", ["chapter4", "kanno", "xiao", "mallavarapu_leo", "asaka"])
def test_selecting_a_variant_in_the_fmu_changes_the_tip_accordingly(ipmc_fmu, name):
    from ipmc_fmu.controller.cosim.fmu_instance import FMUInstance
    from ipmc_fmu.models.stepper import PlantStepper
    from ipmc_fmu.models.variants import VARIANT_IDS, VariantStepper, load_fitted

    p = IPMCParams()
    params = [] if name == "chapter4" else load_fitted("A")[name]["params"]
    plant, var = PlantStepper(p), VariantStepper(name, params, p.L)
    s = FMUInstance(ipmc_fmu, name)
    s.initialize(start_values={"variant": VARIANT_IDS[name], "V": 0.1714})
    fmu, ref, physics = [], [], []
    for _ in range(3000):
        s.step(1e-3)
        fmu.append(s.get(["y_tip", "i", "y_profile[10]"]))
        a = plant.advance(0.1714, 1e-3)
        ref.append(var.step(0.1714, a.i, 1e-3))
        physics.append(a.y_tip)
    s.close()
    fmu = np.array(fmu)
    assert np.allclose(fmu[:, 0], ref, rtol=1e-12, atol=1e-15)  # the FMU's tip is the variant's
    assert np.allclose(fmu[:, 2], fmu[:, 0], rtol=1e-9)  # the profile follows it
    assert np.max(np.abs(fmu[:, 0] - np.array(physics))) > 1e-6  # and it is not the physics tip


def test_an_unknown_variant_is_an_initialisation_error(ipmc_fmu):
    from ipmc_fmu.controller.cosim.fmu_instance import FMUError, FMUInstance

    s = FMUInstance(ipmc_fmu, "badvariant")
    with pytest.raises(FMUError, match=r"variant = 9 is outside the allowed range \[0, 5\]"):
        s.initialize(start_values={"variant": 9})
    s.close()


def test_chapter4_state_space_reproduces_its_power_laws_and_the_thesis_current():
    """(4.5)/(4.6): integrating F + g V from t0 gives the published power laws and, for q_1, the (3.15) current."""
    from scipy.integrate import solve_ivp

    from ipmc_fmu.models.electrical import series_resistance_step
    from ipmc_fmu.models.variants import chapter4_output, chapter4_vector_field

    p, V, t0 = IPMCParams(), 0.1714, 0.5
    i0 = V / series_resistance_step(0.0, p.r_0, p.r_1, p.beta_r) + V / p.R_p
    # start q_1 on the (3.15) solution at t0 (computed by the physics model) and q_2..q_5 on their laws
    s = simulate_record(np.full(int(round(t0 / 1e-3)), V), 1e-3, p)
    q0 = [float(s["i"][-1])] + [CHAPTER4[k]["c"] + CHAPTER4[k]["a"] * t0 ** CHAPTER4[k]["b"]
                                for k in ("q2", "q3", "q4", "q5")]
    sol = solve_ivp(lambda t, q: chapter4_vector_field(t, q, V, p), (t0, 30.0), q0, t_eval=[5.0, 30.0],
                    rtol=1e-10, atol=1e-13)
    for j, k in enumerate(("q2", "q3", "q4", "q5"), start=1):
        c = CHAPTER4[k]
        assert np.allclose(sol.y[j], c["c"] + c["a"] * sol.t ** c["b"], rtol=1e-7)
    ref = simulate_record(np.full(30000, V), 1e-3, p)["i"]
    assert sol.y[0][-1] == pytest.approx(ref[-1], rel=1e-4)
    assert chapter4_output(sol.y[:, -1]) == pytest.approx(chapter4_tip(np.array([30.0]))[0], rel=1e-7)
    assert i0 > sol.y[0][-1]  # the current decays, as in Fig. 9


def test_mpc_predicts_with_a_variant_and_refuses_chapter4(fmu_dir):
    from pathlib import Path

    from ipmc_fmu.controller.experiments.closed_loop import run

    phys = run(Path(fmu_dir), scenario="sine", controller="mpc", duration=2.0).summary
    xiao = run(Path(fmu_dir), scenario="sine", controller="mpc", duration=2.0, prediction_model="xiao").summary
    assert xiao["completed"] and xiao["prediction_model"] == "xiao"
    assert xiao["rms_error_m"] > 10 * phys["rms_error_m"]  # what the simpler model costs
    with pytest.raises(ValueError, match="chapter4.*cannot be used for control"):
        run(Path(fmu_dir), scenario="sine", controller="mpc", duration=1.0, prediction_model="chapter4")


@pytest.mark.parametrize("variant", [1, 4, 5])
def test_variant_state_is_saved_and_restored_bit_exactly(ipmc_fmu, variant):
    from ipmc_fmu.controller.cosim.fmu_instance import FMUInstance

    s = FMUInstance(ipmc_fmu, f"state{variant}")
    s.initialize(start_values={"variant": variant, "V": 0.2})
    for _ in range(300):
        s.step(1e-3)
    st = s.get_state()
    a = [s.step(1e-3) or s.get(["y_tip", "i"]) for _ in range(200)]
    s.set_state(s.deserialize(s.serialize(st), st[1]))
    b = [s.step(1e-3) or s.get(["y_tip", "i"]) for _ in range(200)]
    s.close()
    assert a == b


@pytest.mark.parametrize("name", ["xiao", "kanno", "mallavarapu_leo"])
def test_a_voltage_driven_prediction_flows_its_tip_exactly_over_part_of_a_sample(name):
    """The controller's flow over dt < Ts (loop-delay compensation) of a literature tip model driven by V: its tip
    states are the exact zero-order hold (scipy's expm, independent), over Ts the flow is the step, and the
    filter's generated functions stay small (mallavarapu_leo's stiff 6.6e5 1/s pole, by RK4, made 1.9e7
    instructions and a C compile of minutes and 10 GB)."""
    from scipy.linalg import expm

    from ipmc_fmu.controller.control.estimator import EKF
    from ipmc_fmu.controller.control.mpc import MPC, MPCConfig
    from ipmc_fmu.models.variants import load_fitted

    p, vp = IPMCParams(), load_fitted("A")[name]["params"]
    A, B, _ = (np.array(m, dtype=float) for m in VARIANTS[name].state_space(vp, p.L))
    n = len(B)
    a, u, dt = None, 0.7, 3.7e-3
    M = expm(np.block([[A, B.reshape(-1, 1)], [np.zeros((1, n + 1))]]) * dt)
    for steps in (1, 5):  # held; the staircase (the default), from a last command equal to u: held too
        model = MPC(p, MPCConfig(command_steps=steps), variant=name, variant_params=vp, compile_code=False).model
        x = np.r_[1e-4, 0.1, 0.1, 1e-6, np.linspace(1e-4, 3e-4, n), [u] * (steps > 1)]
        a = np.zeros(model.n_a)
        tip = M[:n, :n] @ x[4:4 + n] + M[:n, n] * u
        flowed = np.asarray(model.flow(x, u, a, dt, 10.0, 0.0)).ravel()
        assert np.allclose(flowed[4:4 + n], tip, rtol=1e-9, atol=1e-15)
        stepped = np.asarray(model.step(x, u, a, 10.0)).ravel()
        assert np.allclose(np.asarray(model.flow(x, u, a, model.Ts, 10.0, 0.0)).ravel(), stepped, rtol=1e-12, atol=0)
        ekf = EKF(model, compile_code=False)
        assert sum(f.n_instructions() for f in ekf.functions.values()) < 100_000, steps
