"""Model library against independent numbers: closed forms, the thesis, scipy solve_ivp."""
from __future__ import annotations

import math
import zlib

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ipmc_fmu.models import IPMCParams, algebraic, rhs, specimen, steady_state
from ipmc_fmu.models import electrical as el
from ipmc_fmu.models import mechanical as me
from ipmc_fmu.models.parameters import PARAMETERS, check_voltage
from ipmc_fmu.models.plant import REST
from ipmc_fmu.models.stepper import PlantStepper

V_STEP = 0.1714
P = IPMCParams()


def simulate(p: IPMCParams, V_of_t, t_end: float, dt: float = 1e-3):
    st = PlantStepper(p)
    n = int(round(t_end / dt))
    out = np.empty((n + 1, 5))
    a = st.outputs(V_of_t(0.0))
    out[0] = (0.0, a.i, a.y_tip, a.y_qs, a.R_s)
    for k in range(n):
        V = V_of_t(k * dt)
        a = st.advance(V, dt)
        out[k + 1] = ((k + 1) * dt, a.i, a.y_tip, a.y_qs, a.R_s)
    return out, st


def reference_current(p: IPMCParams, V: float, t: np.ndarray) -> np.ndarray:
    """(3.10)-(3.13) with the closed forms (3.8), (3.9) in time, by solve_ivp (rtol 1e-10)."""

    def Rs(tt):
        return p.r_0 / (1 + p.r_1 * math.exp(-p.beta_r * tt))

    def C(tt):
        return p.C_0 / (1 + p.c_1 * math.exp(-p.beta_c * tt))

    def dC(tt):
        e = p.c_1 * math.exp(-p.beta_c * tt)
        return p.C_0 * p.beta_c * e / (1 + e) ** 2

    def f(tt, y):
        vc = y[0]
        i_s = (V - vc) / Rs(tt)  # (3.11), (3.13)
        return [(i_s - dC(tt) * vc) / C(tt)]  # (3.10)

    sol = solve_ivp(f, (0, t[-1]), [0.0], t_eval=t, rtol=1e-10, atol=1e-14, method="LSODA")
    vc = sol.y[0]
    Rs_t = p.r_0 / (1 + p.r_1 * np.exp(-p.beta_r * t))
    return (V - vc) / Rs_t + V / p.R_p  # (3.12)


def test_initial_and_final_current_match_circuit():
    a0 = algebraic(REST, V_STEP, P)
    Rs0 = P.r_0 / (1 + P.r_1)
    assert a0.i == pytest.approx(V_STEP * (1 / Rs0 + 1 / P.R_p), rel=1e-6)
    a_inf = algebraic(steady_state(V_STEP, P), V_STEP, P)
    assert a_inf.i == pytest.approx(V_STEP / P.R_p, rel=1e-6)
    out, st = simulate(P, lambda t: V_STEP, 40.0)
    assert out[-1, 1] == pytest.approx(V_STEP / P.R_p, rel=1e-3)  # converging (tau ~ 3.5 s)


def test_step_current_matches_independent_solver():
    out, _ = simulate(P.replace(beam=False), lambda t: V_STEP, 40.0)
    t = out[:, 0]
    ref = reference_current(P, V_STEP, t)
    rel = np.abs(out[:, 1] - ref) / np.abs(ref)
    assert rel.max() < 1e-3
    assert rel.max() < 1e-6  # in fact the RK4 + exact-form agreement is far tighter


def test_thesis_identification_form_holds_on_the_step():
    """Theta di/dt + Psi i = Phi V (3.15)-(3.18) holds along the simulated step current."""
    out, _ = simulate(P.replace(beam=False), lambda t: V_STEP, 20.0)
    t, i = out[1:-1, 0], out[1:-1, 1]
    di = (out[2:, 1] - out[:-2, 1]) / (2e-3)
    theta, psi, phi = el.step_response_coefficients(t, P)
    resid = theta * di + psi * i - phi * V_STEP
    assert np.max(np.abs(resid)) < 1e-6 * np.max(np.abs(psi * i))


