"""The controller's prediction model: casadi functions built from models.plant (never a copy).

The continuous-time right-hand side and the outputs are `models.plant.rhs` and
`models.plant.algebraic` evaluated on casadi symbols; this module only
discretises them (RK4 with a zero-order-hold input, sub-steps short enough for
the bending mode) and adds what the estimator needs:

* adapted parameters: the specimen-specific parameters that drift with hydration
  (default r_0, C_0, k_y; thesis 3.2: "R and C depend on the degree of wetness")
  enter as factors exp(a_j) on their nominal values (log-factors a keep every
  parameter positive), estimated online by the EKF;
* an output offset d (random walk): y_meas = y_tip(x; a) + d.
Together they are the unknown disturbance Delta of thesis (4.17).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence, Tuple

import casadi as ca

from models.mechanical import mode_frequency
from models.parameters import IPMCParams
from models.plant import N_STATES, algebraic, rhs

DEFAULT_ADAPTED = ("r_0", "C_0", "k_y")


def substeps(p: IPMCParams, Ts: float) -> int:
    """RK4 sub-steps per sample: omega h <= 0.5 for the bending mode, h <= 5 ms."""
    omega = float(mode_frequency(p.E, p.rho, p.L, p.h)) if p.beam else 0.0
    return max(1, math.ceil(Ts / 5e-3 - 1e-9), math.ceil(Ts * omega / 0.5 - 1e-9))


@dataclass
class PredictionModel:
    """Discrete-time model functions for sample time Ts (casadi Functions of x, u and the log-factors a)."""

    p: IPMCParams
    Ts: float
    adapted: Tuple[str, ...]
    step: ca.Function  # (x, u, a) -> x_next
    outputs: ca.Function  # (x, u, a) -> [y_tip, i]
    n_sub: int

    @property
    def n_a(self) -> int:
        """Number of adapted parameters."""
        return len(self.adapted)

    @classmethod
    def build(cls, p: IPMCParams, Ts: float, adapted: Sequence[str] = DEFAULT_ADAPTED) -> "PredictionModel":
        """Discretise models.plant for sample time Ts, with factors on the adapted parameters."""
        p = p.validated()
        adapted = tuple(adapted)
        for name in adapted:
            if name not in ("r_0", "C_0", "k_y", "R_p", "r_1", "c_1", "beta_r", "beta_c"):
                raise ValueError(f"parameter {name!r} cannot be adapted online; choose among r_0, C_0, k_y, R_p, "
                                 f"r_1, c_1, beta_r, beta_c")
        n = substeps(p, Ts)
        h = Ts / n
        x = ca.SX.sym("x", N_STATES)
        u = ca.SX.sym("u")
        a = ca.SX.sym("a", len(adapted))
        ps = dataclasses.replace(p, **{name: getattr(p, name) * ca.exp(a[j]) for j, name in enumerate(adapted)})

        def f(xx):
            return ca.vertcat(*rhs([xx[k] for k in range(N_STATES)], u, ps))

        xk = x
        for _ in range(n):
            k1 = f(xk)
            k2 = f(xk + 0.5 * h * k1)
            k3 = f(xk + 0.5 * h * k2)
            k4 = f(xk + h * k3)
            xk = xk + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        alg = algebraic([x[k] for k in range(N_STATES)], u, ps)
        step = ca.Function("step", [x, u, a], [xk], ["x", "u", "a"], ["x_next"])
        outputs = ca.Function("outputs", [x, u, a], [ca.vertcat(alg.y_tip, alg.i)], ["x", "u", "a"], ["y"])
        return cls(p, Ts, adapted, step, outputs, n)


def augmented(model: PredictionModel) -> Tuple[ca.Function, ca.Function]:
    """EKF functions on z = [x, a, d]: (z, u) -> (z_next, A) and (z, u) -> (h, H), h = [y_meas, i]."""
    na = model.n_a
    z = ca.SX.sym("z", N_STATES + na + 1)
    u = ca.SX.sym("u")
    x, a, d = z[:N_STATES], z[N_STATES:N_STATES + na], z[N_STATES + na]
    z_next = ca.vertcat(model.step(x, u, a), a, d)
    y = model.outputs(x, u, a)
    h = ca.vertcat(y[0] + d, y[1])
    fz = ca.Function("ekf_f", [z, u], [z_next, ca.jacobian(z_next, z)])
    hz = ca.Function("ekf_h", [z, u], [h, ca.jacobian(h, z)])
    return fz, hz


def prediction(model: PredictionModel, N: int) -> ca.Function:
    """(x0, U, a, d) -> (Y, h): the nonlinear prediction and the impulse response of its linearisation.

    Y_k is the predicted sensor reading at the end of sample k (after U_k was held
    over it), from the nonlinear model.  h_m = c A^m B is the Markov parameter of
    the model linearised at (x0, U_0): dY_k/dU_j ~ h_(k-j), j <= k.  One call gives
    both: exact where it matters (the free response), approximate only in the
    sensitivities, and cheap enough for a 1 kHz loop.
    """
    x0 = ca.SX.sym("x0", N_STATES)
    U = ca.SX.sym("U", N)
    a = ca.SX.sym("a", model.n_a)
    d = ca.SX.sym("d")
    xk = x0
    ys = []
    for k in range(N):
        xk = model.step(xk, U[k], a)
        ys.append(model.outputs(xk, U[k], a)[0] + d)
    x_next = model.step(x0, U[0], a)
    A = ca.jacobian(x_next, x0)
    B = ca.jacobian(x_next, U[0])
    xs = ca.SX.sym("xs", N_STATES)  # output row c at the predicted next state
    c = ca.substitute(ca.jacobian(model.outputs(xs, U[0], a)[0], xs), xs, x_next)
    hs, v = [], B
    for _ in range(N):
        hs.append(c @ v)
        v = A @ v
    return ca.Function("prediction", [x0, U, a, d], [ca.vertcat(*ys), ca.vertcat(*hs)],
                       ["x0", "U", "a", "d"], ["Y", "h"])
