"""The controllers a run can use: MPC (with EKF), PID, and the thesis's open-loop voltage."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, Optional

import numpy as np

from controller.control.estimator import EKF, EKFConfig
from controller.control.mpc import MPC, MPCConfig
from models.parameters import IPMCParams
from models.stepper import PlantStepper


class MPCController:
    """EKF + MPC: measures the sensor reading and the shunt current, commands the driver."""

    def __init__(self, p: IPMCParams, reference: Callable[[float], float], cfg: MPCConfig,
                 ekf_cfg: EKFConfig = EKFConfig(), prediction_model: str = "physics") -> None:
        self.p, self.reference, self.cfg = p, reference, cfg
        vparams = ()
        if prediction_model not in ("physics", "chapter4"):
            from models.variants import VARIANTS, load_fitted

            if prediction_model not in VARIANTS:
                raise ValueError(f"prediction model {prediction_model!r} is unknown; choose physics, "
                                 f"{', '.join(VARIANTS)} (chapter4 cannot control)")
            vparams = load_fitted("A")[prediction_model]["params"]  # fitted to the nominal specimen
        self.mpc = MPC(p, cfg, variant=prediction_model, variant_params=vparams)
        self.ekf = EKF(self.mpc.model, ekf_cfg)
        self.sample_time = cfg.Ts
        self.u = 0.0
        self.started = False

    def current(self, meas: Dict[str, float]) -> float:
        """The measured current: shunt voltage / R_series, or the ammeter reading."""
        if "v_shunt" in meas and self.p.R_series > 0:
            return meas["v_shunt"] / self.p.R_series
        return meas["i"]

    def __call__(self, t: float, meas: Dict[str, float]) -> float:
        if self.started:
            self.ekf.predict_update(self.u, meas["y_meas"], self.current(meas))
        else:
            self.ekf.update(meas["y_meas"], self.current(meas), self.u)
        self.started = True
        Ts, N = self.cfg.Ts, self.cfg.N
        ref = [self.reference(t + (k + 1) * Ts) for k in range(N)]
        self.u = self.mpc.control(self.ekf.x, self.ekf.a, self.ekf.d, ref, self.u)
        self.last_solve_ms = self.mpc.stats.solve_s[-1] * 1e3
        return self.u

    def summary(self) -> dict:
        """Solver statistics."""
        return self.mpc.summary()


@dataclass
class PIDGains:
    """PID gains on the tip error in m (V/m, V/(m s), V s/m) and the derivative filter.

    Tuned by grid search (kp 100-8000, ki 0-1e5, kd 0-30) on the nominal model at
    Ts = 10 ms for the least RMS error over the 20 s sine scenario; higher kp
    destabilises the lightly damped bending mode.  The same gains overshoot the step
    by ~40 %: one fixed PID cannot serve both, which is the point of the comparison.
    """

    kp: float = 600.0
    ki: float = 3.0e4
    kd: float = 0.0
    tf: float = 0.01  # s, derivative filter time constant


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


class OpenLoopController:
    """The thesis's approach (5.5): the voltage computed in advance from the model, applied open-loop."""

    def __init__(self, p: IPMCParams, reference: Callable[[float], float], cfg: MPCConfig, duration: float,
                 comm_step: float = 1e-3) -> None:
        self.sample_time = cfg.Ts
        planner = MPCController(p, reference, cfg)
        plant = PlantStepper(p)  # the nominal model stands in for the strip while planning
        n = int(round(duration / cfg.Ts)) + 1
        self.plan = np.zeros(n)
        per = max(1, int(round(cfg.Ts / comm_step)))
        a = plant.outputs(0.0)
        for k in range(n):
            u = planner(k * cfg.Ts, {"y_meas": a.y_tip, "i": a.i, "v_shunt": a.i * p.R_series})
            self.plan[k] = u
            for _ in range(per):
                a = plant.advance(u, comm_step)

    def __call__(self, t: float, meas: Dict[str, float]) -> float:
        k = min(int(round(t / self.sample_time)), len(self.plan) - 1)
        return float(self.plan[k])

    def summary(self) -> dict:
        """No solver in the loop."""
        return {"solver_failures": 0}
