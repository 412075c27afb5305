"""Model variants of the tip deflection: thesis chapter 4 and the literature models of chapter 2.

IPMC.fmu selects one with its parameter `variant`; the MPC predicts with one through
`ipmc control --prediction-model NAME`; docs/models.md compares them.

Each variant maps a voltage record (and, for Asaka, the current) sampled at dt to the tip
deflection, from rest.  The literature models are linear or nearly so and are written as
small state-space systems; their parameters are identified from the physics model's step
responses at several voltages (`fit_variant`), so every variant describes the same specimen.

* kanno (2.1): y = A e^-at + B e^-bt + C e^-ct + D e^-dt + E for a step: four real poles,
  Y/V = sum_j g_j / (1 + s tau_j).
* xiao (2.2): dK/dt = (K_v V - K) / tau, tip y = K L^2 / 2 (uniform curvature of length L).
* mallavarapu_leo: second-order state space y'' + 2 zeta w y' + w^2 y = K_r w^2 V.
* asaka (2.12): kappa = 2 k_1 I (1 - e^(-t/tau)) + k_2 I t for a current step I, i.e.
  ds/dt = (I - s)/tau, dQ/dt = I, kappa = 2 k_1 s + k_2 Q, y = kappa L^2 / 2.
* chapter4 (4.3), (4.8): the control-oriented power law of the tip after a step from rest,
  q_2(t) = c_2 + a_2 t^b with the published c_2 = 7.99 mm, a_2 = -5.55 mm, b = -0.2 (OCR
  "7.99 - 5.55t^-0.2"); the slope and curvature laws (4.10)-(4.12) with their published
  coefficients are in CHAPTER4.  Valid only for the calibration step (171.4 mV from rest) and
  t > (a_2/c_2)^(1/-b) = 0.16 s, where q_2 > 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Dict, Sequence, Tuple

import numpy as np

from .backend import ops
from .discretise import zoh

# scipy only where records are fitted or filtered: the FMU, which imports this module, needs numpy only

# (4.3) q_i = a_i t^b_i + c_i with the published coefficients (4.8), (4.10), (4.11), (4.12);
# units: q_2 in mm, q_3 (slope) 1, q_4, q_5 as printed.  Exponent b = -0.2 throughout (OCR "702",
# "°2", "7%2" read as t^-0.2, the only exponent consistent with Fig. 18's rise over 35 s).
CHAPTER4 = {
    "q2": {"c": 7.99, "a": -5.55, "b": -0.2, "eq": "(4.8)"},
    "q3": {"c": 0.171, "a": -0.123, "b": -0.2, "eq": "(4.10)"},
    "q4": {"c": -0.063, "a": 0.043, "b": -0.2, "eq": "(4.11)"},
    "q5": {"c": -0.008, "a": 0.01, "b": -0.2, "eq": "(4.12), arbitrary per the thesis"},
}


def chapter4_power_law(t: Any) -> Any:
    """Tip deflection (m) of the chapter 4 power law (4.8), q_2 = c_2 + a_2 t^b, for t > 0 (any backend)."""
    q = CHAPTER4["q2"]
    return (q["c"] + q["a"] * t ** q["b"]) * 1e-3


def chapter4_unit_step(t: np.ndarray) -> np.ndarray:
    """The chapter-4 tip per volt (m/V) t s after a voltage step: (4.8) scaled by the 171.4 mV it was fitted at.

    The power law is the thesis's control-oriented model of the tip (4.3), (4.8); read as the step response of
    a linear system (docs/model.md section 9), it gives the voltage of the thesis's open-loop method. Zero
    until the law turns positive (t <= 0.16 s).
    """
    from .parameters import V_STEP_THESIS

    t = np.asarray(t, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        y = np.where(t > 0, chapter4_power_law(np.maximum(t, 1e-300)), 0.0)
    return np.maximum(y, 0.0) / V_STEP_THESIS


def chapter4_tip(t: np.ndarray) -> np.ndarray:
    """Tip deflection (m) of the chapter 4 power law (4.8) after the 171.4 mV step; NaN where t <= 0."""
    t = np.asarray(t, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(t > 0, chapter4_power_law(t), np.nan)


@dataclass(frozen=True)
class Variant:
    """A tip-deflection model: its parameters and its continuous linear model dz/dt = A z + B u, y = c z."""

    name: str
    equation: str
    params: Tuple[str, ...]
    guess: Tuple[float, ...]
    log_params: Tuple[bool, ...]
    n_states: int
    driven_by: str  # "V" (the applied voltage) or "i" (the current)
    state_space: Callable[[Sequence[Any], Any], Tuple[list, list, list]]  # (params, L) -> (A, B, c)
    captures: str

    def response(self, V: np.ndarray, i: np.ndarray, dt: float, p: Sequence[float], L: float) -> np.ndarray:
        """Tip deflection at the end of each sample for V (or i) held over it, from rest."""
        from scipy.signal import lfilter

        Ad, Bd, c = (np.array(m, dtype=float) for m in discrete_model(self.name, p, L, dt))
        u = np.asarray(i if self.driven_by == "i" else V, dtype=float)
        lam, T = np.linalg.eig(Ad)  # modal form: one exact first-order recurrence per mode
        if np.linalg.cond(T) > 1e8:  # (nearly) defective: step the state space sample by sample
            z, y = np.zeros(len(Bd)), np.empty(len(u))
            for k, uk in enumerate(u):
                z = Ad @ z + Bd * uk
                y[k] = c @ z
            return y
        b_modal, c_modal = np.linalg.solve(T, Bd.astype(complex)), c @ T
        y = np.zeros(len(u), dtype=complex)
        for j in range(len(lam)):  # w_{k+1} = lam w_k + b u_k, y_{k+1} = c T w_{k+1}
            y += c_modal[j] * lfilter([b_modal[j]], [1.0, -lam[j]], u)
        return y.real


def _diag(values: Sequence[Any]) -> list:
    return [[v if r == c else 0.0 for c in range(len(values))] for r, v in enumerate(values)]


def _kanno(p, L):  # four first-order lags g_j / (1 + s tau_j)
    g, tau = p[:4], p[4:]
    return _diag([-1.0 / t for t in tau]), [gj / t for gj, t in zip(g, tau, strict=True)], [1.0] * 4


def _xiao(p, L):  # curvature K: dK/dt = (K_v V - K) / tau, y = K L^2 / 2
    K_v, tau = p
    return [[-1.0 / tau]], [K_v / tau], [L * L / 2.0]


def _mallavarapu_leo(p, L):  # y'' + 2 zeta w y' + w^2 y = K_r w^2 V
    K_r, omega, zeta = p
    return [[0.0, 1.0], [-omega * omega, -2.0 * zeta * omega]], [0.0, omega * omega * K_r], [1.0, 0.0]


def _asaka(p, L):  # ds/dt = (I - s)/tau, dQ/dt = I, kappa = 2 k_1 s + k_2 Q, y = kappa L^2 / 2
    k_1, k_2, tau = p
    return [[-1.0 / tau, 0.0], [0.0, 0.0]], [1.0 / tau, 1.0], [k_1 * L * L, k_2 * L * L / 2.0]


VARIANTS: Dict[str, Variant] = {
    "kanno": Variant("kanno", "(2.1) y = sum_j g_j V (1 - e^(-t/tau_j)), 4 real poles",
                     ("g_1", "g_2", "g_3", "g_4", "tau_1", "tau_2", "tau_3", "tau_4"),
                     (5e-3, 5e-3, 5e-3, 5e-3, 0.05, 0.5, 3.0, 20.0), (False,) * 4 + (True,) * 4, 4, "V", _kanno,
                     "several time scales; linear in V; no length scaling"),
    "xiao": Variant("xiao", "(2.2) dK/dt = (K_v V - K)/tau, y = K L^2/2", ("K_v", "tau"), (1.0, 3.0),
                    (False, True), 1, "V", _xiao, "one time scale; linear in V; length through L^2"),
    "mallavarapu_leo": Variant("mallavarapu_leo", "y'' + 2 zeta w y' + w^2 y = K_r w^2 V", ("K_r", "omega", "zeta"),
                               (0.02, 1.0, 1.0), (False, True, True), 2, "V", _mallavarapu_leo,
                               "second order: can overshoot; linear in V; no length scaling"),
    "asaka": Variant("asaka", "(2.12) kappa = 2 k_1 s + k_2 Q, ds/dt = (I - s)/tau, dQ/dt = I, y = kappa L^2/2",
                     ("k_1", "k_2", "tau"), (1e3, 50.0, 10.0), (False, False, True), 2, "i", _asaka,
                     "driven by the current (charge): inherits the electrical nonlinearity"),
}

# The one table of tip models: FMU parameter `variant` = index, and the state count of each.
VARIANT_IDS = {"physics": 0, "chapter4": 1, **{name: 2 + k for k, name in enumerate(VARIANTS)}}
VARIANT_STATES = {"physics": 0, "chapter4": 2, **{name: v.n_states for name, v in VARIANTS.items()}}


def discrete_model(name: str, p: Sequence[Any], L: Any, dt: Any, dt_max: Any = None) -> Tuple[list, list, list]:
    """(Ad, Bd, c) of a linear variant for its input held over dt (exact, models.discretise.zoh; dt_max: a bound
    on a symbolic dt)."""
    A, B, c = VARIANTS[name].state_space(p, L)
    Ad, Bd = zoh(A, B, dt, dt_max)
    return Ad, Bd, c


def variant_update(name: str, x: Sequence[Any], V: Any, i: Any, dt: Any,
                   model: Tuple[list, list, list]) -> Tuple[list, Any]:
    """One step of a variant with its input held: (x_next, tip deflection y); model from discrete_model."""
    if name == "chapter4":  # time since the voltage was switched on (x[0] = 1 once on), valid for that step only
        o = ops(V, x[1])
        on = o.where(x[0] != 0.0, 1.0, o.where(V != 0.0, 1.0, 0.0))
        t = x[1] + on * dt
        y = o.where(t > 0.0, o.fmax(chapter4_power_law(o.fmax(t, 1e-300)), 0.0), 0.0)
        return [on, t], y
    Ad, Bd, c = model
    u = i if VARIANTS[name].driven_by == "i" else V
    n = len(Bd)
    x1 = [sum(Ad[r][k] * x[k] for k in range(n)) + Bd[r] * u for r in range(n)]
    return x1, sum(c[k] * x1[k] for k in range(n))


def _unpack(v: Variant, th: np.ndarray) -> list:
    return [math.exp(x) if lg else x for x, lg in zip(th, v.log_params, strict=True)]


def fit_variant(name: str, records: Sequence[Tuple[np.ndarray, np.ndarray, np.ndarray]], dt: float,
                L: float) -> Tuple[list, float]:
    """Least-squares parameters of a variant on records (V, i, y_tip); returns (params, relative RMS error)."""
    from scipy.optimize import least_squares

    v = VARIANTS[name]
    scale = max(float(np.max(np.abs(y))) for _, _, y in records)

    def residual(th):
        p = _unpack(v, th)
        return np.concatenate([(v.response(V, i, dt, p, L) - y) / scale for V, i, y in records])

    th0 = np.array([math.log(g) if lg else g for g, lg in zip(v.guess, v.log_params, strict=True)])
    best = least_squares(residual, th0, method="trf", xtol=1e-10, ftol=1e-10, max_nfev=300)
    err = float(np.sqrt(np.mean(best.fun**2)))
    return _unpack(v, best.x), err


# ---- stepping, as the FMU needs it (numpy only) ----

PARAMS_FILE = "variant_params.json"


class VariantStepper:
    """Advances one variant over communication steps with V (and the current i) held (floats)."""

    def __init__(self, name: str, params: Sequence[float], L: float) -> None:
        if name not in VARIANT_STATES or name == "physics":
            raise ValueError(f"model variant {name!r} is unknown; choose one of {', '.join(VARIANT_IDS)}")
        self.name, self.p, self.L = name, [float(v) for v in params], float(L)
        self._models: Dict[float, Tuple[list, list, list]] = {}
        self.reset()

    def reset(self) -> None:
        """Back to rest."""
        self.x = [0.0] * VARIANT_STATES[self.name]
        self.y = 0.0

    def _model(self, dt: float):
        if self.name == "chapter4":
            return None
        m = self._models.get(dt)
        if m is None:
            Ad, Bd, c = discrete_model(self.name, self.p, self.L, dt)
            m = ([[float(v) for v in row] for row in Ad], [float(v) for v in Bd], [float(v) for v in c])
            if len(self._models) > 64:  # variable step sizes: keep the cache bounded
                self._models.clear()
            self._models[dt] = m
        return m

    def step(self, V: float, i: float, dt: float) -> float:
        """Advance by dt; return the tip deflection (m) at the end."""
        x, y = variant_update(self.name, self.x, V, i, dt, self._model(dt))
        self.x, self.y = [float(v) for v in x], float(y)
        return self.y


def fit_all(p, dt: float = 1e-2, duration: float = 40.0, voltages=(0.1, 0.1714, 0.3)) -> Dict[str, dict]:
    """Fit every literature variant to the physics model's step responses for parameters p."""
    from .trajectory import simulate_record

    n = int(round(duration / dt))
    recs = []
    for V0 in voltages:
        V = np.full(n, V0)
        s = simulate_record(V, dt, p)
        recs.append((V, s["i"], s["y_tip"]))
    out = {}
    for name in VARIANTS:
        params, err = fit_variant(name, recs, dt, p.L)
        out[name] = {"params": [float(v) for v in params], "fit_error": err}
    return out


