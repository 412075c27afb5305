"""Model parameters: defaults (Table 1, section 3.1, 5.5), units, allowed ranges, validation.

This is the single place where parameter values, units and limits live; the FMU
interface, the documentation and the identification bounds are generated from
`PARAMETERS`.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Dict, NamedTuple

# Step experiment of section 3.1 / 5.5: the calibration point of Table 1.
V_STEP_THESIS = 0.1714  # V
Y_STEP_THESIS = 4.5e-3  # m, settled tip deflection of the 171.4 mV step (section 5.5)

# Table 1 (specimen A, 4 x 1 cm, 200 um, at 171.4 mV).
_C0, _C1, _BETA_C = 0.044, 0.1, 0.6
_R0, _R1, _BETA_R = 91.3, 0.1, 0.9


class ParamSpec(NamedTuple):
    """Unit, allowed interval and meaning of one parameter."""

    unit: str
    lo: float  # lower bound
    lo_open: bool  # True: value must be > lo, False: >= lo
    hi: float  # upper bound (inclusive)
    description: str


INF = math.inf


class IntegerSpec(NamedTuple):
    """Allowed interval [lo, hi] and meaning of one Integer parameter."""

    lo: int
    hi: int
    description: str

PARAMETERS: Dict[str, ParamSpec] = {
    # geometry (Table 2)
    "L": ParamSpec("m", 1e-4, False, 1.0, "free length of the cantilevered strip (Table 2)"),
    "w": ParamSpec("m", 1e-4, False, 1.0, "width of the strip (Table 2)"),
    "h": ParamSpec("m", 1e-6, False, 0.01, "thickness of the strip (Table 2)"),
    # electrical (3.1)-(3.9), Table 1
    "R_p": ParamSpec("Ohm", 1e-6, False, 1e12, "polymer/electrode parallel resistance R_p (3.1)"),
    "r_0": ParamSpec("Ohm", 1e-6, False, 1e12, "final series resistance r_0 of R_s (3.8)"),
    "r_1": ParamSpec("1", 0.0, False, 1e6, "logistic shape factor r_1 of R_s (3.8)"),
    "beta_r": ParamSpec("1/s", 0.0, True, 1e6, "rate beta_r of R_s (3.8)"),
    "C_0": ParamSpec("F", 1e-12, False, 1e6, "final capacitance C_0 (3.9)"),
    "c_1": ParamSpec("1", 0.0, False, 1e6, "logistic shape factor c_1 of C (3.9)"),
    "beta_c": ParamSpec("1/s", 0.0, True, 1e6, "rate beta_c of C (3.9)"),
    "V_sign": ParamSpec("V", 0.0, True, 1.0, "voltage scale of the smooth polarity switch of the migration laws"),
    "R_series": ParamSpec("Ohm", 0.0, False, 1e12, "series resistance (shunt + clamp contact), section 5.3"),
    # mechanical (3.19)-(3.27) and the first bending mode
    "k_y": ParamSpec("m/A", -1e6, False, 1e6, "tip-law gain k_y of (3.19)"),
    "E": ParamSpec("Pa", 1e3, False, 1e13, "Young's modulus of the strip"),
    "rho": ParamSpec("kg/m3", 1.0, False, 1e5, "density of the strip"),
    "zeta": ParamSpec("1", 0.0, False, 10.0, "damping ratio of the first bending mode"),
    # operating limit
    "V_max": ParamSpec("V", 0.0, True, 10.0, "largest voltage the specimen tolerates"),
}


def _rs_initial(r_0: float, r_1: float) -> float:
    return r_0 / (1.0 + r_1)  # (3.8) at t = 0


def default_k_y(r_0: float = _R0, r_1: float = _R1) -> float:
    """k_y such that the 171.4 mV step settles at 4.5 mm (section 5.5): y_inf = k_y V / R_s(0)."""
    return Y_STEP_THESIS * _rs_initial(r_0, r_1) / V_STEP_THESIS


@dataclass(frozen=True)
class IPMCParams:
    """All parameters of the composed IPMC plant (SI units). Defaults: specimen A, Table 1."""

    L: float = 0.04
    w: float = 0.01
    h: float = 200e-6
    R_p: float = 351.0  # section 3.1, specimen A at 171.4 mV
    r_0: float = _R0
    r_1: float = _R1
    beta_r: float = _BETA_R
    C_0: float = _C0
    c_1: float = _C1
    beta_c: float = _BETA_C
    V_sign: float = 5e-3
    R_series: float = 0.0
    k_y: float = default_k_y()
    # DuPont Nafion N117 data sheet: tensile modulus 249 MPa (23 C, 50 % RH), density 1.98 g/cm3.
    E: float = 249e6
    rho: float = 1980.0
    # Assumed light damping of a thin strip in air; identified from data by `ipmc identify`.
    zeta: float = 0.1
    beam: bool = True
    V_max: float = 4.0  # IPMCs are commonly driven at 1-5 V (docs/model.md, "Voltage limit")

    def replace(self, **changes: Any) -> "IPMCParams":
        """Copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes).validated()

    def as_dict(self) -> Dict[str, Any]:
        """Parameters as a plain dict (FMU parameter names)."""
        return dataclasses.asdict(self)

    def validated(self) -> "IPMCParams":
        """Return self after checking every numeric parameter against `PARAMETERS`."""
        for name, spec in PARAMETERS.items():
            check_parameter(name, getattr(self, name), spec)
        return self


