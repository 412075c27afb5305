"""Nonlinear model-predictive control of the tip deflection (thesis 4.15-4.18).

Problem, over N samples of length Ts with the input held (zero-order hold), or moved from each sample's command to
the next in MPCConfig.command_steps equal steps (a staircase; the model's state then carries u_(k-1)):

    min  sum_k q (y_k - y_ref,k)^2 + r_u u_k^2 + r_du (u_k - u_{k-1})^2
    s.t. x_{k+1} = F(x_k, u_k)            (models.plant via controller.control.prediction)
         |u_k| <= V_max,  |u_k - u_{k-1}| <= du_max,  |y_k| <= y_max (sensor range)

Solver: real-time iteration.  One Gauss-Newton step of the single-
  shooting problem per sample from the shifted previous plan (the warm start):
  one casadi function (`_iteration`, generated C when a compiler is at hand:
  controller.control.compiled_functions) evaluates the nonlinear prediction Y(U), the
  impulse response of the model linearised at the current estimate
  (controller.control.prediction), the dense N x N QP and its unconstrained minimiser
  (Cholesky); when a constraint binds, qpOASES (shipped with casadi) solves the QP with
  move blocking (all moves free early in the horizon, fewer later), which keeps the
  constrained solves well under 1 ms.
(An IPOPT path over the full nonlinear program existed; with this horizon it tracked the sine
worse, at 65-80 um against 2.5 um, at ~10 ms per solve, and was removed rather than kept as a
reference that does not serve as one.)
A failed solve never stops the loop: the shifted previous plan is applied and the
failure counted.
"""
from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Dict, Optional, Sequence

import casadi as ca
import numpy as np

from ipmc_fmu.controller.control.compiled_functions import compile_functions
from ipmc_fmu.controller.control.prediction import PredictionModel, is_literature, prediction
from ipmc_fmu.models.parameters import IPMCParams

Y_SCALE = 1e-3  # tracking error is weighted in mm
EXCESS_TOL = 1e-9  # an unconstrained step exceeding no limit by more than this is the solution
OUTPUT_BIND_FRACTION = 0.9  # the output rows join the QP at once when the step comes this near y_max
# After this many failed samples in a row (or a non-finite estimate) the filter starts again from the next
# measurements, as at the first sample: an absurd reading (1 km for 50 ms) leaves an estimate from which no
# plan is feasible, and the controller would otherwise hold the shifted plan for ever.
RESTART_AFTER = 5
# A reading beyond IMPLAUSIBLE x y_max (y_max is the sensor's range, which the sensor cannot exceed), or a shunt
# current beyond IMPLAUSIBLE x V_max / R_series (more than the driver can push through the shunt alone), is no
# strip's on the bench: it is set aside (the filter predicts over the sample, the shifted plan applies, a solver
# failure).  Taken in, 50 ms of a 5 cm reading ruin the tracking for seconds.
IMPLAUSIBLE = 2.0
# (all four also in the C controller, through its generated ipmcctl_config.h)


@contextlib.contextmanager
def quiet_stdout():
    """Silence output written by C libraries to file descriptor 1."""
    import ctypes

    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
            libc.fflush(None)  # C and C++ buffers go to /dev/null, not to the restored stdout
    finally:
        os.dup2(saved, 1)
        os.close(saved)


R_DU = 1e-3  # per V^2 of change per sample: the physics prediction model (it knows the bending mode, q_v damps it)
# a literature tip model does not know the 6.6 Hz bending mode: a command that changes faster than that model can
# describe rings the mode (docs/model.md C8: xiao 402 -> 285 um, and the learning layer converges)
R_DU_LITERATURE = 1.0
# a literature tip model's command moves to each new value in five steps of 2 ms: its linear prediction leaves the
# plant's nonlinearity to the learning layer, and a held command mixes the sample rate into it so that the loop
# repeats only every 5 s, not every period (docs/model.md C12, C17)
COMMAND_STEPS_LITERATURE = 5


@dataclass
class MPCConfig:
    """Horizon, sample time, weights, constraints and solver of the MPC."""

    N: int = 20
    Ts: float = 0.01
    q: float = 1.0  # per mm^2 of tracking error
    q_v: float = 20.0  # per mm^2 of change of the tracking error between samples (damps the bending mode)
    r_u: float = 1e-4  # per V^2
    r_du: Optional[float] = None  # per V^2 of change per sample; None: R_DU, R_DU_LITERATURE for a literature model
    # how the command moves over a sample: 1 held, S from the last command to the new one in S equal steps;
    # None: 1, COMMAND_STEPS_LITERATURE for a literature model
    command_steps: Optional[int] = None
    V_max: float = 4.0
    du_max: float = 0.5  # V per sample
    y_max: float = 10e-3  # sensor half range (m)
    # move blocking of the constrained QP: sample counts of the free moves (sum = N); the
    # unconstrained path keeps all N moves
    blocks: tuple = (1, 1, 1, 1, 1, 1, 2, 2, 4, 6)

    def for_model(self, prediction_model: str = "physics") -> "MPCConfig":
        """Self with an unset r_du and command_steps resolved for the prediction model (R_DU or R_DU_LITERATURE,
        1 or COMMAND_STEPS_LITERATURE)."""
        literature = is_literature(prediction_model)
        changes = {}
        if self.r_du is None:
            changes["r_du"] = R_DU_LITERATURE if literature else R_DU
        if self.command_steps is None:
            changes["command_steps"] = COMMAND_STEPS_LITERATURE if literature else 1
        return dataclasses.replace(self, **changes) if changes else self


