"""The controller's prediction model: casadi functions built from models.plant (never a copy).

The physics prediction steps with the plant's own scheme, `models.stepper.substep` (the exponential
integrator of IPMC.fmu and IPMC_native.fmu, here in sub-steps of at most 5 ms) evaluated on casadi
symbols, and its outputs are `models.plant.algebraic`; a tip-model variant's electrical part is
RK4 on `models.plant.electrical_part_rhs`.  This module adds what the estimator needs:

* adapted parameters: the specimen-specific parameters that drift with hydration
  (thesis 3.2: "R and C depend on the degree of wetness": r_0, C_0, k_y), the electrical
  ones a strip differs in most beyond them (R_p, r_1, beta_r; docs/model.md C11) and its
  stiffness E, which sets the bending mode's frequency (C14),
  enter as factors exp(a_j) on their nominal values (log-factors a keep every
  parameter positive), estimated online by the EKF;
* an output offset d (random walk): y_meas = y_tip(x; a) + d.
Together they are the unknown disturbance Delta of thesis (4.17).

The command between two samples: held (one step, the default of the physics prediction), or moved from the last
command to the new one in `command_steps` equal steps of Ts / command_steps (docs/model.md C17: a literature tip
model's default, 5).  A staircase's prediction carries the last command as one more state, so that every
function keeps its inputs; the master (controller.cosim.master) and the C library's host apply the same steps.

The series resistance R_series (shunt + clamp contact, section 5.3) is an input of every function, not a
constant of the generated code: the C controller and IPMC_MPC.fmu take it at run time (its parameter
R_series), so that one build predicts for the bench it is told about.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import casadi as ca
import numpy as np

from ipmc_fmu.models.mechanical import mode_frequency
from ipmc_fmu.models.parameters import IPMCParams
from ipmc_fmu.models.plant import N_STATES, algebraic, electrical_part_rhs
from ipmc_fmu.models.stepper import quasi_static_at, substep, substep_coefficients

DEFAULT_ADAPTED = ("r_0", "C_0", "k_y", "R_p", "r_1", "beta_r", "E")  # the physics prediction's (C11, C14)
ADAPTABLE = ("r_0", "C_0", "k_y", "R_p", "r_1", "c_1", "beta_r", "beta_c", "E")
# with E adapted the mode's exponential is symbolic in it: its squarings are fixed for a mode up to this many
# times the nominal frequency (E within 4x; the filter keeps every factor within 2x)
MODE_BOUND = 2.0
LITERATURE_ADAPTED = ("r_0", "C_0")  # a literature tip model's: its electrical part's level (C8-C10 measured so)
MAX_COMMAND_STEPS = 10  # steps of the command's staircase over a sample, at most (one per 1 ms communication step)


def rk4(f, x, h, n: int):
    """n classical Runge-Kutta steps of length h of dx/dt = f(x) (the input held), symbolic."""
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


H_PREDICTION = 5e-3  # s, longest sub-step of the prediction


def substeps(p: IPMCParams, Ts: float, command_steps: int = 1) -> int:
    """Sub-steps per sample of the prediction: h <= 5 ms (the scheme is stable for any h), a whole number per
    command step."""
    per = math.ceil(max(1, math.ceil(Ts / H_PREDICTION - 1e-9)) / command_steps)
    return per * command_steps


def command_level(u_last, u, i: int, steps: int):
    """The command over step i (0 .. steps - 1) of a sample's staircase from u_last to u (u itself for one step)."""
    return u if steps == 1 else u_last + (u - u_last) * ((i + 1) / steps)


def staircase_overlaps(t0, dt, Ts: float, steps: int) -> list:
    """How long each of the staircase's steps lasts within [t0, t0 + dt] of a sample (symbolic in t0, dt)."""
    w = Ts / steps
    return [ca.fmax(ca.fmin(t0 + dt, (i + 1) * w) - ca.fmax(t0, i * w), 0.0) for i in range(steps)]


def checked_command_steps(command_steps: int, name: str = "command_steps") -> int:
    """command_steps, or ValueError naming it (as `name`: the option that gave it) and the range."""
    if isinstance(command_steps, bool) or not isinstance(command_steps, int) or not (
            1 <= command_steps <= MAX_COMMAND_STEPS):
        raise ValueError(f"{name} = {command_steps!r} must be a whole number from 1 (the command held over "
                         f"the sample) to {MAX_COMMAND_STEPS}")
    return command_steps


