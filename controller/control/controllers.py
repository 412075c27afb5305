"""The controllers a run can use: MPC (with EKF), PID, and the thesis's open-loop voltage (chapter 4)."""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Dict, Optional

import numpy as np

from ipmc_fmu.controller.compiled.cache import enabled
from ipmc_fmu.controller.control import c_controller
from ipmc_fmu.controller.control.estimator import EKF, EKFConfig, LoopDelays
from ipmc_fmu.controller.control.mpc import (
    IMPLAUSIBLE,
    MPC,
    RESTART_AFTER,
    SYMBOLIC_QP_MAX,
    MPCConfig,
    solve_time_summary,
)
from ipmc_fmu.controller.control.prediction import adapted_for, command_level, is_literature
from ipmc_fmu.models.parameters import IPMCParams


class MPCController:
    """EKF + MPC: measures the sensor reading and the shunt current, commands the driver.

    With a C compiler (and N <= 40) the whole sample runs in the C controller library
    (controller.control.c_controller), the same C as dist/ipmc_controller/ and IPMC_MPC.fmu; without one the
    Python classes EKF and MPC run the same steps (casadi functions, qpOASES for the constrained QP).
    """

    def __init__(self, p: IPMCParams, reference: Callable[[float], float], cfg: MPCConfig,
                 ekf_cfg: EKFConfig = EKFConfig(), prediction_model: str = "physics",
                 delays: LoopDelays = LoopDelays(), learning=None) -> None:
        self.p, self.reference, self.cfg, self.prediction_model = p, reference, cfg, prediction_model
        self.learning = learning  # learning.HarmonicLearning for a periodic reference, or None
        self.delays = delays.validated(cfg.Ts)
        vparams = ()
        if is_literature(prediction_model):
            from ipmc_fmu.models.variants import VARIANTS, load_fitted

            if prediction_model not in VARIANTS:
                raise ValueError(f"prediction model {prediction_model!r} is unknown; choose physics, "
                                 f"{', '.join(VARIANTS)} (chapter4 cannot control)")
            vparams = load_fitted("A")[prediction_model]["params"]  # fitted to the nominal specimen
        self.c = None
        if cfg.N <= SYMBOLIC_QP_MAX and enabled():  # an invalid configuration raises in generate_sources
            lib = c_controller.load(c_controller.generate_sources(p, cfg, ekf_cfg, prediction_model, vparams))
            self.c = c_controller.CController(lib, cfg, delays) if lib is not None else None
            if self.c is not None and learning is not None:  # the layer in C too (ipmcctl_step_learning)
                self.c.set_learning(learning.frequency, learning.harmonics, learning.gain, learning.sensor_lag)
        if self.c is None:
            self.mpc = MPC(p, cfg, variant=prediction_model, variant_params=vparams)
            self.ekf = EKF(self.mpc.model, ekf_cfg)
            self._start = (self.ekf.z.copy(), self.ekf.P.copy())  # where the filter starts again when lost
        self.failed_in_row, self.restarts = 0, 0
        self.sample_time = cfg.Ts
        self.command_steps = cfg.for_model(prediction_model).command_steps
        self.u = self.u_last = 0.0
        self.started = False
        self.solve_s: list = []
        self.bad_inputs = 0

    def current(self, meas: Dict[str, float]) -> float:
        """The measured current: shunt voltage / R_series, or the ammeter reading."""
        if "v_shunt" in meas and self.p.R_series > 0:
            return meas["v_shunt"] / self.p.R_series
        return meas["i"]

    def levels(self) -> list:
        """The command over each of the sample's command_steps equal parts: the staircase from the last command."""
        return [command_level(self.u_last, self.u, i, self.command_steps) for i in range(self.command_steps)]

    def __call__(self, t: float, meas: Dict[str, float]) -> float:
        self.u_last = self.u  # the staircase starts from the last command (held by the C library on a bad input)
        return self._sample(t, meas)

    def _sample(self, t: float, meas: Dict[str, float]) -> float:
        Ts, N = self.cfg.Ts, self.cfg.N
        t_u = t + self.delays.u  # the plan starts when the command reaches the plant
        if self.learning is None or self.c is not None:  # the C layer moves the reference itself
            ref = [self.reference(t_u + (k + 1) * Ts) for k in range(N)]
        else:  # the reference moved by what the layer learned of the error the loop leaves (learning.py)
            self.learning.observe(t, self.reference(t), meas["y_meas"])
            ref = [self.reference(tk) + self.learning.correction(tk) for tk in (t_u + (k + 1) * Ts for k in range(N))]
        if self.c is not None:
            t0 = time.perf_counter()
            if self.learning is None:
                u, status = self.c.step(meas["y_meas"], self.current(meas), ref)
            else:
                u, status = self.c.step_learning(t, self.reference(t), meas["y_meas"], self.current(meas), ref)
                self.learning.follow(*self.c.learning_state())
            self.solve_s.append(time.perf_counter() - t0)
            self.last_solve_ms = self.solve_s[-1] * 1e3
            if status == c_controller.BAD_INPUT:  # a non-finite reading: the command is held, counted
                self.bad_inputs += 1
                return self.u
            self.u = u
            return u
        if self._implausible(meas["y_meas"], self.current(meas)):  # set aside, as the C controller does
            if self.started:
                self.ekf.advance(self.u, Ts)
            self.u = self.mpc.hold(self.u)
            self.last_solve_ms = self.mpc.stats.solve_s[-1] * 1e3
            return self.u
        if not self.started:  # the staircase starts from the command the plant holds (as the C's filter)
            self.ekf.hold_command(self.u)
        if self.delays.any:
            self.ekf.delayed_step(self.u, meas["y_meas"], self.current(meas), Ts, self.delays, not self.started)
        elif self.started:
            self.ekf.predict_update(self.u, meas["y_meas"], self.current(meas))
        else:
            self.ekf.update(meas["y_meas"], self.current(meas), self.u)
        self.started = True
        failures = self.mpc.stats.failures
        self.u = self.mpc.control(self.ekf.x, self.ekf.a, self.ekf.d, ref, self.u)
        self.last_solve_ms = self.mpc.stats.solve_s[-1] * 1e3
        self._restart_if_lost(self.mpc.stats.failures == failures)
        return self.u

    def _implausible(self, y: float, i: float) -> bool:
        """A reading no strip on the bench gives (mpc.IMPLAUSIBLE)."""
        R = self.p.R_series
        return abs(y) > IMPLAUSIBLE * self.cfg.y_max or (R > 0.0 and abs(i) > IMPLAUSIBLE * self.cfg.V_max / R)

    def _restart_if_lost(self, ok: bool) -> None:
        """The filter from its start after RESTART_AFTER failed samples in a row or a non-finite estimate (as C)."""
        self.failed_in_row = 0 if ok else self.failed_in_row + 1
        if self.failed_in_row < RESTART_AFTER and np.all(np.isfinite(self.ekf.z)) and np.all(np.isfinite(self.ekf.P)):
            return
        self.ekf.z, self.ekf.P = self._start[0].copy(), self._start[1].copy()
        self.started, self.failed_in_row = False, 0
        self.restarts += 1

    def summary(self) -> dict:
        """Solver statistics and what the filter adapted (its final estimate)."""
        if self.c is None:
            return {**self.mpc.summary(), "filter_restarts": self.restarts, **self.adapted(), **self._learned()}
        n = self.c.counters()
        return {**solve_time_summary(self.solve_s), "solver_failures": n["failures"] + self.bad_inputs,
                "constrained_solves": n["constrained"], "filter_restarts": n["restarts"], **self.adapted(),
                **self._learned()}

    def _learned(self) -> dict:
        if self.learning is None:
            return {"learning": None}
        if self.c is None:
            return self.learning.summary()
        return self.learning.summary(self.c.learning_amplitudes(), self.c.learning_response())

    def adapted(self) -> dict:
        """The adapted parameters' final factors and values, and the output offset (m) the filter ends with."""
        z = self.c.z if self.c is not None else np.asarray(self.ekf.z, dtype=float).ravel()
        names = adapted_for(self.prediction_model)
        a, d = z[len(z) - 1 - len(names):len(z) - 1], float(z[-1])
        return {"adapted": {n: {"factor": float(np.exp(v)), "value": float(getattr(self.p, n) * np.exp(v))}
                            for n, v in zip(names, a, strict=True)}, "output_offset_m": d}


