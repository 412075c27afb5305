"""The controller's prediction model: casadi functions built from models.plant (never a copy).

The continuous-time right-hand side and the outputs are `models.plant.rhs` and
`models.plant.algebraic` evaluated on casadi symbols; this module only
discretises them (RK4 with a zero-order-hold input, sub-steps short enough for
the bending mode) and adds the disturbance model of the estimator:

    y_meas = (1 + theta) * y_tip(x) + d          (theta, d: random walks)

theta absorbs a gain error of the tip law (k_y), d an offset: together they are
the unknown disturbance Delta of thesis (4.17).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Tuple

import casadi as ca

from models.mechanical import mode_frequency
from models.parameters import IPMCParams
from models.plant import N_STATES, algebraic, rhs

N_DIST = 2  # theta, d


def substeps(p: IPMCParams, Ts: float) -> int:
    """RK4 sub-steps per sample: omega h <= 0.5 for the bending mode, h <= 2.5 ms."""
    omega = float(mode_frequency(p.E, p.rho, p.L, p.h)) if p.beam else 0.0
    return max(1, math.ceil(Ts / 2.5e-3), math.ceil(Ts * omega / 0.5))


@dataclass
class PredictionModel:
    """Discrete-time model functions for sample time Ts (casadi Functions)."""

    p: IPMCParams
    Ts: float
    step: ca.Function  # (x, u) -> x_next
    outputs: ca.Function  # (x, u) -> [y_tip, i]
    n_sub: int

    @classmethod
    def build(cls, p: IPMCParams, Ts: float) -> "PredictionModel":
        """Discretise models.plant for sample time Ts."""
        p = p.validated()
        n = substeps(p, Ts)
        h = Ts / n
        x = ca.SX.sym("x", N_STATES)
        u = ca.SX.sym("u")

        def f(xx):
            return ca.vertcat(*rhs([xx[k] for k in range(N_STATES)], u, p))

        xk = x
        for _ in range(n):
            k1 = f(xk)
            k2 = f(xk + 0.5 * h * k1)
            k3 = f(xk + 0.5 * h * k2)
            k4 = f(xk + h * k3)
            xk = xk + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        a = algebraic([x[k] for k in range(N_STATES)], u, p)
        step = ca.Function("step", [x, u], [xk], ["x", "u"], ["x_next"])
        outputs = ca.Function("outputs", [x, u], [ca.vertcat(a.y_tip, a.i)], ["x", "u"], ["y"])
        return cls(p, Ts, step, outputs, n)


def augmented(model: PredictionModel) -> Tuple[ca.Function, ca.Function]:
    """EKF functions on z = [x, theta, d]: (z, u) -> (z_next, A) and (z, u) -> (h, H), h = [y_meas, i]."""
    z = ca.SX.sym("z", N_STATES + N_DIST)
    u = ca.SX.sym("u")
    x, theta, d = z[:N_STATES], z[N_STATES], z[N_STATES + 1]
    z_next = ca.vertcat(model.step(x, u), theta, d)
    y = model.outputs(x, u)
    h = ca.vertcat((1.0 + theta) * y[0] + d, y[1])
    fz = ca.Function("ekf_f", [z, u], [z_next, ca.jacobian(z_next, z)])
    hz = ca.Function("ekf_h", [z, u], [h, ca.jacobian(h, z)])
    return fz, hz


def rollout(model: PredictionModel, N: int) -> ca.Function:
    """(x0, U, theta, d) -> (Y, dY/dU): predicted measured tip over N samples and its Jacobian.

    Y_k is the prediction at the end of sample k (after U_k was held over it).
    """
    x0 = ca.SX.sym("x0", N_STATES)
    U = ca.SX.sym("U", N)
    theta = ca.SX.sym("theta")
    d = ca.SX.sym("d")
    xk = x0
    ys = []
    for k in range(N):
        xk = model.step(xk, U[k])
        ys.append((1.0 + theta) * model.outputs(xk, U[k])[0] + d)
    Y = ca.vertcat(*ys)
    return ca.Function("rollout", [x0, U, theta, d], [Y, ca.jacobian(Y, U)], ["x0", "U", "theta", "d"], ["Y", "J"])
