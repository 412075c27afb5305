"""Extended Kalman filter on the prediction model, with the disturbance states of (4.17).

State z = [x (6 plant states), theta, d]; measurements: the sensor reading
y_meas = (1 + theta) y_tip(x) + d and the shunt current i(x, u).  theta and d are
random walks, so tracking stays offset-free when the plant differs from the model.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.prediction import N_DIST, PredictionModel, augmented
from models.plant import N_STATES


@dataclass
class EKFConfig:
    """Noise levels (standard deviations per sample)."""

    sigma_y: float = 2e-6  # sensor reading (m)
    sigma_i: float = 2e-6  # current (A)
    q_charge: float = 1e-6  # process noise on the charge (C per sample)
    q_state: float = 1e-4  # on the migration states
    q_w: float = 1e-6  # on the conductance work
    q_eta: float = 1e-6  # on the mode deflection (m)
    q_eta_dot: float = 1e-4  # on its velocity (m/s)
    q_theta: float = 2e-3  # gain-error random walk
    q_d: float = 2e-6  # offset random walk (m)


class EKF:
    """Discrete EKF at the controller's sample time."""

    def __init__(self, model: PredictionModel, cfg: EKFConfig = EKFConfig()) -> None:
        self.f, self.h = augmented(model)
        self.cfg = cfg
        n = N_STATES + N_DIST
        self.z = np.zeros(n)
        self.P = np.diag([1e-8, 1e-4, 1e-4, 1e-8, 1e-8, 1e-6, 1e-4, 1e-8])
        self.Q = np.diag(np.square([cfg.q_charge, cfg.q_state, cfg.q_state, cfg.q_w, cfg.q_eta, cfg.q_eta_dot,
                                    cfg.q_theta, cfg.q_d]))
        self.R = np.diag(np.square([cfg.sigma_y, cfg.sigma_i]))

    def predict(self, u: float) -> None:
        """Time update with the input held over one sample."""
        z, A = self.f(self.z, u)
        self.z = np.asarray(z).ravel()
        A = np.asarray(A)
        self.P = A @ self.P @ A.T + self.Q

    def update(self, y_meas: float, i_meas: float, u: float) -> None:
        """Measurement update with the sensor reading and the shunt current."""
        h, H = self.h(self.z, u)
        h = np.asarray(h).ravel()
        H = np.asarray(H)
        S = H @ self.P @ H.T + self.R
        K = np.linalg.solve(S, H @ self.P).T
        self.z = self.z + K @ (np.array([y_meas, i_meas]) - h)
        I_KH = np.eye(len(self.z)) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ self.R @ K.T  # Joseph form: stays symmetric positive

    @property
    def x(self) -> np.ndarray:
        """Plant-state estimate."""
        return self.z[:N_STATES]

    @property
    def theta(self) -> float:
        """Gain-error estimate."""
        return float(self.z[N_STATES])

    @property
    def d(self) -> float:
        """Offset estimate (m)."""
        return float(self.z[N_STATES + 1])