def allowed_range(spec: ParamSpec) -> str:
    """Human-readable interval, e.g. '(0, inf)' or '[0, 10]'."""
    left = "(" if spec.lo_open else "["
    return f"{left}{spec.lo:g}, {spec.hi:g}]" if spec.hi != INF else f"{left}{spec.lo:g}, inf)"


def check_parameter(name: str, value: Any, spec: ParamSpec | None = None) -> None:
    """Raise ValueError naming the parameter, its value and the allowed range if it is invalid."""
    spec = spec or PARAMETERS[name]
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"parameter {name} = {value!r} is not a number; allowed range {allowed_range(spec)} "
                         f"{spec.unit}") from None
    bad = not math.isfinite(v) or v > spec.hi or (v <= spec.lo if spec.lo_open else v < spec.lo)
    if bad:
        raise ValueError(f"parameter {name} = {v!r} {spec.unit} is outside the allowed range {allowed_range(spec)}")


def check_integer(name: str, value: Any, spec: IntegerSpec) -> int:
    """Return value as int, or raise ValueError naming the parameter, its value and its range."""
    try:
        v = int(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"parameter {name} = {value!r} is not an integer; allowed range "
                         f"[{spec.lo}, {spec.hi}]") from None
    if v != value or not spec.lo <= v <= spec.hi:
        raise ValueError(f"parameter {name} = {value!r} is outside the allowed range [{spec.lo}, {spec.hi}]")
    return v


def check_voltage(V: Any, name: str = "V") -> float:
    """Return V as float, or raise ValueError if it is not a finite number."""
    try:
        v = float(V)
    except (TypeError, ValueError):
        raise ValueError(f"input {name} = {V!r} is not a number; a finite voltage in V is required") from None
    if not math.isfinite(v):
        raise ValueError(f"input {name} = {v!r} V is not finite; a finite voltage in V is required")
    return v


def parse_assignments(items, option: str, what: str = "VALUE") -> Dict[str, float]:
    """Command-line 'NAME=NUMBER' items -> {NAME: NUMBER}, NAME a model parameter (errors name the item)."""
    out: Dict[str, float] = {}
    for item in items:
        name, sep, value = str(item).partition("=")
        if not sep or name not in PARAMETERS:
            raise ValueError(f"{option} {item!r}: expected NAME={what} with NAME one of {', '.join(PARAMETERS)}")
        if name in out:
            raise ValueError(f"{option}: {name} is given twice ({name}={out[name]!r} and {item!r}); give it once")
        try:
            out[name] = float(value)
        except ValueError:
            raise ValueError(f"{option} {item!r}: {value!r} is not a number") from None
    return out


TABLE_1 = {"C_0": _C0, "c_1": _C1, "beta_c": _BETA_C, "r_0": _R0, "r_1": _R1, "beta_r": _BETA_R}
