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
from typing import Callable, Dict, Sequence, Tuple

import numpy as np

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


def chapter4_tip(t: np.ndarray) -> np.ndarray:
    """Tip deflection (m) of the chapter 4 power law (4.8) after the 171.4 mV step; NaN where t <= 0."""
    q = CHAPTER4["q2"]
    t = np.asarray(t, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        y_mm = np.where(t > 0, q["c"] + q["a"] * t ** q["b"], np.nan)
    return y_mm * 1e-3


def _first_order(u: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """x' = (u - x)/tau with u held over each sample (exact), from rest; values at the sample ends."""
    from scipy.signal import lfilter

    a = math.exp(-dt / tau)
    return lfilter([1.0 - a], [1.0, -a], u)


def _second_order(u: np.ndarray, dt: float, omega: float, zeta: float) -> np.ndarray:
    """y'' + 2 zeta w y' + w^2 y = w^2 u, u held (zero-order hold, exact), from rest."""
    from scipy.signal import cont2discrete, lfilter

    A = np.array([[0.0, 1.0], [-omega**2, -2 * zeta * omega]])
    B = np.array([[0.0], [omega**2]])
    Ad, Bd, _, _, _ = cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), dt, method="zoh")
    # y_{k+1} = c (zI - Ad)^-1 Bd u_k with c = [1, 0]
    tr, det = Ad[0, 0] + Ad[1, 1], Ad[0, 0] * Ad[1, 1] - Ad[0, 1] * Ad[1, 0]
    b1 = Bd[0, 0]
    b2 = Ad[0, 1] * Bd[1, 0] - Ad[1, 1] * Bd[0, 0]
    return lfilter([0.0, b1, b2], [1.0, -tr, det], np.r_[u, 0.0])[1:]


@dataclass
class Variant:
    """A tip-deflection model: parameter names, initial guesses, and its response to a record."""

    name: str
    equation: str
    params: Tuple[str, ...]
    guess: Tuple[float, ...]
    log_params: Tuple[bool, ...]
    response: Callable[[np.ndarray, np.ndarray, float, Sequence[float], float], np.ndarray]  # (V, i, dt, p, L)
    captures: str


def _kanno(V, i, dt, p, L):
    g, tau = p[:4], p[4:]
    return sum(gj * _first_order(V, dt, tj) for gj, tj in zip(g, tau))


def _xiao(V, i, dt, p, L):
    K_v, tau = p
    return _first_order(K_v * V, dt, tau) * L * L / 2.0


def _mallavarapu_leo(V, i, dt, p, L):
    K_r, omega, zeta = p
    return _second_order(K_r * V, dt, omega, zeta)


def _asaka(V, i, dt, p, L):
    k_1, k_2, tau = p
    s = _first_order(i, dt, tau)
    Q = np.cumsum(i) * dt
    return (2.0 * k_1 * s + k_2 * Q) * L * L / 2.0


VARIANTS: Dict[str, Variant] = {
    "kanno": Variant("kanno", "(2.1) y = sum_j g_j V (1 - e^(-t/tau_j)), 4 real poles",
                     ("g_1", "g_2", "g_3", "g_4", "tau_1", "tau_2", "tau_3", "tau_4"),
                     (5e-3, 5e-3, 5e-3, 5e-3, 0.05, 0.5, 3.0, 20.0), (False,) * 4 + (True,) * 4, _kanno,
                     "several time scales; linear in V; no length scaling"),
    "xiao": Variant("xiao", "(2.2) dK/dt = (K_v V - K)/tau, y = K L^2/2", ("K_v", "tau"), (1.0, 3.0),
                    (False, True), _xiao, "one time scale; linear in V; length through L^2"),
    "mallavarapu_leo": Variant("mallavarapu_leo", "y'' + 2 zeta w y' + w^2 y = K_r w^2 V", ("K_r", "omega", "zeta"),
                               (0.02, 1.0, 1.0), (False, True, True), _mallavarapu_leo,
                               "second order: can overshoot; linear in V; no length scaling"),
    "asaka": Variant("asaka", "(2.12) kappa = 2 k_1 s + k_2 Q, ds/dt = (I - s)/tau, dQ/dt = I, y = kappa L^2/2",
                     ("k_1", "k_2", "tau"), (1e3, 50.0, 10.0), (False, False, True), _asaka,
                     "driven by the current (charge): inherits the electrical nonlinearity"),
}


