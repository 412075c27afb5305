"""VoltageDriver_native.fmu and LaserSensor_native.fmu: the bench instruments in C, so that a bench can be all native.

The formulas are those of models.voltage_driver (waveform, DAC code, slew) and models.laser_sensor (lag,
reading), generated as C by casadi from the same functions the Python FMUs evaluate; the back ends
(fmu_src/c/native/driver_backend.c, sensor_backend.c) hold the stepping of the models in C (the DAC's update grid,
the dead time's history), on the co-simulation front of fmu_src/build/array_fmu.py.  The variables, units, ranges and
start values are those of VoltageDriver.fmu and LaserSensor.fmu, from the same specifications; the numbers are
the same (tests/test_bench_native.py).  LaserSensor_native has no noise generator: noise_sigma must be 0 there.
"""
from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path
from typing import Callable, Dict, List, Optional

import casadi as ca

from ipmc_fmu.models import laser_sensor, voltage_driver
from ipmc_fmu.models.parameters import IntegerSpec, ParamSpec

from .array_fmu import NativeFMU, Var, build, documentation
from .front_tables import Tables, render
from .sources import NATIVE

DRIVER_IDENT, SENSOR_IDENT = "VoltageDriver_native", "LaserSensor_native"
NATIVE_BENCH_FILES = (f"{DRIVER_IDENT}.fmu", f"{SENSOR_IDENT}.fmu")
SENSOR_HISTORY = 8192  # inputs the dead time keeps at most (a dead time of 1 s at steps down to ~0.12 ms)


def _sym(*names: str) -> List[ca.SX]:
    return [ca.SX.sym(n) for n in names]


def _driver_functions() -> List[ca.Function]:
    wave_in = _sym("mode", "amplitude", "frequency", "offset", "start_time", "t", "V_cmd")
    latch_in, slew_in = _sym("cmd", "limit", "lsb"), _sym("V", "held", "rate", "span")
    return [ca.Function("ipmcd_waveform", wave_in, [voltage_driver.waveform_value(*wave_in)]),
            ca.Function("ipmcd_latch", latch_in, [voltage_driver.latch(*latch_in)]),
            ca.Function("ipmcd_slew", slew_in, [voltage_driver.slew(*slew_in)])]


def _sensor_functions() -> List[ca.Function]:
    lag_in, read_in = _sym("z", "y", "dt", "response_time"), _sym("z", "noise", "range", "resolution", "v_full")
    return [ca.Function("ipmcs_lag", lag_in, [laser_sensor.lag(*lag_in)]),
            ca.Function("ipmcs_read", read_in, list(laser_sensor.read(*read_in)))]


def _generated(stem: str, functions: List[ca.Function], constants: Dict[str, float]) -> Dict[str, str]:
    """<stem>.c/.h from casadi, and <stem>_config.h with the model's constants."""
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator(f"{stem}.c", {"with_header": True})
        for f in functions:
            gen.add(f)
        gen.generate(tmp + "/")
        out = {f"{stem}.c": (Path(tmp) / f"{stem}.c").read_text(), f"{stem}.h": (Path(tmp) / f"{stem}.h").read_text()}
    out[f"{stem}_config.h"] = render(Tables(f"{stem}_config.h", "fmu_src/build/instruments_native.py from models/",
                                            defines=list(constants.items())))
    return out


def _parameters(specs: Dict[str, ParamSpec], ints: Dict[str, IntegerSpec], defaults,
                start: Dict[str, float]) -> List[Var]:
    values = {**dataclasses.asdict(defaults), **start}
    out = [Var(n, "Real", "parameter", "fixed", s.unit, float(values[n]), s.description, s.lo, s.hi, s.lo_open)
           for n, s in specs.items()]
    return out + [Var(n, "Integer", "parameter", "fixed", "", int(values[n]), s.description, s.lo, s.hi)
                  for n, s in ints.items()]