@dataclass
class PredictionModel:
    """Discrete-time model functions for sample time Ts (casadi Functions of x, u and the log-factors a)."""

    p: IPMCParams
    Ts: float
    adapted: Tuple[str, ...]
    step: ca.Function  # (x, u, a, R_series) -> x_next
    outputs: ca.Function  # (x, u, a, R_series) -> [y_tip, i]
    n_sub: int
    # (x, u, a, dt, R_series, t0) -> x after [t0, t0 + dt] of a sample (t0 + dt <= Ts) with u applied as the step
    # applies it: the loop-delay compensation's
    flow: ca.Function
    n_x: int = N_STATES
    variant: str = "physics"
    command_steps: int = 1  # > 1: the last command is the state's last entry (the staircase starts from it)

    @property
    def n_a(self) -> int:
        """Number of adapted parameters."""
        return len(self.adapted)

    @classmethod
    def build(cls, p: IPMCParams, Ts: float, adapted: Optional[Sequence[str]] = None,
              variant: str = "physics", variant_params: Sequence[float] = (),
              command_steps: int = 1) -> "PredictionModel":
        """Discretise models.plant for sample time Ts, with factors on the adapted parameters.

        variant: the tip model of the prediction (models.variants); the electrical model, which
        gives the current the estimator measures, is always the physics one.  command_steps: how the command
        moves over a sample (1: held; S > 1: from the last command to the new one in S equal steps).
        """
        p = p.validated()
        S = checked_command_steps(command_steps)
        if variant != "physics":
            return _build_variant(cls, p, Ts, adapted_for(variant, adapted), variant, variant_params, S)
        adapted = adapted_for(variant, adapted)
        for name in adapted:
            if name not in ADAPTABLE:
                raise ValueError(f"parameter {name!r} cannot be adapted online; choose among {', '.join(ADAPTABLE)}")
        n = substeps(p, Ts, S)
        per = n // S
        x = ca.SX.sym("x", N_STATES + (S > 1))
        u, dt, r, t0 = ca.SX.sym("u"), ca.SX.sym("dt"), ca.SX.sym("R_series"), ca.SX.sym("t0")
        a = ca.SX.sym("a", len(adapted))
        ps = _symbolic_params(p, adapted, a, r)
        mode = float(mode_frequency(p.E, p.rho, p.L, p.h))
        omega, omega_max = (None, MODE_BOUND * mode) if "E" in adapted else (mode, None)  # None: from E's factor
        u_last = x[N_STATES] if S > 1 else None

        def advance(pieces, h_max=None):  # the plant's scheme: per (length, level), `per` sub-steps of length / per
            xs = [x[k] for k in range(N_STATES)]
            y = quasi_static_at(xs, ps)  # then carried, as PlantStepper does: substep returns it at its end
            coefficients = {}  # per length: a step's pieces are all Ts / S long
            for length, level in pieces:
                h = length / per
                key = length if isinstance(length, float) else id(length)
                if key not in coefficients:
                    coefficients[key] = substep_coefficients(ps, h, omega, h_max, omega_max)
                c = coefficients[key]
                for _ in range(per):  # with the corrector: it changes nothing when R_series = 0 (V_s = V exactly)
                    xs, y = substep(xs, y, level, ps, c, h, True)
            return list(xs)

        levels = [command_level(u_last, u, i, S) for i in range(S)]
        x_next = advance([(Ts / S, v) for v in levels])
        if S == 1:
            # over dt <= Ts the same n sub-steps, of dt / n, bounded by Ts / n (a fixed count of squarings)
            x_dt = advance([(dt, u)], Ts / n)
        else:  # [t0, t0 + dt] cut where the staircase steps; the last command becomes u at the sample's end
            x_dt = advance(list(zip(staircase_overlaps(t0, dt, Ts, S), levels, strict=True)), Ts / n)
            x_next = x_next + [u]
            x_dt = x_dt + [ca.if_else(t0 + dt >= Ts * (1.0 - 1e-9), u, u_last)]
        alg = algebraic([x[k] for k in range(N_STATES)], u, ps)
        step = ca.Function("step", [x, u, a, r], [ca.vertcat(*x_next)], ["x", "u", "a", "R_series"], ["x_next"])
        outputs = ca.Function("outputs", [x, u, a, r], [ca.vertcat(alg.y_tip, alg.i)], ["x", "u", "a", "R_series"],
                              ["y"])
        flow = ca.Function("flow", [x, u, a, dt, r, t0], [ca.vertcat(*x_dt)], ["x", "u", "a", "dt", "R_series", "t0"],
                           ["x_next"])
        return cls(p, Ts, adapted, step, outputs, n, flow, N_STATES + (S > 1), "physics", S)


def is_literature(prediction_model: str) -> bool:
    """A literature tip model (models.variants), not the physics model (nor chapter 4's, which cannot control)."""
    return prediction_model not in ("physics", "chapter4")