def test_quasi_static_tip_is_thesis_law_and_settles_at_4_5_mm():
    p = P.replace(beam=False)
    out, _ = simulate(p, lambda t: V_STEP, 40.0)
    i0 = algebraic(REST, V_STEP, p).i
    y_law = p.k_y * (i0 - out[:, 1])  # (3.19) integrated for a step from rest
    assert np.max(np.abs(out[:, 2] - y_law)) < 1e-9 * 4.5e-3
    y_inf = algebraic(steady_state(V_STEP, p), V_STEP, p).y_tip
    assert y_inf == pytest.approx(4.5e-3, rel=1e-9)
    assert out[-1, 2] == pytest.approx(4.5e-3, rel=1e-4)


def test_beam_mode_overshoots_then_settles_to_the_same_value():
    out_b, _ = simulate(P, lambda t: V_STEP, 40.0)
    out_q, _ = simulate(P.replace(beam=False), lambda t: V_STEP, 40.0)
    y_b, y_q = out_b[:, 2], out_q[:, 2]
    early = out_b[:, 0] < 0.5
    # the strip's inertia makes the tip swing past the quasi-static (thesis-law) deflection ...
    assert np.max(y_b[early] - y_q[early]) > 1e-6
    # ... and the swing rings down at the mode frequency, leaving the thesis law
    assert y_b[-1] == pytest.approx(y_q[-1], rel=1e-6)


def test_mode_frequency_matches_euler_bernoulli_and_the_simulation():
    p = P
    I_area = p.w * p.h**3 / 12  # the section's second moment of area
    A = p.w * p.h
    f_formula = 1.875**2 / (2 * math.pi * p.L**2) * math.sqrt(p.E * I_area / (p.rho * A))
    omega = me.mode_frequency(p.E, p.rho, p.L, p.h)
    assert omega / (2 * math.pi) == pytest.approx(f_formula, rel=2e-4)  # 1.875 vs 1.87510407
    # free vibration of the simulated tip: displace the mode and let it ring (V = 0)
    pz = p.replace(zeta=0.01)
    st = PlantStepper(pz)
    st.reset((0, 0, 0, 0, 1e-3, 0))
    dt = 1e-4
    y = np.array([st.advance(0.0, dt).y_tip for _ in range(20000)])
    crossings = np.nonzero(np.diff(np.sign(y)) != 0)[0]
    period = 2 * np.mean(np.diff(crossings)) * dt
    f_damped = f_formula * math.sqrt(1 - 0.01**2)
    assert 1 / period == pytest.approx(f_damped, rel=2e-3)


def test_communication_step_does_not_change_the_trajectory():
    ref, _ = simulate(P, lambda t: V_STEP, 4.0, dt=1e-3)
    for dt in (1.0, 0.1, 0.02):
        out, _ = simulate(P, lambda t: V_STEP, 4.0, dt=dt)
        k = np.searchsorted(ref[:, 0], out[:, 0] - 1e-9)
        assert np.max(np.abs(out[:, 2] - ref[k, 2])) < 1e-3 * 4.5e-3 * 0.1
        assert np.max(np.abs(out[:, 1] - ref[k, 1]) / ref[k, 1]) < 1e-4


def test_profile_small_load_is_linear_cantilever_and_large_load_deflects_more():
    L, EI = P.L, me.bending_stiffness(P.E, P.w, P.h)
    x = np.linspace(0, L, 21)[1:]
    q_small = 1e-4 * 6 * EI / L**3  # K0 = 1e-4
    lin = me.linear_profile(x, q_small, L, EI)
    big = me.large_profile(x, q_small, L, EI)
    assert np.max(np.abs(big - lin) / lin) < 5e-3
    q_large = 0.5 * 6 * EI / L**3  # K0 = 0.5: tip slope 30 deg
    lin = me.linear_profile(x, q_large, L, EI)
    big = me.large_profile(x, q_large, L, EI)
    assert np.all(big > lin)  # exact curvature (3.25): y'' = M/EI (1 + y'^2)^1.5 > M/EI

    def f(xx, s):
        M = q_large * (L - xx) ** 2 / 2  # (3.21) with free-end conditions
        return [s[1], M / EI * (1 + s[1] ** 2) ** 1.5]  # (3.26)

    sol = solve_ivp(f, (0, L), [0, 0], t_eval=x, rtol=1e-11, atol=1e-15)
    assert np.max(np.abs(big - sol.y[0]) / sol.y[0]) < 1e-6