def _backend(name: str) -> Dict[str, str]:
    return {n: (NATIVE / n).read_text(encoding="utf-8") for n in (name, "bench_calls.h")}


def driver_fmu(start: Optional[Dict[str, float]] = None) -> NativeFMU:
    """VoltageDriver_native's variables: those of VoltageDriver.fmu."""
    io = voltage_driver.DRIVER_IO
    vars_ = [Var("V_cmd", "Real", "input", "continuous", io["V_cmd"][0], 0.0, io["V_cmd"][1]),
             Var("V", "Real", "output", "continuous", io["V"][0], None, io["V"][1])]
    vars_ += _parameters(voltage_driver.DRIVER_PARAMETERS, voltage_driver.DRIVER_INTEGERS,
                         voltage_driver.DriverParams(), start or {})
    return NativeFMU(DRIVER_IDENT, vars_, "Voltage driver (native C): DAC update rate, resolution, saturation, slew "
                     "rate; step/sine/square waveforms", 1.0, 1e-3)


def sensor_fmu(start: Optional[Dict[str, float]] = None) -> NativeFMU:
    """LaserSensor_native's variables: those of LaserSensor.fmu."""
    io = laser_sensor.SENSOR_IO
    vars_ = [Var("y", "Real", "input", "continuous", io["y"][0], 0.0, io["y"][1]),
             Var("y_meas", "Real", "output", "continuous", io["y_meas"][0], None, io["y_meas"][1]),
             Var("v_out", "Real", "output", "continuous", io["v_out"][0], None, io["v_out"][1]),
             Var("in_range", "Boolean", "output", "discrete", "", None,
                 "false while the deflection is outside the measuring range")]
    vars_ += _parameters(laser_sensor.SENSOR_PARAMETERS, laser_sensor.SENSOR_INTEGERS, laser_sensor.SensorParams(),
                         start or {})
    return NativeFMU(SENSOR_IDENT, vars_, "Laser displacement sensor OMRON Z4M-W40 (native C): response time, "
                     "resolution, range (no noise: use LaserSensor.fmu for noise)", 1.0, 1e-4)


def build_driver_native(dest_dir: Path, start: Optional[Dict[str, float]] = None, log: Callable = print,
                        name: Optional[str] = None, platforms: str = "host") -> Path:
    """dest_dir/VoltageDriver_native.fmu (start: other start values of its parameters)."""
    fmu = driver_fmu(start)
    sources = _generated("ipmcd_model", _driver_functions(),
                         {"IPMCD_MAX_UPDATES": voltage_driver.MAX_UPDATES, "IPMCD_TIME_TOL": voltage_driver.TIME_TOL,
                          "IPMCD_EXTERNAL": voltage_driver.EXTERNAL})
    sources.update(_backend("driver_backend.c"))
    doc = documentation(fmu, f"<p>{voltage_driver.__doc__.splitlines()[0]}</p><p>Native C, no Python.</p>")
    return build(fmu, sources, {"driver_backend": "-O2", "ipmcd_model": "-O2"}, dest_dir, doc, name, log, platforms)


def build_sensor_native(dest_dir: Path, start: Optional[Dict[str, float]] = None, log: Callable = print,
                        name: Optional[str] = None, platforms: str = "host") -> Path:
    """dest_dir/LaserSensor_native.fmu (start: other start values of its parameters)."""
    fmu = sensor_fmu(start)
    sources = _generated("ipmcs_model", _sensor_functions(),
                         {"IPMCS_LAG": laser_sensor.LAG, "IPMCS_TIME_TOL": laser_sensor.TIME_TOL,
                          "IPMCS_HISTORY": SENSOR_HISTORY})
    sources.update(_backend("sensor_backend.c"))
    doc = documentation(fmu, f"<p>{laser_sensor.__doc__.splitlines()[0]}</p><p>Native C, no Python; no noise.</p>")
    return build(fmu, sources, {"sensor_backend": "-O2", "ipmcs_model": "-O2"}, dest_dir, doc, name, log, platforms)