def adapted_for(variant: str, adapted: Optional[Sequence[str]] = None) -> Tuple[str, ...]:
    """The parameters a prediction model adapts (None: its default): a literature tip model has no k_y and no
    bending mode (E)."""
    if adapted is None:
        return LITERATURE_ADAPTED if is_literature(variant) else DEFAULT_ADAPTED
    return tuple(a for a in adapted if a not in ("k_y", "E")) if is_literature(variant) else tuple(adapted)


def _symbolic_params(p: IPMCParams, adapted: Sequence[str], a, r) -> IPMCParams:
    """p with factors exp(a_j) on the adapted parameters and the symbol r as R_series."""
    factors = {name: getattr(p, name) * ca.exp(a[j]) for j, name in enumerate(adapted)}
    return dataclasses.replace(p, R_series=r, **factors)


class _VariantScheme:
    """The schemes of a tip-model variant's prediction: RK4 of the electrical states (with a current-driven
    variant's), the exact hold of a voltage-driven variant's linear tip, each over a stretch with its input held."""

    def __init__(self, p: IPMCParams, ps: IPMCParams, name: str, vp: Sequence[float]) -> None:
        from ipmc_fmu.models.variants import VARIANT_STATES, VARIANTS

        v = VARIANTS[name]
        self.p, self.ps, self.name, self.vp = p, ps, name, vp
        self.n_e, self.n_z = 4, VARIANT_STATES[name]
        self.A, self.B, self.c = (ca.DM(m) for m in v.state_space(vp, p.L))
        self.current_driven = v.driven_by == "i"

    def rhs(self, uu):
        """The continuous rhs of the electrical states (+ a current-driven variant's states), uu held."""
        def f(xx):
            d, alg = electrical_part_rhs([xx[0], xx[1], xx[2], xx[3], 0.0], uu, self.ps)
            return ca.vertcat(*d, self.A @ xx[self.n_e:] + self.B * alg.i) if self.current_driven else ca.vertcat(*d)
        return f

    def tip(self, z, level, length, dt_max=None):
        """A voltage-driven variant's exact step over length with level held (dt_max bounds a symbolic length)."""
        from ipmc_fmu.models.variants import discrete_model, variant_update

        model = discrete_model(self.name, self.vp, self.p.L, length, dt_max)
        if isinstance(length, float):  # a whole step of the staircase: its zero-order hold's matrices
            return ca.DM(model[0]) @ z + ca.DM(model[1]) * level
        return ca.vertcat(*variant_update(self.name, [z[k] for k in range(self.n_z)], level, None, length, model)[0])

    def flow_steps(self, Ts: float, n_sub: int) -> int:
        """RK4 steps over a sample of a current-driven variant's flow: stable and accurate on its fastest mode."""
        rho = float(np.max(np.abs(np.linalg.eigvals(np.asarray(self.A))))) if self.A.numel() else 0.0
        return max(n_sub, math.ceil(Ts * rho / 0.5 - 1e-9))

    def advance(self, x, pieces, per: int, dt_max=None):
        """x after the pieces [(length, input)] in turn, `per` RK4 steps each (the states without a last command)."""
        n_x = self.n_e + self.n_z
        xe, z = (x[:n_x], None) if self.current_driven else (x[:self.n_e], x[self.n_e:n_x])
        for length, level in pieces:
            xe = rk4(self.rhs(level), xe, length / per, per)
            if not self.current_driven:
                z = self.tip(z, level, length, dt_max)
        return xe if self.current_driven else ca.vertcat(xe, z)