def test_profile_tip_equals_the_tip_law():
    x = np.linspace(0, P.L, 11)[1:]
    for y_tip in (1e-4, 4.5e-3, -1.5e-2):
        y, slope = me.profile_for_tip(x, y_tip, P.L)
        assert y[-1] == pytest.approx(y_tip, rel=1e-10)
        assert np.sign(slope) == np.sign(y_tip)


def test_polarity_reversal_reverses_migration_and_tip():
    p = P.replace(beam=False)
    out, st = simulate(p, lambda t: V_STEP if t < 10 else -V_STEP, 30.0)
    t, R_s, y = out[:, 0], out[:, 4], out[:, 2]
    Rs0 = p.r_0 / (1 + p.r_1)
    k10 = np.searchsorted(t, 10.0)
    kmin = k10 + np.argmin(R_s[k10:])
    assert R_s[k10] > Rs0 + 0.9 * (p.r_0 - Rs0)  # progressed under +V
    assert R_s[kmin] == pytest.approx(Rs0, rel=1e-3)  # back to the initial value ...
    assert t[kmin] > 10.3 and R_s[-1] > Rs0 + 0.9 * (p.r_0 - Rs0)  # ... then progressing again
    assert y[k10] > 4e-3 and y[-1] < -3e-3  # the tip reverses sign
    C = el.capacitance(st.x[2], p.C_0, p.c_1)
    assert C == pytest.approx(p.C_0, rel=1e-3) and st.x[2] < -0.99


RANDOM = np.random.default_rng(1)


def _random_state(n):
    return [RANDOM.uniform(-0.01, 0.01, n), RANDOM.uniform(-1, 1, n), RANDOM.uniform(-1, 1, n),
            RANDOM.uniform(-1e-3, 1e-3, n), RANDOM.uniform(-5e-3, 5e-3, n), RANDOM.uniform(-0.1, 0.1, n)]


def test_float_numpy_and_casadi_agree():
    ca = pytest.importorskip("casadi")
    n = 50
    X = _random_state(n)
    Vs = RANDOM.uniform(-2, 2, n)
    p = P.replace(R_series=10.0)
    xs = ca.SX.sym("x", 6)
    vs = ca.SX.sym("V")
    f_rhs = ca.Function("f", [xs, vs], [ca.vertcat(*rhs([xs[k] for k in range(6)], vs, p))])
    a_sym = algebraic([xs[k] for k in range(6)], vs, p)
    f_alg = ca.Function("g", [xs, vs], [ca.vertcat(*a_sym)])
    np_rhs = np.array(rhs(X, Vs, p))
    np_alg = np.array(algebraic(X, Vs, p))
    for k in range(n):
        xk = [float(c[k]) for c in X]
        fl = np.array(rhs(xk, float(Vs[k]), p))
        cs = np.array(f_rhs(xk, Vs[k])).ravel()
        scale = np.maximum(np.abs(fl), 1e-30)
        assert np.all(np.abs(fl - cs) <= 1e-12 * scale + 1e-300)
        assert np.all(np.abs(fl - np_rhs[:, k]) <= 1e-12 * scale + 1e-300)
        fa = np.array(algebraic(xk, float(Vs[k]), p))
        ga = np.array(f_alg(xk, Vs[k])).ravel()
        assert np.allclose(fa, ga, rtol=1e-12, atol=0) and np.allclose(fa, np_alg[:, k], rtol=1e-12, atol=0)
    # profile and identification-form functions
    K = ca.SX.sym("K")
    xi = 0.7
    f_prof = ca.Function("p", [K], [me.large_profile_unit(xi, K), me.load_number_for_tip(K * P.L, P.L)])
    T = ca.SX.sym("t")
    f_coef = ca.Function("c", [T], [ca.vertcat(*el.step_response_coefficients(T, P))])
    for Kv in RANDOM.uniform(-0.6, 0.6, 10):
        y_c, k_c = (float(v) for v in f_prof(Kv))
        assert y_c == pytest.approx(me.large_profile_unit(xi, float(Kv)), rel=1e-12)
        assert k_c == pytest.approx(me.load_number_for_tip(float(Kv) * P.L, P.L), rel=1e-12)
    for tv in RANDOM.uniform(0, 40, 10):
        assert np.allclose(np.array(f_coef(tv)).ravel(), el.step_response_coefficients(float(tv), P), rtol=1e-12)


