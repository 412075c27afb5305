"""IPMC actuator model library: the single source of the thesis equations.

Modules: `parameters` (defaults, units, ranges), `electrical` (3.1-3.18),
`mechanical` (3.19-3.31, bending mode), `plant` (the composed state equations),
`stepper` (FMU time stepping), `specimens` (Table 2), `backend` (float/numpy/casadi).
"""
from .parameters import PARAMETERS, IPMCParams, check_parameter, check_voltage
from .plant import N_STATES, REST, STATE_NAMES, algebraic, rhs, steady_state
from .specimens import specimen

__all__ = [
    "IPMCParams", "PARAMETERS", "check_parameter", "check_voltage",
    "N_STATES", "REST", "STATE_NAMES", "algebraic", "rhs", "steady_state", "specimen",
]
