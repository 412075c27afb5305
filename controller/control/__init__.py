"""Control: the MPC and its prediction model, the EKF, the PID and open-loop baselines, the scenarios."""
from .controllers import MPCController, OpenLoopController, PIDController, PIDGains
from .estimator import EKF, EKFConfig
from .mpc import MPC, MPCConfig
from .prediction import PredictionModel

__all__ = ["EKF", "EKFConfig", "MPC", "MPCConfig", "MPCController", "OpenLoopController", "PIDController", "PIDGains",
           "PredictionModel"]