@pytest.mark.parametrize(
    "name,value,fragment",
    [("R_p", -1.0, "[1e-06, 1e+12]"), ("r_0", 0.0, "[1e-06, 1e+12]"), ("C_0", -0.1, "[1e-12, 1e+06]"),
     ("L", 0.0, "[0.0001, 1]"), ("h", -2e-4, "[1e-06, 0.01]"), ("r_1", -0.5, "[0, 1e+06]"),
     ("c_1", -1e-3, "[0, 1e+06]"), ("E", float("nan"), "[1000, 1e+13]")],
)
def test_invalid_parameters_are_named_with_value_and_range(name, value, fragment):
    with pytest.raises(ValueError) as err:
        IPMCParams(**{name: value}).validated()
    msg = str(err.value)
    assert name in msg and repr(value) in msg and fragment in msg
    with pytest.raises(ValueError, match=name):
        PlantStepper(IPMCParams(**{name: value}))


def test_non_finite_voltage_is_rejected_and_state_kept():
    st = PlantStepper(P)
    st.advance(0.1, 0.01)
    before = list(st.x)
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(ValueError, match="not finite"):
            st.advance(bad, 1e-3)
        with pytest.raises(ValueError, match="not finite"):
            check_voltage(bad)
    assert st.x == before


def test_specimens_follow_the_geometric_laws():
    A, B, C = specimen("A"), specimen("B"), specimen("C")
    assert A == IPMCParams()
    assert (B.L, C.L) == (0.02, 0.01)
    assert B.R_p == pytest.approx(2 * A.R_p) and C.r_0 == pytest.approx(4 * A.r_0)  # (3.1), (3.3)
    assert B.C_0 == pytest.approx(A.C_0 / 2)
    assert C.k_y == pytest.approx(A.k_y / 64)
    wA, wC = (me.mode_frequency(s.E, s.rho, s.L, s.h) for s in (A, C))
    assert wC == pytest.approx(16 * wA)
    # RC time constants are size-independent, so B settles like A, at (L_B/L_A)^4 of A's deflection
    yB = algebraic(steady_state(V_STEP, B), V_STEP, B).y_tip
    assert yB == pytest.approx(4.5e-3 / 16, rel=1e-9)
    # section 6.2: halving the length divides the settled deflection by 16, per length by 8, per volume by 8
    yA = algebraic(steady_state(V_STEP, A), V_STEP, A).y_tip
    assert me.normalised_per_length(yB, B.L) == pytest.approx(me.normalised_per_length(yA, A.L) / 8)
    assert me.normalised_per_volume(yB, B.L, B.w, B.h) == pytest.approx(me.normalised_per_volume(yA, A.L, A.w, A.h) / 8)
    with pytest.raises(ValueError, match="specimen 'D'"):
        specimen("D")


def test_every_parameter_has_a_spec_and_its_default_is_in_range():
    import dataclasses

    numeric = {f.name for f in dataclasses.fields(IPMCParams) if f.name != "beam"}
    assert set(PARAMETERS) == numeric  # no parameter without unit and range, no spec without a parameter
    for s in ("A", "B", "C"):
        specimen(s).validated()  # every specimen's defaults are inside the declared ranges