def load_fitted(specimen_name: str, directory=None) -> Dict[str, dict]:
    """The shipped fitted parameters of the variants for specimen A, B or C (models/variant_params.json)."""
    import json
    import os

    here = directory or os.path.dirname(os.path.abspath(__file__))
    with open(os.path.join(here, PARAMS_FILE), encoding="utf-8") as fh:
        return json.load(fh)[specimen_name]


if __name__ == "__main__":  # regenerate models/variant_params.json: python -m ipmc_fmu.models.variants
    import json
    import os

    from .specimens import TABLE_2, specimen

    table = {s: fit_all(specimen(s)) for s in TABLE_2}
    with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), PARAMS_FILE), "w", encoding="utf-8") as fh:
        json.dump(table, fh, indent=1)
    print(json.dumps({s: {k: round(v["fit_error"], 5) for k, v in t.items()} for s, t in table.items()}))


# ---- the chapter-4 control-oriented state space (4.1)-(4.18) ----


def chapter4_vector_field(t: float, q: Sequence[float], V: float, p, delta: float = 0.0):
    """dq/dt = F(q, t) + g(q, t) V + Delta of (4.17) for q = (i, q_2, q_3, q_4, q_5), t since the step.

    * q_1 = i: the electrical model in the thesis's identification form (3.15)-(3.18),
      di/dt = (Phi(t) V - Psi(t) i) / Theta, the only place V enters (g = (Phi/Theta, 0, 0, 0, 0));
    * q_2..q_5 (deflection and its x-derivatives at the tip, (4.1)): the reduction trick (4.5)
      applied to the power laws (4.3): dq_j/dt = b_j (q_j - c_j) / t, coefficients (4.8)-(4.12);
    * Delta acts on q_5, whose law the thesis calls arbitrary (4.12), as in (4.17).
    q_6 (the fourth x-derivative) is, in the thesis's words, "pass through unknown quantity",
    estimated from the other states; it is not part of the vector field.  Valid for the
    calibration step from rest (t > 0.16 s), like the power laws it is built from.
    """
    from .electrical import step_response_coefficients

    theta, psi, phi = step_response_coefficients(t, p)
    i = q[0]
    dq = [(phi * V - psi * i) / theta]
    for j, key in enumerate(("q2", "q3", "q4", "q5"), start=1):
        c = CHAPTER4[key]
        dq.append(c["b"] * (q[j] - c["c"]) / t)
    dq[4] += delta
    return dq


def chapter4_output(q: Sequence[float]) -> float:
    """The controlled output (4.14), (4.18): y = q_2, in m (the laws are in mm)."""
    return q[1] * 1e-3
