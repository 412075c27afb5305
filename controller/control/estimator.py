"""Extended Kalman filter on the prediction model, with the disturbance states of (4.17).

State z = [x (6 plant states), a (log-factors on the adapted parameters), d];
measurements: the sensor reading y_meas = y_tip(x; a) + d and the shunt current
i(x, u; a).  a and d are random walks: the filter re-identifies the hydration-
dependent parameters while it runs, and d keeps tracking offset-free for what
the model cannot explain.  The filter's equations are casadi functions of (z, P), run as
generated C when a compiler is at hand (controller.control.compiled_functions).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional, Tuple

import casadi as ca
import numpy as np

from ipmc_fmu.controller.control.compiled_functions import compile_functions
from ipmc_fmu.controller.control.prediction import PredictionModel, augmented, augmented_flow, is_literature


@dataclass(frozen=True)
class EKFConfig:
    """Noise levels (standard deviations per sample)."""

    # sensor reading (m) and current (A): noise, quantisation and what the model cannot explain; None (here and
    # below): the prediction model's (MODEL_DEFAULTS)
    sigma_y: Optional[float] = None
    sigma_i: Optional[float] = None
    q_charge: float = 1e-7  # process noise on the charge (C per sample)
    q_state: float = 1e-4  # on the migration states
    q_w: float = 1e-7  # on the conductance work
    q_eta: float = 1e-7  # on the mode deflection (m)
    q_eta_dot: float = 1e-4  # on its velocity (m/s)
    q_a: float = 3e-4  # random walk of the log-factors (per sample)
    q_a_scale: Optional[Tuple[Tuple[str, float], ...]] = None  # (name, factor on q_a) of some factors' walks
    q_d: float = 1e-6  # offset random walk (m)
    a_spread: float = 0.2  # prior standard deviation of the log-factors
    a_spread_scale: Optional[Tuple[Tuple[str, float], ...]] = None  # (name, factor on a_spread) of some priors
    a_limit: float = 0.7  # |log-factor| bound: the estimate stays within a factor 2 of nominal

    def for_model(self, prediction_model: str = "physics") -> "EKFConfig":
        """Self with its unset fields resolved for the prediction model (MODEL_DEFAULTS)."""
        defaults = MODEL_DEFAULTS["literature" if is_literature(prediction_model) else "physics"]
        return dataclasses.replace(self, **{k: v for k, v in defaults.items() if getattr(self, k) is None})


# What the filters assume, per prediction model (docs/model.md C11, C13, C14).  The physics prediction adapts
# seven factors: trusting the readings less keeps them from chasing the sensor's noise and the current's detail;
# r_1 sets R_s only while the ions migrate (m_r away from +-1), where it acts with r_0, so its walk is slower and
# R_s's level is left to r_0; on a sine of one frequency the current is fitted alike by r_0 and by R_p, C_0 and
# r_1 together, so r_0's prior is broader and R_p's, r_1's and beta_r's narrower: in the first samples an r_0
# drift is taken by r_0, not spread over the three (beta_r's share mistimes the migration state's zero crossing,
# where the tip's rate kinks, C13); their own drifts still come out of the data over the run.  E's factor (the
# bending mode, C14) keeps the defaults.  A literature tip model's filter adapts two factors and keeps what its
# loops were measured with (C8-C10).
MODEL_DEFAULTS = {
    "physics": {"sigma_y": 1.2e-5, "sigma_i": 6e-6, "q_a_scale": (("r_1", 0.3),),
                "a_spread_scale": (("r_0", 2.5), ("R_p", 0.3), ("r_1", 0.3), ("beta_r", 0.3))},
    "literature": {"sigma_y": 8e-6, "sigma_i": 2e-6, "q_a_scale": (), "a_spread_scale": ()},
}


def _filter_functions(model: PredictionModel, Q: np.ndarray, R: np.ndarray, a_limit: float) -> dict:
    """The filter's predict, update and predict-then-update as casadi functions of (z, P, u, y, i, R_series)."""
    fz, hz = augmented(model)
    n, nx, na = len(Q), model.n_x, model.n_a
    z, P = ca.SX.sym("z", n), ca.SX.sym("P", n, n)
    u, y, i, r = ca.SX.sym("u"), ca.SX.sym("y"), ca.SX.sym("i"), ca.SX.sym("R_series")

    def predict(z, P):  # time update with the input held over one sample
        z_next, A = fz(z, u, r)
        return z_next, A @ P @ A.T + Q

    def update(z, P, row=None):  # measurement update with the sensor reading and the shunt current (or one)
        h, H = hz(z, u, r)
        m, Rm = ca.vertcat(y, i), ca.DM(R)
        if row is not None:
            h, H, m, Rm = h[row], H[row, :], m[row], Rm[row, row]
        S = H @ P @ H.T + Rm
        K = ca.solve(S, H @ P).T
        z = z + K @ (m - h)
        a = z[nx:nx + na]
        z = ca.vertcat(z[:nx], ca.fmin(ca.fmax(a, -a_limit), a_limit), z[nx + na:])  # keep the parameters physical
        I_KH = ca.DM.eye(n) - K @ H
        return z, I_KH @ P @ I_KH.T + K @ Rm @ K.T  # Joseph form: stays symmetric positive

    ins = [z, P, u, y, i, r]
    functions = {"ekf_predict": ca.Function("ekf_predict", ins, list(predict(z, P))),
                 "ekf_update": ca.Function("ekf_update", ins, list(update(z, P))),
                 "ekf_step": ca.Function("ekf_step", ins, list(update(*predict(z, P))))}
    # the loop-delay compensation (docs/model.md B3): the time update over a part dt of a sample, with the
    # process noise of that part, and the update by one of the two measurements when they are of different ages
    dt, t0, fd = ca.SX.sym("dt"), ca.SX.sym("t0"), augmented_flow(model)
    z_dt, A_dt = fd(z, u, dt, r, t0)
    functions["ekf_advance"] = ca.Function("ekf_advance", [z, P, u, dt, r, t0],
                                           [z_dt, A_dt @ P @ A_dt.T + Q * (dt / model.Ts)])
    for name, row, meas in (("ekf_update_y", 0, y), ("ekf_update_i", 1, i)):
        functions[name] = ca.Function(name, [z, P, u, meas, r], list(update(z, P, row)))
    return functions