@pytest.mark.slow  # ~3-6 s: the full suite's
def test_stepper_matches_solve_ivp_on_the_plant_rhs_for_arbitrary_input():
    """The FMU's exponential integrator against scipy on models.plant.rhs (series resistor, beam, sine)."""
    p = P.replace(R_series=10.0, zeta=0.3)

    def V_of_t(t):
        return 0.3 * math.sin(2 * math.pi * 0.6 * t) + (0.2 if t > 2.0 else 0.0)

    dt = 1e-3
    out, st = simulate(p, V_of_t, 5.0, dt=dt)
    t_grid = np.arange(0.0, 5.0 + 1e-12, dt)
    ys = [np.array(REST)]
    x = np.array(REST)
    for k in range(len(t_grid) - 1):  # zero-order hold like the FMU, one solve per held interval
        Vk = V_of_t(t_grid[k])
        sol = solve_ivp(lambda t, xx, Vk=Vk: rhs(list(xx), Vk, p), (t_grid[k], t_grid[k + 1]), x, rtol=1e-10,
                        atol=1e-14, method="LSODA")
        x = sol.y[:, -1]
        if (k + 1) % 100 == 0:
            ys.append(x.copy())
    ref = np.array(ys)
    ours = out[::100]
    y_ref = np.array([algebraic(list(r), V_of_t(t), p).y_tip for r, t in zip(ref, out[::100, 0], strict=True)])
    i_ref = np.array([algebraic(list(r), V_of_t(t - dt), p).i for r, t in zip(ref, out[::100, 0], strict=True)])
    assert np.max(np.abs(ours[:, 2] - y_ref)) < 1e-4 * np.max(np.abs(y_ref))
    assert np.max(np.abs(ours[1:, 1] - i_ref[1:])) < 1e-4 * np.max(np.abs(i_ref))


# every public model function of models.electrical and models.mechanical, with a generator of
# arguments, evaluated on floats, numpy arrays and casadi symbols
MODEL_FUNCTIONS = {
    "electrical.polarity": (el.polarity, lambda r: (r.uniform(-1, 1), 5e-3)),
    "electrical.migration_rate": (el.migration_rate, lambda r: (r.uniform(-1, 1), r.uniform(-1, 1), 0.9, 5e-3)),
    "electrical.abs_migration_rate": (el.abs_migration_rate,
                                      lambda r: (r.uniform(-1, 1), r.uniform(-1, 1), 0.9, 5e-3)),
    "electrical.series_resistance": (el.series_resistance, lambda r: (r.uniform(-1, 1), 91.3, 0.1)),
    "electrical.capacitance": (el.capacitance, lambda r: (r.uniform(-1, 1), 0.044, 0.1)),
    "electrical.series_resistance_step": (el.series_resistance_step, lambda r: (r.uniform(0, 40), 91.3, 0.1, 0.9)),
    "electrical.capacitance_step": (el.capacitance_step, lambda r: (r.uniform(0, 40), 0.044, 0.1, 0.6)),
    "electrical.terminal_voltage": (el.terminal_voltage,
                                    lambda r: (r.uniform(-2, 2), r.uniform(-1, 1), r.uniform(80, 95), 351.0, 10.0)),
    "electrical.branch_current": (el.branch_current, lambda r: (r.uniform(-2, 2), r.uniform(-1, 1), r.uniform(80, 95))),
    "electrical.total_current": (el.total_current,
                                 lambda r: (r.uniform(-2, 2), r.uniform(-1, 1), r.uniform(80, 95), 351.0)),
    "electrical.parallel_resistance_geometry": (el.parallel_resistance_geometry,
                                                lambda r: (r.uniform(1, 10), 2e-4, r.uniform(1e-4, 1e-3))),
    "mechanical.quasi_static_tip": (me.quasi_static_tip,
                                    lambda r: (r.uniform(-1, 1), r.uniform(80, 95), r.uniform(-1e-3, 1e-3), 2.18)),
    "mechanical.conductance_work_rate": (lambda V, m: me.conductance_work_rate(V, m, P),
                                         lambda r: (r.uniform(-2, 2), r.uniform(-1, 1))),
    "mechanical.second_moment_per_area": (me.second_moment_per_area, lambda r: (r.uniform(1e-4, 1e-3),)),
    "mechanical.bending_stiffness": (me.bending_stiffness,
                                     lambda r: (r.uniform(1e8, 1e9), 0.01, r.uniform(1e-4, 1e-3))),
    "mechanical.mode_frequency": (me.mode_frequency, lambda r: (r.uniform(1e8, 1e9), 1980.0, r.uniform(0.01, 0.04),
                                                                2e-4)),
    "mechanical.beam_rhs": (lambda *a: me.beam_rhs(*a)[1], lambda r: (r.uniform(-1e-3, 1e-3), r.uniform(-0.1, 0.1),
                                                                      r.uniform(-1e-3, 1e-3), 45.0, 0.1)),
    "mechanical.linear_profile": (me.linear_profile, lambda r: (r.uniform(0, 0.04), r.uniform(0, 1e-3), 0.04, 2e-6)),
    "mechanical.large_slope": (me.large_slope, lambda r: (r.uniform(0, 1), r.uniform(-0.8, 0.8))),
    "mechanical.large_profile": (me.large_profile, lambda r: (r.uniform(0, 0.04), r.uniform(0, 1e-3), 0.04, 1e-6)),
    "mechanical.load_number": (me.load_number, lambda r: (r.uniform(0, 1e-3), 0.04, 1e-6)),
    "mechanical.normalised_per_length": (me.normalised_per_length, lambda r: (r.uniform(-1e-3, 1e-3), 0.04)),
    "mechanical.normalised_per_volume": (me.normalised_per_volume,
                                         lambda r: (r.uniform(-1e-3, 1e-3), 0.04, 0.01, 2e-4)),
}