def _build_variant(cls, p: IPMCParams, Ts: float, adapted: Tuple[str, ...], name: str, vp: Sequence[float],
                   S: int = 1):
    """Electrical states (q, m_r, m_c, w) + the states of a tip-model variant (models.variants) [+ the last
    command, for a staircase of S > 1 steps]."""
    if name == "chapter4":
        raise ValueError("prediction model 'chapter4' cannot be used for control: its tip is a function of the "
                         "time since one step and does not depend on the voltage (docs/models.md)")
    u, r, dt, t0 = ca.SX.sym("u"), ca.SX.sym("R_series"), ca.SX.sym("dt"), ca.SX.sym("t0")
    a = ca.SX.sym("a", len(adapted))
    v = _VariantScheme(p, _symbolic_params(p, adapted, a, r), name, vp)
    n_x, n_sub = v.n_e + v.n_z, substeps(p, Ts, S)
    per = n_sub // S
    x = ca.SX.sym("x", n_x + (S > 1))
    levels = [command_level(x[n_x] if S > 1 else None, u, i, S) for i in range(S)]
    # a stiff tip model (mallavarapu_leo's 6.6e5 1/s) would need 13182 RK4 steps a sample: its tip is held exactly
    x_next = v.advance(x, [(Ts / S, level) for level in levels], per)
    m = math.ceil(v.flow_steps(Ts, n_sub) / S) if v.current_driven else per
    if S == 1:  # over a part dt of a sample, the step's own schemes
        x_dt = v.advance(x, [(dt, u)], m, Ts)
    else:  # the same over each step's part of [t0, t0 + dt]; the last command becomes u at the sample's end
        x_dt = v.advance(x, list(zip(staircase_overlaps(t0, dt, Ts, S), levels, strict=True)), m, Ts / S)
        x_next = ca.vertcat(x_next, u)
        x_dt = ca.vertcat(x_dt, ca.if_else(t0 + dt >= Ts * (1.0 - 1e-9), u, x[n_x]))
    y_tip = ca.dot(v.c, x[v.n_e:n_x])
    _, alg = electrical_part_rhs([x[0], x[1], x[2], x[3], 0.0], u, v.ps)
    step = ca.Function("step", [x, u, a, r], [x_next], ["x", "u", "a", "R_series"], ["x_next"])
    outputs = ca.Function("outputs", [x, u, a, r], [ca.vertcat(y_tip, alg.i)], ["x", "u", "a", "R_series"], ["y"])
    flow = ca.Function("flow", [x, u, a, dt, r, t0], [x_dt], ["x", "u", "a", "dt", "R_series", "t0"], ["x_next"])
    return cls(p, Ts, adapted, step, outputs, n_sub, flow, int(x.numel()), name, S)


def augmented(model: PredictionModel) -> Tuple[ca.Function, ca.Function]:
    """EKF functions on z = [x, a, d]: (z, u, R) -> (z_next, A) and (z, u, R) -> (h, H), h = [y_meas, i]."""
    na, nx = model.n_a, model.n_x
    z = ca.SX.sym("z", nx + na + 1)
    u, r = ca.SX.sym("u"), ca.SX.sym("R_series")
    x, a, d = z[:nx], z[nx:nx + na], z[nx + na]
    z_next = ca.vertcat(model.step(x, u, a, r), a, d)
    y = model.outputs(x, u, a, r)
    h = ca.vertcat(y[0] + d, y[1])
    fz = ca.Function("ekf_f", [z, u, r], [z_next, ca.jacobian(z_next, z)])
    hz = ca.Function("ekf_h", [z, u, r], [h, ca.jacobian(h, z)])
    return fz, hz


def augmented_flow(model: PredictionModel) -> ca.Function:
    """The EKF's time update over [t0, t0 + dt] of a sample: (z, u, dt, R, t0) -> (z after dt, its Jacobian)."""
    na, nx = model.n_a, model.n_x
    z, u, dt, r = ca.SX.sym("z", nx + na + 1), ca.SX.sym("u"), ca.SX.sym("dt"), ca.SX.sym("R_series")
    t0 = ca.SX.sym("t0")
    z_next = ca.vertcat(model.flow(z[:nx], u, z[nx:nx + na], dt, r, t0), z[nx:])
    return ca.Function("ekf_flow", [z, u, dt, r, t0], [z_next, ca.jacobian(z_next, z)])


def prediction(model: PredictionModel, N: int) -> ca.Function:
    """(x0, U, a, d, R_series) -> (Y, h): the nonlinear prediction and the impulse response of its linearisation.

    Y_k is the predicted sensor reading at the end of sample k (after U_k was applied
    over it, held or as a staircase from U_(k-1)), from the nonlinear model.  h_m = c A^m B is the Markov parameter of
    the model linearised at (x0, U_0): dY_k/dU_j ~ h_(k-j), j <= k.  One call gives
    both: exact where it matters (the free response), approximate only in the
    sensitivities, and cheap enough for a 1 kHz loop.
    """
    x0 = ca.SX.sym("x0", model.n_x)
    U = ca.SX.sym("U", N)
    a = ca.SX.sym("a", model.n_a)
    d, r = ca.SX.sym("d"), ca.SX.sym("R_series")
    xk = x0
    ys = []
    for k in range(N):
        xk = model.step(xk, U[k], a, r)
        ys.append(model.outputs(xk, U[k], a, r)[0] + d)
    x_next = model.step(x0, U[0], a, r)
    A = ca.jacobian(x_next, x0)
    B = ca.jacobian(x_next, U[0])
    xs = ca.SX.sym("xs", model.n_x)  # output row c at the predicted next state
    c = ca.substitute(ca.jacobian(model.outputs(xs, U[0], a, r)[0], xs), xs, x_next)
    hs, v = [], B
    for _ in range(N):
        hs.append(c @ v)
        v = A @ v
    return ca.Function("prediction", [x0, U, a, d, r], [ca.vertcat(*ys), ca.vertcat(*hs)],
                       ["x0", "U", "a", "d", "R_series"], ["Y", "h"])