@dataclass(frozen=True)
class LoopDelays:
    """Ages of the measurements and the command's delay in the loop (s): docs/model.md B3.

    y: how old the sensor reading is when the controller samples; i: how old the current is; u: how long
    after the sample the plant receives the command.  All 0 with the Gauss-Seidel master of `ipmc control`;
    a Jacobi master (fmpy.ssp, libcosim, Ecos, OMSimulator) delays each connection by one communication step.
    """

    y: float = 0.0
    i: float = 0.0
    u: float = 0.0

    @property
    def any(self) -> bool:
        """True when the loop has a delay to compensate."""
        return bool(self.y or self.i or self.u)

    def validated(self, Ts: float) -> "LoopDelays":
        """Self, or ValueError naming the value and the limit (each >= 0, u + y <= Ts, u + i <= Ts)."""
        for name in ("y", "i", "u"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"loop delay {name} = {v!r} s must be a finite number >= 0")
        for name in ("y", "i"):
            if self.u + getattr(self, name) > Ts:
                raise ValueError(f"loop delays u + {name} = {self.u + getattr(self, name)!r} s must not exceed the "
                                 f"sample time Ts = {Ts!r} s")
        return self


class EKF:
    """Discrete EKF at the controller's sample time."""

    def __init__(self, model: PredictionModel, cfg: EKFConfig = EKFConfig(), compile_code: bool = True) -> None:
        self.cfg = cfg = cfg.for_model(model.variant)
        self.n_a = na = model.n_a
        self.n_x = nx = model.n_x
        held = int(model.command_steps > 1)  # the last command, a state the filter knows exactly (no noise)
        extra = nx - 4 - held  # the tip states: the bending mode (physics) or a variant's states
        p_tip = ([1e-10, 1e-8] if model.variant == "physics" else [1e-10] * extra) + [0.0] * held
        q_tip = ([cfg.q_eta, cfg.q_eta_dot] if model.variant == "physics" else [cfg.q_eta] * extra) + [0.0] * held
        self.z = np.r_[np.zeros(nx), np.zeros(na), 0.0]
        self.command_state = nx - 1 if held else None  # index of the last command in z
        spreads = [cfg.a_spread * dict(cfg.a_spread_scale).get(name, 1.0) for name in model.adapted]
        self.P = np.diag(np.r_[1e-10, 1e-6, 1e-6, 1e-10, p_tip, np.square(spreads), 1e-10])
        walks = [cfg.q_a * dict(cfg.q_a_scale).get(name, 1.0) for name in model.adapted]
        self.Q = np.diag(np.square(np.r_[cfg.q_charge, cfg.q_state, cfg.q_state, cfg.q_w, q_tip, walks, cfg.q_d]))
        self.R = np.diag(np.square([cfg.sigma_y, cfg.sigma_i]))
        self.R_series = float(model.p.R_series)  # the model's series resistance, an input of every function
        self.functions = _filter_functions(model, self.Q, self.R, cfg.a_limit)
        # one generated C library per filter (compiled once into the user cache), casadi without a compiler
        if compile_code:
            self._fn = compile_functions(self.functions, "ekf")

    def hold_command(self, u: float) -> None:
        """Set the last command the model's staircase starts from (a held command's model has none)."""
        if self.command_state is not None:
            self.z[self.command_state] = u

    def predict(self, u: float) -> None:
        """Time update with the input held over one sample."""
        self.z, self.P = self._fn["ekf_predict"](self.z, self.P, u, 0.0, 0.0, self.R_series)

    def update(self, y_meas: float, i_meas: float, u: float) -> None:
        """Measurement update with the sensor reading and the shunt current."""
        self.z, self.P = self._fn["ekf_update"](self.z, self.P, u, y_meas, i_meas, self.R_series)

    def predict_update(self, u: float, y_meas: float, i_meas: float) -> None:
        """predict(u), then update(y_meas, i_meas, u), in one call."""
        self.z, self.P = self._fn["ekf_step"](self.z, self.P, u, y_meas, i_meas, self.R_series)

    def delayed_step(self, u: float, y_meas: float, i_meas: float, Ts: float, delays: LoopDelays,
                     first: bool) -> None:
        """One sample of the delay-compensated filter (ipmc_controller.c does the same in C).

        The estimate is kept at the instant the last command reached the plant: from there u was held over one
        sample; the two measurements fall inside it, Ts - delays.u - delays.y and ... - delays.i after its start.
        At the first sample both measure the initial state and only the delay of the command is predicted.
        """
        if first:
            self.update(y_meas, i_meas, u)
            self._advance(u, 0.0, delays.u)
            return
        ty, ti = Ts - delays.u - delays.y, Ts - delays.u - delays.i
        if ty == ti:
            self._advance(u, 0.0, ty)
            self.update(y_meas, i_meas, u)
        else:
            order = [(ty, "ekf_update_y", y_meas), (ti, "ekf_update_i", i_meas)]
            done = 0.0
            for at, name, value in sorted(order, key=lambda e: e[0]):
                self._advance(u, done, at - done)
                self.z, self.P = self._fn[name](self.z, self.P, u, value, self.R_series)
                done = at
            ti = done
        self._advance(u, ti, Ts - ti)

    def advance(self, u: float, dt: float) -> None:
        """Advance the estimate over dt from the sample's start, no measurement (a reading set aside; the C's)."""
        self._advance(u, 0.0, dt)

    def _advance(self, u: float, t0: float, dt: float) -> None:
        if dt > 0.0:
            self.z, self.P = self._fn["ekf_advance"](self.z, self.P, u, dt, self.R_series, t0)

    @property
    def x(self) -> np.ndarray:
        """Plant-state estimate."""
        return self.z[:self.n_x]

    @property
    def a(self) -> np.ndarray:
        """Estimated log-factors on the adapted parameters (0 = nominal)."""
        return self.z[self.n_x:self.n_x + self.n_a]

    @property
    def d(self) -> float:
        """Offset estimate (m)."""
        return float(self.z[self.n_x + self.n_a])