@pytest.mark.parametrize("name", sorted(MODEL_FUNCTIONS))
def test_each_model_function_agrees_on_floats_numpy_and_casadi(name):
    ca = pytest.importorskip("casadi")
    fn, gen = MODEL_FUNCTIONS[name]
    rng = np.random.default_rng(zlib.crc32(name.encode()))  # the same draws in every process (hash() is salted)
    samples = [gen(rng) for _ in range(20)]
    n_args = len(samples[0])
    syms = [ca.SX.sym(f"a{k}") for k in range(n_args)]
    f_sym = ca.Function("f", syms, [fn(*syms)])
    arrays = [np.array([s[k] for s in samples]) for k in range(n_args)]
    vec = np.asarray(fn(*arrays), dtype=float) * np.ones(len(samples))
    for j, args in enumerate(samples):
        fl = float(fn(*[float(a) for a in args]))
        cs = float(f_sym(*args))
        assert cs == pytest.approx(fl, rel=1e-12, abs=1e-300)
        assert vec[j] == pytest.approx(fl, rel=1e-12, abs=1e-300)


def test_fixed_point_profile_table_matches_the_exact_profile():
    x = np.arange(1, me.N_PROFILE + 1) * P.L / me.N_PROFILE
    worst = 0.0
    for tau in np.r_[np.linspace(-1.0, 1.0, 401), 1e-7, -3e-9]:
        if tau == 0.0:
            continue
        exact, slope = me.profile_for_tip(x, tau * P.L, P.L)  # Newton + 48-point quadrature
        table, slope_t = me.fixed_point_profile(float(tau * P.L), P.L)
        worst = max(worst, float(np.max(np.abs(table - exact))) / abs(tau * P.L), abs(slope_t - slope) / abs(slope))
    assert worst < 1e-11
    held, _ = me.fixed_point_profile(3.0 * P.L, P.L)  # held at |y_tip| = L beyond
    assert held[-1] == pytest.approx(P.L, rel=1e-12)


def test_expm_and_zoh_agree_with_scipy_on_numpy_and_casadi():
    import casadi as ca
    from scipy.linalg import expm as scipy_expm
    from scipy.signal import cont2discrete

    from ipmc_fmu.models.discretise import expm, zoh

    rng = np.random.default_rng(4)
    for scale in (1e-3, 1.0, 5.0, 50.0):  # norms from 1e-3 to ~500: no, one and ~10 squarings
        M = rng.normal(size=(4, 4)) * scale - 3 * scale * np.eye(4)
        ref = scipy_expm(M)
        assert np.allclose(expm(M), ref, rtol=1e-10, atol=1e-14 * np.abs(ref).max())
        S = ca.SX.sym("M", 4, 4)
        assert np.allclose(np.array(ca.Function("e", [S], [expm(S)])(M)), ref, rtol=1e-10,
                           atol=1e-14 * np.abs(ref).max())
    A, B, h = [[0.0, 1.0], [-400.0, -4.0]], [0.0, 400.0], 0.013
    Ad, Bd = zoh(A, B, h)
    Ad_s, Bd_s, *_ = cont2discrete((np.array(A), np.array(B).reshape(2, 1), np.eye(2), np.zeros((2, 1))), h)
    assert np.allclose(Ad, Ad_s, rtol=1e-12) and np.allclose(Bd, Bd_s.ravel(), rtol=1e-12)