@dataclass(frozen=True)
class PIDGains:
    """PID gains on the tip error in m (V/m, V/(m s), V s/m) and the derivative filter.

    Tuned by optimisation on the nominal model (`benchmarks/tune_pid.py`, which states the rule): the least
    sum of the sine's and the step's RMS errors, plus 10 um per percent of step overshoot above 2 %, by
    Nelder-Mead in log coordinates. Result: 356 um RMS on the 3 mm / 0.6 Hz sine, 41 % overshoot on the 4.5 mm
    step: higher gains destabilise the lightly damped bending mode, and one fixed PID cannot follow the sine
    without overshooting the step, which is the point of the comparison.
    """

    kp: float = 919.7
    ki: float = 2.898e4
    kd: float = 1.0
    tf: float = 0.01084  # s, derivative filter time constant


class PIDController:
    """PID with derivative filter, output clamp and conditional-integration anti-windup."""

    def __init__(self, reference: Callable[[float], float], Ts: float, V_max: float,
                 gains: PIDGains = PIDGains()) -> None:
        self.reference, self.sample_time, self.V_max, self.g = reference, Ts, V_max, gains
        self.integral = 0.0
        self.prev_e: Optional[float] = None
        self.deriv = 0.0

    def __call__(self, t: float, meas: Dict[str, float]) -> float:
        e = self.reference(t) - meas["y_meas"]
        g, Ts = self.g, self.sample_time
        if self.prev_e is not None:
            a = Ts / (g.tf + Ts)
            self.deriv += a * ((e - self.prev_e) / Ts - self.deriv)
        self.prev_e = e
        u = g.kp * e + g.ki * self.integral + g.kd * self.deriv
        if abs(u) < self.V_max or np.sign(u) != np.sign(e):  # integrate unless saturated the same way
            self.integral += e * Ts
        return float(np.clip(g.kp * e + g.ki * self.integral + g.kd * self.deriv, -self.V_max, self.V_max))

    def summary(self) -> dict:
        """No solver."""
        return {"solver_failures": 0}


