"""Fixed-input time stepping of the plant: the one sub-step scheme of the FMUs, numeric and symbolic.

Over a communication step the input V is held (zero-order hold).  `substep_plan`
splits the step into sub-steps, and `substep` advances one of them by an
exponential integrator fit for the stiffness of every part of `models.plant.rhs`:

* migration states (gen. 3.8/3.9): dm/dt = beta (s - m) is linear with constant s
  while the terminal voltage V_s is constant, so m(t + h) = s + (m - s) e^(-beta h)
  is exact (R_series = 0); with R_series > 0, s is taken at the mean terminal voltage
  of the sub-step (predictor-corrector, second order);
* conductance work (gen. 3.19): dw/dt = V_s (r_1/r_0) d|m_r|/dt integrates to
  w + V_s (r_1/r_0) (|m_r(t+h)| - |m_r(t)|), exact for constant V_s;
* charge (3.10)-(3.13): dq/dt = (V - k q/C)/(G R_s) with k = 1 + R_series/R_p,
  G = 1 + R_series (1/R_p + 1/R_s) is linear in q; with R_s and C frozen at the
  sub-step midpoint it is solved exactly (exponential midpoint rule, second order,
  A-stable: any RC time constant, however small, is stable);
* first bending mode: linear, advanced exactly for a quasi-static tip that varies
  linearly over the sub-step (first-order hold, `models.discretise.foh`).

The same functions evaluate on floats (`PlantStepper`, the Python FMU) and on casadi
symbols (the generated C of IPMC_native.fmu, `fmu_src/build/plant_codegen.py`);
`models.trajectory` solves the same updates as recurrences over a whole record.

Sub-step plan: steps up to `FINE_SPAN` (50 s) are split into equal sub-steps of at most
`H_MAX` (20 ms).  A longer step does its first 50 s so, and the rest in sub-steps that
double in length (40 ms, 80 ms, ...): the cost grows with the logarithm of the step
(a 1e7 s step is 2529 sub-steps), and every part of the scheme stays stable for any
sub-step; by then the held-input transients of Table-1-like rates have long settled.

`tests/test_model.py` checks it against scipy's solve_ivp on `models.plant.rhs`.
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

from .backend import is_symbolic, ops
from .discretise import foh
from .electrical import capacitance, polarity, series_resistance, terminal_voltage
from .mechanical import mode_frequency, quasi_static_tip
from .parameters import IPMCParams
from .plant import REST, Algebraic, algebraic

H_MAX = 0.02  # s, longest sub-step of an ordinary step
N_FINE = 2500  # sub-steps of H_MAX before a long step switches to doubling sub-steps
FINE_SPAN = N_FINE * H_MAX  # s
N_COEFFS = 12  # er, ec, er2, ec2, then the two rows (Phi_i1, Phi_i2, G0_i, G1_i) of the bending mode
# A sub-step reuses the coefficients of the last length within this relative difference (Decision N6): hosts that
# take h = t_(k+1) - t_k from accumulated times vary it in its last bits, growing with t / h
COEFF_REUSE = 1e-9


def substep_plan(dt: float) -> List[Tuple[int, float]]:
    """[(count, length)] of the sub-steps of a communication step dt (see the module doc)."""
    n = max(1, int(math.ceil(dt / H_MAX - 1e-9)))
    if n <= N_FINE:
        return [(n, dt / n)]
    plan = [(N_FINE, H_MAX)]
    rest, h = dt - FINE_SPAN, 2.0 * H_MAX
    while rest > 2.0 * h:
        plan.append((1, h))
        rest -= h
        h *= 2.0
    plan.append((1, rest))
    return plan


def substep_coefficients(p: Any, h: Any, omega: Any = None, h_max: Any = None,
                         omega_max: Optional[float] = None) -> Tuple[Any, ...]:
    """Everything of a sub-step that depends only on its length h (N_COEFFS values; h_max bounds a symbolic h,
    omega_max a symbolic mode frequency)."""
    o = ops(h, p.beta_r, p.beta_c, p.beam)
    electrical = (o.exp(-p.beta_r * h), o.exp(-p.beta_c * h), o.exp(-0.5 * p.beta_r * h),
                  o.exp(-0.5 * p.beta_c * h))
    hold = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)  # beam = false: eta, eta_dot stay as they are
    if not is_symbolic(p.beam) and not p.beam:
        return electrical + hold
    om = mode_frequency(p.E, p.rho, p.L, p.h) if omega is None else omega

    def mode(w):  # first mode (M3): d/dt (eta, eta_dot) = A (eta, eta_dot) + B y_qs
        return [[0.0, 1.0], [-w * w, -2.0 * p.zeta * w]], [0.0, w * w]

    Phi, G0, G1 = foh(*mode(om), h, h_max, None if omega_max is None else mode(omega_max))
    beam = (Phi[0][0], Phi[0][1], G0[0], G1[0], Phi[1][0], Phi[1][1], G0[1], G1[1])
    if is_symbolic(p.beam):
        beam = tuple(o.where(p.beam, v, held) for v, held in zip(beam, hold, strict=True))
    return electrical + beam


def terminal(q: Any, V: Any, m_r: Any, m_c: Any, p: Any) -> Any:
    """Terminal voltage V_s at state (q, m_r, m_c) for the applied V."""
    if type(p.R_series) is float and p.R_series == 0.0:  # the formula gives V exactly; skip it on floats
        return V
    R = series_resistance(m_r, p.r_0, p.r_1)  # (3.8)
    return terminal_voltage(V, q / capacitance(m_c, p.C_0, p.c_1), R, p.R_p, p.R_series)


def charge_relaxation(V: Any, m_r: Any, m_c: Any, h: Any, p: Any) -> Tuple[Any, Any]:
    """(a, q_inf) with q(t + h) = q_inf + (q - q_inf) a: the charge (3.10)-(3.13) with R_s, C frozen."""
    R = series_resistance(m_r, p.r_0, p.r_1)  # (3.8)
    C = capacitance(m_c, p.C_0, p.c_1)  # (3.9)
    k = 1.0 + p.R_series / p.R_p
    G = 1.0 + p.R_series * (1.0 / p.R_p + 1.0 / R)
    return ops(V, R, C).exp(-h * k / (G * R * C)), C * V / k


def relax(m: Any, target: Any, decay: Any) -> Any:
    """Exact update of dm/dt = beta (target - m) over a step with decay = e^(-beta h) (gen. 3.8/3.9)."""
    return target + (m - target) * decay


def work_increment(V_s: Any, m_r0: Any, m_r1: Any, p: Any) -> Any:
    """Change of w over a step with V_s constant: V_s (r_1/r_0) (|m_r(t+h)| - |m_r(t)|) (gen. 3.19), exact."""
    return V_s * (p.r_1 / p.r_0) * (abs(m_r1) - abs(m_r0))


def _migrate_and_charge(q, mr, mc, V, s, c, h, p):
    a, q_inf = charge_relaxation(V, relax(mr, s, c[2]), relax(mc, s, c[3]), h, p)  # midpoint R_s, C
    return relax(mr, s, c[0]), relax(mc, s, c[1]), q_inf + (q - q_inf) * a


def substep(x: Sequence[Any], y0: Any, V: Any, p: Any, c: Sequence[Any], h: Any,
            corrector: bool = True) -> Tuple[Tuple[Any, ...], Any]:
    """One sub-step of length h: (x(t + h), y_qs(t + h)) from x(t), y_qs(t) = y0 and V held.

    corrector=False skips the corrector, which changes nothing when R_series = 0 (V_s = V).
    """
    q, mr, mc, w, eta, deta = x
    Vs0 = terminal(q, V, mr, mc, p)
    s = polarity(Vs0, p.V_sign)
    mr1, mc1, q1 = _migrate_and_charge(q, mr, mc, V, s, c, h, p)
    Vs = Vs0
    if corrector:  # V_s moves with v_C: polarity at the mean terminal voltage
        Vs = 0.5 * (Vs0 + terminal(q1, V, mr1, mc1, p))
        mr1, mc1, q1 = _migrate_and_charge(q, mr, mc, V, polarity(Vs, p.V_sign), c, h, p)
    w1 = w + work_increment(Vs, mr, mr1, p)
    y1 = quasi_static_tip(q1 / capacitance(mc1, p.C_0, p.c_1), series_resistance(mr1, p.r_0, p.r_1), w1, p.k_y)
    du = y1 - y0
    eta1 = c[4] * eta + c[5] * deta + c[6] * y0 + c[7] * du
    deta1 = c[8] * eta + c[9] * deta + c[10] * y0 + c[11] * du
    return (q1, mr1, mc1, w1, eta1, deta1), y1


def quasi_static_at(x: Sequence[Any], p: Any) -> Any:
    """y_qs of a state (3.19)."""
    return quasi_static_tip(x[0] / capacitance(x[2], p.C_0, p.c_1), series_resistance(x[1], p.r_0, p.r_1),
                            x[3], p.k_y)


class PlantStepper:
    """Integrates the plant over communication steps of any length with V held (floats)."""

    def __init__(self, p: IPMCParams) -> None:
        self.p = p.validated()
        self.omega = float(mode_frequency(p.E, p.rho, p.L, p.h))
        self._coeffs: Dict[float, Tuple[float, ...]] = {}
        self._last: Optional[Tuple[float, Tuple[float, ...]]] = None  # (length, coefficients) of the last sub-step
        self._corrector = p.R_series != 0.0
        self._plan: Tuple[float, List[Tuple[int, float]]] = (math.nan, [])  # (dt, substep_plan(dt)) of the last dt
        self._fast = self._specialised()
        self.reset()
        rest = algebraic(self.x, 0.0, p)
        if not all(math.isfinite(v) for v in rest):
            raise ValueError("the parameter set gives non-finite outputs at rest (over- or underflow); "
                             "check for extreme values")

    def _specialised(self) -> Optional[Tuple[Any, Any]]:
        """(sub-step, last sub-step with the outputs) as straight-line code for these parameters (models.specialise).

        None (the plain calls) if the trace is not possible or does not give the plain calls' bits at a test point.
        """
        from .specialise import NotTraceable, specialise

        p, corr, n = self.p, self._corrector, 9 + N_COEFFS

        def sub(q, mr, mc, w, eta, deta, y0, V, h, *c):
            return substep((q, mr, mc, w, eta, deta), y0, V, p, c, h, corr)

        def last(q, mr, mc, w, eta, deta, y0, V, h, *c):
            x1, y1 = substep((q, mr, mc, w, eta, deta), y0, V, p, c, h, corr)
            return x1, y1, algebraic(x1, V, p)

        try:
            fast = specialise(sub, n), specialise(last, n)
            x0, V, h = (1e-4, 0.3, -0.2, 1e-3, 1e-4, 1e-3), 0.25, 1e-3
            c = self.coefficients(h)
            y0 = quasi_static_at(x0, p)
            plain = substep(x0, y0, V, p, c, h, corr)
            plain = (*plain[0], plain[1], *algebraic(plain[0], V, p))
            if repr(fast[1](*x0, y0, V, h, *c)) != repr(plain):
                return None
            return fast
        except (NotTraceable, ArithmeticError, ValueError):
            return None

    def reset(self, x: Sequence[float] = REST) -> None:
        """Set the state (default: at rest)."""
        self.x: List[float] = [float(v) for v in x]
        self._y_qs = quasi_static_at(self.x, self.p)

    def coefficients(self, h: float) -> Tuple[float, ...]:
        """Sub-step coefficients for length h (cached; those of the last length within COEFF_REUSE), checked finite."""
        last = self._last
        if last is not None and abs(last[0] - h) <= COEFF_REUSE * h:
            return last[1]
        c = self._coeffs.get(h)
        if c is None:
            c = tuple(float(v) for v in substep_coefficients(self.p, h, self.omega))
            if not all(math.isfinite(v) for v in c):
                raise ValueError(f"the bending mode ({self.omega / (2 * math.pi):.3g} Hz, zeta = {self.p.zeta!r}) "
                                 f"cannot be discretised over {h!r} s; use a smaller step or beam = false")
            if len(self._coeffs) > 64:  # variable step sizes: keep the cache bounded
                self._coeffs.clear()
            self._coeffs[h] = c
        self._last = (h, c)
        return c

    def advance(self, V: float, dt: float) -> Algebraic:
        """Advance the state by dt (s) with V held; return the algebraic outputs at the end."""
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"step size dt = {dt!r} s must be finite and > 0")
        if not math.isfinite(V):
            raise ValueError(f"input V = {V!r} V is not finite; a finite voltage in V is required")
        x, y, p, corr = self.x, self._y_qs, self.p, self._corrector
        plan = self._plan
        if plan[0] != dt:  # hosts step at one size: plan it once
            plan = self._plan = (dt, substep_plan(dt))
        fast, a = self._fast, None
        if fast is None:
            for n, h in plan[1]:
                c = self.coefficients(h)
                for _ in range(n):
                    x, y = substep(x, y, V, p, c, h, corr)
        else:
            *head, (n_last, h_last) = plan[1]
            for n, h in head + [(n_last - 1, h_last)]:  # every sub-step but the last
                if n:
                    c = self.coefficients(h)
                    for _ in range(n):
                        r = fast[0](*x, y, V, h, *c)
                        x, y = r[:6], r[6]
            r = fast[1](*x, y, V, h_last, *self.coefficients(h_last))  # the last, with the outputs at its end
            x, y, a = r[:6], r[6], Algebraic(*r[7:])
        if not math.isfinite(x[0] + x[1] + x[2] + x[3] + x[4] + x[5] + y):  # nan/inf anywhere
            raise ValueError(f"the state became non-finite stepping {dt!r} s at V = {V!r} V; "
                             f"the parameters are outside the range the integrator can resolve")
        self.x, self._y_qs = list(x), y
        return a if a is not None else algebraic(x, V, self.p)

    def checkpoint(self) -> tuple:
        """The state as it is, for rewind (references: a step replaces the state, it never changes it in place)."""
        return self.x, self._y_qs

    def rewind(self, mark: tuple) -> None:
        """Back to the state of a checkpoint, exactly (the sub-step's quasi-static tip too)."""
        self.x, self._y_qs = mark

    def outputs(self, V: float) -> Algebraic:
        """Algebraic outputs at the current state for input V."""
        return algebraic(self.x, V, self.p)