def test_any_finite_step_ends_in_bounded_time_at_the_settled_value():
    from ipmc_fmu.models.stepper import N_FINE, substep_plan

    for dt in (1e3, 1e5, 1e7):
        substeps = sum(n for n, _ in substep_plan(dt))  # the work of the step, counted
        assert substeps <= N_FINE + 64, (dt, substeps)
        a = PlantStepper(P).advance(V_STEP, dt)
        assert a.y_tip == pytest.approx(4.5e-3, rel=1e-6)  # section 5.5's settled tip
        assert a.i == pytest.approx(V_STEP / P.R_p, rel=1e-9)  # the capacitor charged: only R_p conducts (3.12)


def test_a_step_length_varying_in_its_last_bits_reuses_the_last_coefficients():
    """Decision N6: h within COEFF_REUSE of the last length reuses its coefficients, as IPMC_native does; a host's
    accumulated times (h = t_(k+1) - t_k) then follow the trajectory of the exact step within 1e-12."""
    from ipmc_fmu.models.stepper import COEFF_REUSE

    p = IPMCParams(R_series=10.0)
    st = PlantStepper(p)
    c1 = st.coefficients(1e-3)
    assert st.coefficients(1e-3 * (1 + 0.5 * COEFF_REUSE)) is c1
    c3 = st.coefficients(1e-3 * (1 + 1e-6))
    assert c3 is not c1 and c3 != c1
    exact, accumulated = PlantStepper(p), PlantStepper(p)
    t = 0.0
    for k in range(5000):
        a = exact.advance(0.5, 1e-3)
        t_next = (k + 1) * 1e-3
        b = accumulated.advance(0.5, t_next - t)
        t = t_next
    assert b.y_tip == pytest.approx(a.y_tip, rel=1e-12) and b.i == pytest.approx(a.i, rel=1e-12)


@pytest.mark.parametrize("changes", [{}, {"R_series": 4.7}, {"beam": False}, {"R_series": 1.0, "zeta": 0.9},
                                     {"specimen": 3}])
def test_the_specialised_step_gives_the_plain_calls_bits(changes):
    """models.specialise's straight-line sub-step against substep + algebraic called as they are, bit for bit."""
    import dataclasses

    changes = dict(changes)
    p = specimen("C") if changes.pop("specimen", None) else IPMCParams()
    p = dataclasses.replace(p, **changes)
    fast, plain = PlantStepper(p), PlantStepper(p)
    assert fast._fast is not None, "the trace fell back to the plain calls"
    plain._fast = None
    rng = np.random.default_rng(7)
    for k in range(400):  # 1 ms steps, a 50 ms step (3 sub-steps) and a long one (fine + doubling sub-steps)
        V, dt = float(rng.uniform(-2.0, 2.0)), (1e-3, 1e-3, 0.05, 1e-3, 120.0)[k % 5]
        a, b = fast.advance(V, dt), plain.advance(V, dt)
        assert repr(tuple(a)) == repr(tuple(b)) and repr(fast.x) == repr(plain.x), (k, V, dt)


def test_a_formula_that_branches_on_a_traced_value_is_refused():
    from ipmc_fmu.models.specialise import NotTraceable, specialise

    def branching(x, k):
        return x * k if x > 0.0 else -x

    f = specialise(lambda x, k: (x * k + 1.0) / k, 1, 4.0)
    assert f(2.0) == ((2.0 * 4.0 + 1.0) / 4.0,)
    with pytest.raises(NotTraceable):
        specialise(branching, 1, 4.0)