OPEN_LOOP_WINDOW = 1000  # samples solved at once (10 s at 10 ms); later windows see the earlier steps' responses
OPEN_LOOP_SMOOTHING = 1e-5  # weight of the voltage steps, relative to the model's mean gain


def chapter4_open_loop_voltage(reference: Callable[[float], float], Ts: float, duration: float,
                               V_max: float) -> np.ndarray:
    """The voltage held over each sample, computed in advance from the chapter-4 model (the thesis's method).

    The thesis computed its open-loop voltage by dynamic optimisation on its control-oriented model (chapter 4):
    here the least squares fit of the model's predicted tip to the reference at the end of each sample, with the
    tip a superposition of the power law's step responses (`models.variants.chapter4_unit_step`) to the
    voltage's steps, and a small weight on those steps (the law's 0.16 s dead time makes the bare inverse
    ill-posed); solved window by window, clipped to V_max.
    """
    from scipy.linalg import cho_factor, cho_solve
    from scipy.signal import fftconvolve

    from ipmc_fmu.models.variants import chapter4_unit_step

    n = int(round(duration / Ts)) + 1
    r = np.array([reference((k + 1) * Ts) for k in range(n)])
    s = chapter4_unit_step((np.arange(n) + 1) * Ts)  # tip at the end of sample k + m per volt stepped at sample k
    w = min(OPEN_LOOP_WINDOW, n)
    lag = np.subtract.outer(np.arange(w), np.arange(w))
    S = np.where(lag >= 0, s[np.clip(lag, 0, w - 1)], 0.0)
    A = S.T @ S
    A += OPEN_LOOP_SMOOTHING * float(np.mean(np.diag(A))) * np.eye(w)
    factor = cho_factor(A)
    steps = np.zeros(n)
    for start in range(0, n, w):
        m = min(w, n - start)
        earlier = fftconvolve(steps[:start], s)[start:start + m] if start else 0.0
        rhs = S[:m, :m].T @ (r[start:start + m] - earlier)
        steps[start:start + m] = cho_solve(factor, rhs) if m == w else np.linalg.solve(A[:m, :m], rhs)
    return np.clip(np.cumsum(steps), -V_max, V_max)


class OpenLoopController:
    """The thesis's approach (4.16), (5.5): the voltage computed in advance from its control-oriented model."""

    def __init__(self, p: IPMCParams, reference: Callable[[float], float], cfg: MPCConfig, duration: float,
                 comm_step: float = 1e-3) -> None:
        self.sample_time = cfg.Ts
        # the chapter-4 model has the thesis's published coefficients (specimen A): it knows no other strip
        self.plan = chapter4_open_loop_voltage(reference, cfg.Ts, duration, cfg.V_max)

    def __call__(self, t: float, meas: Dict[str, float]) -> float:
        k = min(int(round(t / self.sample_time)), len(self.plan) - 1)
        return float(self.plan[k])

    def summary(self) -> dict:
        """No solver in the loop."""
        return {"solver_failures": 0}