@dataclass
class MPCStats:
    """Counters of the solver."""

    solves: int = 0
    constrained: int = 0
    failures: int = 0
    solve_s: list = field(default_factory=list)


def _spd_solve(H, b):
    """x with H x = b for a symmetric positive definite H (symbolic Cholesky: a third of a QR's operations)."""
    n = H.shape[0]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        L[j][j] = ca.sqrt(H[j, j] - sum(L[j][k] ** 2 for k in range(j)))
        for i in range(j + 1, n):
            L[i][j] = (H[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    y = []
    for i in range(n):
        y.append((b[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i])
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return ca.vertcat(*x)


SYMBOLIC_QP_MAX = 40  # horizons up to this have the QP and its solve as generated C; beyond, numpy (see _Iteration)


def _predict(model: PredictionModel, N: int, D: np.ndarray, x0, Up, a, d, u_prev, r):
    """The warm start U0, the prediction Y, its sensitivities J (in Y_SCALE units) and U0's input changes."""
    G = prediction(model, N)
    U0 = ca.vertcat(Up[1:], Up[N - 1])
    Y, h = G(x0, U0, a, d, r)
    e0 = ca.DM.zeros(N)
    e0[0] = 1.0
    return U0, Y / Y_SCALE, h / Y_SCALE, D @ U0 - e0 * u_prev


def _prediction_function(model: PredictionModel, c: "MPCConfig", D: np.ndarray) -> ca.Function:
    """(x0, U_prev, a, d, u_prev, R_series) -> (U0, Y, h, rate0): the part of an iteration that is O(N) in symbols."""
    x0, Up, a = ca.SX.sym("x0", model.n_x), ca.SX.sym("U", c.N), ca.SX.sym("a", model.n_a)
    d, u_prev, r = ca.SX.sym("d"), ca.SX.sym("u_prev"), ca.SX.sym("R_series")
    return ca.Function("mpc_prediction", [x0, Up, a, d, u_prev, r],
                       list(_predict(model, c.N, D, x0, Up, a, d, u_prev, r)))


class _Iteration:
    """The Gauss-Newton step of `_iteration` for long horizons: the prediction as generated C, the QP in numpy.

    J' W J and the Cholesky solve are O(N^3) operations: as symbols they make the generated code and its compile
    explode with N (7.8 GB of compiler memory at N = 200), in numpy they cost milliseconds.
    """

    def __init__(self, predict, c: "MPCConfig", W: np.ndarray, D: np.ndarray) -> None:
        self.predict, self.c, self.W, self.D = predict, c, W, D
        self.R = c.r_u * np.eye(c.N) + c.r_du * (D.T @ D)

    def __call__(self, x0, Up, a, d, ref, u_prev, lim, r):
        c, W, D = self.c, self.W, self.D
        U0, Y, h, rate0 = self.predict(x0, Up, a, d, u_prev, r)
        N = c.N
        idx = np.subtract.outer(np.arange(N), np.arange(N))
        J = np.where(idx >= 0, h[np.clip(idx, 0, N - 1)], 0.0)  # dY_k/dU_j ~ h_(k-j)
        JW = J.T @ W
        H = JW @ J + self.R
        g = JW @ (Y - ref / Y_SCALE) + c.r_u * U0 + c.r_du * (D.T @ rate0)
        delta = -np.linalg.solve(H, g)
        U = U0 + delta
        excess = np.array([np.max(np.abs(U)) - lim[0], np.max(np.abs(rate0 + D @ delta)) - lim[1],
                           np.max(np.abs(Y + J @ delta)) * Y_SCALE - lim[2]])
        return U0, U, Y, J, H, g, rate0, excess


def _iteration(model: PredictionModel, c: "MPCConfig", W: np.ndarray, D: np.ndarray) -> ca.Function:
    """(x0, U_prev, a, d, y_ref, u_prev, limits, R_series) -> (U0, U, Y, J, H, g, rate0, excess): a Gauss-Newton step.

    U0 is the shifted previous plan (the warm start), Y the nonlinear prediction from it and J its
    sensitivities (both in Y_SCALE units), H and g the QP in the moves delta = U - U0, rate0 the input
    changes of U0, U the unconstrained minimiser and excess how far it exceeds the three constraints
    (|U| <= V_max, |rate| <= du_max, |Y| <= y_max, limits = [V_max, du_max, y_max]; <= 0 where it holds).
    The limits and the series resistance are inputs, so that the C controller (controller.control.c_controller)
    can change them at run time; the weights, horizon and sample time are structure of the generated code.
    """
    N = c.N
    x0, Up, a = ca.SX.sym("x0", model.n_x), ca.SX.sym("U", N), ca.SX.sym("a", model.n_a)
    d, ref, u_prev, lim = ca.SX.sym("d"), ca.SX.sym("y_ref", N), ca.SX.sym("u_prev"), ca.SX.sym("limits", 3)
    r = ca.SX.sym("R_series")
    U0, Y, h, rate0 = _predict(model, N, D, x0, Up, a, d, u_prev, r)
    J = ca.SX.zeros(N, N)
    for k in range(N):
        for j in range(k + 1):
            J[k, j] = h[k - j]  # dY_k/dU_j ~ h_(k-j)
    JW = J.T @ W
    H = JW @ J + c.r_u * ca.DM.eye(N) + c.r_du * (D.T @ D)
    g = JW @ (Y - ref / Y_SCALE) + c.r_u * U0 + c.r_du * (D.T @ rate0)
    delta = -_spd_solve(H, g)
    U = U0 + delta
    excess = ca.vertcat(ca.mmax(ca.fabs(U)) - lim[0], ca.mmax(ca.fabs(rate0 + D @ delta)) - lim[1],
                        ca.mmax(ca.fabs(Y + J @ delta)) * Y_SCALE - lim[2])
    return ca.Function("mpc_iteration", [x0, Up, a, d, ref, u_prev, lim, r], [U0, U, Y, J, H, g, rate0, excess])


class MPC:
    """Warm-started nonlinear MPC on the model library's equations."""

    symbolic_qp_max = SYMBOLIC_QP_MAX

    def __init__(self, p: IPMCParams, cfg: MPCConfig, adapted: Optional[Sequence[str]] = None,
                 variant: str = "physics", variant_params=(), compile_code: bool = True) -> None:
        if cfg.N < 1 or not cfg.Ts > 0:
            raise ValueError(f"MPC horizon N = {cfg.N!r} must be >= 1 and Ts = {cfg.Ts!r} s > 0")
        self.cfg = cfg = cfg.for_model(variant)
        self.model = PredictionModel.build(p, cfg.Ts, adapted, variant, variant_params, cfg.command_steps)
        N = cfg.N
        self.D = np.eye(N) - np.eye(N, k=-1)  # u_k - u_{k-1}
        self.Dy = (np.eye(N) - np.eye(N, k=-1))[1:]  # e_k - e_{k-1} along the horizon
        self.W = cfg.q * np.eye(N) + cfg.q_v * (self.Dy.T @ self.Dy)  # weight of the tracking error
        # one real-time iteration up to the unconstrained step, generated C when a compiler is at hand
        if N <= self.symbolic_qp_max:
            self.iteration_function = _iteration(self.model, cfg, self.W, self.D)
            if compile_code:
                self.iteration = compile_functions({"mpc_iteration": self.iteration_function}, "mpc")["mpc_iteration"]
        elif compile_code:
            predict = _prediction_function(self.model, cfg, self.D)
            self.iteration = _Iteration(compile_functions({"mpc_prediction": predict}, "mpc")["mpc_prediction"],
                                        cfg, self.W, self.D)
        self.U = np.zeros(N)
        self.limits = np.array([cfg.V_max, cfg.du_max, cfg.y_max])  # the iteration's limits input
        self.R_series = float(p.R_series)  # and its series resistance
        self.stats = MPCStats()
        self._qp = {}
        if sum(cfg.blocks) != N:
            cfg = self.cfg = MPCConfig(**{**cfg.__dict__, "blocks": (1,) * N})  # blocking must span the horizon
        cols = np.repeat(np.arange(len(cfg.blocks)), cfg.blocks)
        self.T = np.zeros((N, len(cfg.blocks)))
        self.T[np.arange(N), cols] = 1.0  # U = U0 + T z

    # ---- the QP of one real-time iteration ----

    def _qp_solver(self, with_outputs: bool):
        """qpOASES for the blocked QP with the rate constraints, and the output constraints if they can bind."""
        key = bool(with_outputs)
        if key not in self._qp:
            N = self.T.shape[1]
            rows = 2 * self.cfg.N if key else self.cfg.N
            with quiet_stdout():  # qpOASES prints its licence banner on first use
                qp = ca.conic(f"mpc_qp{rows}", "qpoases",
                              {"h": ca.Sparsity.dense(N, N), "a": ca.Sparsity.dense(rows, N)},
                              {"printLevel": "none", "sparse": False, "error_on_fail": False,
                               "terminationTolerance": 1e-13, "boundTolerance": 1e-13})
                qp(h=np.eye(N), g=np.zeros(N), a=np.zeros((rows, N)), lbx=-np.ones(N), ubx=np.ones(N),
                   lba=-np.ones(rows), uba=np.ones(rows))
            self._qp[key] = qp
        return self._qp[key]

    def _solve_fast(self, x0, a, d, y_ref, u_prev):
        c = self.cfg
        tol = EXCESS_TOL
        U0, U, Y, J, H, g, rate0, excess = self.iteration(x0, self.U, a, d, y_ref, u_prev, self.limits,
                                                          self.R_series)
        if np.all(excess <= tol):  # no constraint binds: the unconstrained step is the solution
            return U, True
        delta, D = U - U0, self.D
        self.stats.constrained += 1
        lo, hi = -c.V_max - U0, c.V_max - U0
        ymax = c.y_max / Y_SCALE
        T = self.T
        Hz, gz = T.T @ H @ T, T.T @ g
        lz = np.array([lo[T[:, j] > 0].max() for j in range(T.shape[1])])
        uz = np.array([hi[T[:, j] > 0].min() for j in range(T.shape[1])])
        outputs_bind = np.max(np.abs(Y + J @ delta)) > OUTPUT_BIND_FRACTION * ymax
        DT, JT = D @ T, J @ T
        for with_outputs in ((True,) if outputs_bind else (False, True)):
            qp = self._qp_solver(with_outputs)
            if with_outputs:
                a, lba, uba = np.vstack([DT, JT]), np.r_[-c.du_max - rate0, -ymax - Y], np.r_[c.du_max - rate0,
                                                                                           ymax - Y]
            else:
                a, lba, uba = DT, -c.du_max - rate0, c.du_max - rate0
            sol = qp(h=Hz, g=gz, a=a, lbx=lz, ubx=uz, lba=lba, uba=uba)
            if not qp.stats()["success"]:
                return U0, False
            delta = T @ np.asarray(sol["x"]).ravel()
            if with_outputs or np.max(np.abs(Y + J @ delta)) <= ymax + tol:
                break  # the output rows were left out and do not bind, or they were in
        return U0 + delta, True

    # ---- public ----

    def control(self, x0, a, d: float, y_ref, u_prev: float) -> float:
        """The voltage to apply now, for the estimates (state x0, factors a, offset d) and the reference."""
        t0 = time.perf_counter()
        try:
            U, ok = self._solve_fast(np.asarray(x0, dtype=float), np.asarray(a, dtype=float), float(d),
                                     np.asarray(y_ref, dtype=float), float(u_prev))
            if not np.all(np.isfinite(U)):
                U, ok = np.concatenate([self.U[1:], self.U[-1:]]), False
        except (RuntimeError, np.linalg.LinAlgError):
            U, ok = np.concatenate([self.U[1:], self.U[-1:]]), False
        return self._apply(U, ok, u_prev, t0)

    def hold(self, u_prev: float) -> float:
        """The shifted previous plan (a sample whose reading was set aside), counted as a failure."""
        return self._apply(np.concatenate([self.U[1:], self.U[-1:]]), False, u_prev, time.perf_counter())

    def _apply(self, U: np.ndarray, ok: bool, u_prev: float, t0: float) -> float:
        """Count the solve, clip the plan to the limits and keep it; its first voltage."""
        self.stats.solves += 1
        if not ok:
            self.stats.failures += 1
        c = self.cfg
        U = np.clip(U, -c.V_max, c.V_max)
        U[0] = float(np.clip(U[0], u_prev - c.du_max, u_prev + c.du_max))
        self.U = U
        self.stats.solve_s.append(time.perf_counter() - t0)
        return float(U[0])

    def summary(self) -> Dict[str, float]:
        """Solve-time percentiles (ms) and counters."""
        return {**solve_time_summary(self.stats.solve_s), "solver_failures": int(self.stats.failures),
                "constrained_solves": int(self.stats.constrained)}


def solve_time_summary(solve_s) -> Dict[str, float]:
    """Median, p95, p99 and max of the solve times, in ms."""
    s = np.asarray(solve_s, dtype=float) * 1e3
    if s.size == 0:
        s = np.zeros(1)
    return {"solve_ms_median": float(np.median(s)), "solve_ms_p95": float(np.percentile(s, 95)),
            "solve_ms_p99": float(np.percentile(s, 99)), "solve_ms_max": float(np.max(s))}
