"""ipmc-fmu's controller side: everything that uses the built FMUs, through FMI only.

Subpackages, by job: `control` (MPC, EKF, baselines, scenarios), `cosim` (FMU handle, master),
`experiments` (open-loop bench, closed loop, campaigns), `identification`, `reporting` (files,
plots) and `cli`.  The names below are the public API; docs/architecture.md has the picture.
"""
from .reporting.results import project_version

__version__ = project_version()

from .control import EKF, MPC, EKFConfig, MPCConfig, MPCController, OpenLoopController, PIDController, PredictionModel
from .cosim import FMUError, FMUInstance, Master, SystemDescription
from .experiments.closed_loop import ControlRun, RunSettings, run
from .identification import FitResult, Record, fit, load_record

__all__ = [
    "EKF", "EKFConfig", "FMUError", "FMUInstance", "FitResult", "MPC", "MPCConfig", "MPCController", "Master",
    "OpenLoopController", "PIDController", "PredictionModel", "Record", "RunSettings", "ControlRun",
    "SystemDescription",
    "fit", "load_record", "run",
]