def _unpack(v: Variant, th: np.ndarray) -> list:
    return [math.exp(x) if lg else x for x, lg in zip(th, v.log_params)]


def fit_variant(name: str, records: Sequence[Tuple[np.ndarray, np.ndarray, np.ndarray]], dt: float,
                L: float) -> Tuple[list, float]:
    """Least-squares parameters of a variant on records (V, i, y_tip); returns (params, relative RMS error)."""
    from scipy.optimize import least_squares

    v = VARIANTS[name]
    scale = max(float(np.max(np.abs(y))) for _, _, y in records)

    def residual(th):
        p = _unpack(v, th)
        return np.concatenate([(v.response(V, i, dt, p, L) - y) / scale for V, i, y in records])

    th0 = np.array([math.log(g) if lg else g for g, lg in zip(v.guess, v.log_params)])
    best = least_squares(residual, th0, method="trf", xtol=1e-10, ftol=1e-10, max_nfev=300)
    err = float(np.sqrt(np.mean(best.fun**2)))
    return _unpack(v, best.x), err


# ---- stepping, as the FMU needs it (numpy only, exact for a held input) ----

VARIANT_IDS = {"physics": 0, "chapter4": 1, "kanno": 2, "xiao": 3, "mallavarapu_leo": 4, "asaka": 5}
PARAMS_FILE = "variant_params.json"


class VariantStepper:
    """Advances one variant over communication steps with V (and the current i) held."""

    def __init__(self, name: str, params: Sequence[float], L: float) -> None:
        if name not in VARIANTS and name != "chapter4":
            raise ValueError(f"model variant {name!r} is unknown; choose one of {', '.join(VARIANT_IDS)}")
        self.name, self.p, self.L = name, [float(v) for v in params], float(L)
        self._zoh: Dict[float, np.ndarray] = {}
        self.reset()

    def reset(self) -> None:
        """Back to rest."""
        self.x = [0.0] * {"chapter4": 2, "kanno": 4, "xiao": 1, "mallavarapu_leo": 2, "asaka": 2}[self.name]
        self.y = 0.0

    def _second_order(self, u: float, dt: float) -> None:
        from .stepper import expm

        E = self._zoh.get(dt)
        if E is None:
            _, omega, zeta = self.p
            M = np.zeros((3, 3))
            M[0, 1], M[1, 0], M[1, 1], M[1, 2] = 1.0, -omega**2, -2 * zeta * omega, omega**2
            E = self._zoh[dt] = expm(M * dt)  # zero-order hold: [z; u] -> exp(M dt) [z; u]
        z0, z1 = self.x
        self.x = [E[0, 0] * z0 + E[0, 1] * z1 + E[0, 2] * u, E[1, 0] * z0 + E[1, 1] * z1 + E[1, 2] * u]

    def step(self, V: float, i: float, dt: float) -> float:
        """Advance by dt; return the tip deflection (m) at the end."""
        name, p, L = self.name, self.p, self.L

        def lag(x, u, tau):
            return u + (x - u) * math.exp(-dt / tau)

        if name == "kanno":
            self.x = [lag(x, g * V, tau) for x, g, tau in zip(self.x, p[:4], p[4:])]
            self.y = sum(self.x)
        elif name == "xiao":
            self.x = [lag(self.x[0], p[0] * V, p[1])]
            self.y = self.x[0] * L * L / 2.0
        elif name == "mallavarapu_leo":
            self._second_order(p[0] * V, dt)
            self.y = self.x[0]
        elif name == "asaka":
            s = lag(self.x[0], i, p[2])
            self.x = [s, self.x[1] + i * dt]
            self.y = (2.0 * p[0] * s + p[1] * self.x[1]) * L * L / 2.0
        else:  # chapter4: time since the voltage was switched on (x[0] = 1 once on), valid for that step only
            on, t = self.x
            if on or V != 0.0:
                on, t = 1.0, t + dt
            self.x = [on, t]
            self.y = max(float(chapter4_tip(np.array([t]))[0]), 0.0) if t > 0 else 0.0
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


if __name__ == "__main__":  # regenerate models/variant_params.json: python -m models.variants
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
