"""Co-simulation: a name-based handle on one FMU instance, and the master that steps a system of FMUs."""
from .fmu_instance import FMUError, FMUInstance
from .master import Master, SystemDescription

__all__ = ["FMUError", "FMUInstance", "Master", "SystemDescription"]
