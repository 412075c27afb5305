"""Build every FMU of the project and the open-loop bench SSPs: IPMC.fmu, IPMC_native.fmu, VoltageDriver.fmu,
LaserSensor.fmu, OpenLoopBench.ssp (step) and OpenLoopBench_sine.ssp (`python build_fmu.py`, `ipmc build`)."""
from __future__ import annotations

import html
import tempfile
import zipfile
from pathlib import Path
from typing import Callable, Dict, List, Optional

from models.params_file import read_params

from . import documentation as doc
from .packaging import HERE, package_fmu
from .ssp import SSP_FILES, driver_defaults, write_ssps

PYTHON_DEFAULTS = "specimen A, Table 1 of the thesis, R_p = 351 Ohm"


def default_dist() -> Path:
    """Where the FMUs go by default: ./dist of the working directory."""
    return Path.cwd() / "dist"


def _source(values: Dict[str, float], params_file: Optional[Path]) -> str:
    if not values:
        return PYTHON_DEFAULTS
    return f"fitted values from {Path(params_file).name}: " + ", ".join(f"{k} = {v:.6g}" for k, v in values.items())


def build_ipmc(dest_dir: Path, params_file: Optional[Path] = None) -> Path:
    """IPMC.fmu (defaults: specimen A, Table 1, or the values of params_file)."""
    values = read_params(params_file) if params_file is not None else {}
    source = _source(values, params_file)
    return package_fmu(HERE / "ipmc_fmu.py", "IPMC", lambda meta: doc.ipmc_documentation(meta, source), dest_dir,
                       defaults=values, profile_in_c=True)


def build_native(dest_dir: Path, ipmc_fmu: Path, params_file: Optional[Path] = None, log: Callable = print) -> Path:
    """IPMC_native.fmu: the plant and interface of ipmc_fmu, in C generated from models/."""
    from . import native_build

    values = read_params(params_file) if params_file is not None else {}
    with zipfile.ZipFile(ipmc_fmu) as z:
        meta = doc.variables_of(z.read("modelDescription.xml"))
    html_doc = doc.ipmc_documentation(meta, _source(values, params_file), native=True)
    return native_build.build(ipmc_fmu, dest_dir, html_doc, values, log=log)


def _bench_fmu(script: str, ident: str, title: str, summary: str, model_module: str, dest_dir: Path,
               defaults: Optional[dict] = None) -> Path:
    import importlib

    model_doc = importlib.import_module(model_module).__doc__
    return package_fmu(HERE / script, ident, lambda meta: doc.model_documentation(title, html.escape(summary),
                                                                                   model_doc, meta), dest_dir,
                       defaults=defaults)


def build_sensor(dest_dir: Path) -> Path:
    """LaserSensor.fmu (OMRON Z4M-W40)."""
    return _bench_fmu("laser_sensor_fmu.py", "LaserSensor", "LaserSensor.fmu: OMRON Z4M-W40 laser displacement sensor",
                      "Input: the true deflection y. Output: the reading y_meas, the analog voltage v_out and in_range.",
                      "models.laser_sensor", dest_dir)


def build_driver(dest_dir: Path, defaults: Optional[dict] = None) -> Path:
    """VoltageDriver.fmu (DAQ analog output / function generator); defaults: other start values of its parameters."""
    return _bench_fmu("voltage_driver_fmu.py", "VoltageDriver", "VoltageDriver.fmu: DAQ analog output / function generator",
                      "Input: the commanded voltage V_cmd (external mode). Output: the voltage V applied to the strip.",
                      "models.voltage_driver", dest_dir, defaults)


def build_ssps(dest_dir: Path) -> List[Path]:
    """The open-loop bench SSPs, one per thesis experiment, each with a driver starting in its waveform."""
    with tempfile.TemporaryDirectory(prefix="ipmc_ssp_") as tmp:
        drivers = {e: build_driver(Path(tmp) / e, driver_defaults(e)) for e in SSP_FILES}
        return write_ssps(dest_dir, drivers)


def build_all(dest_dir: Optional[Path] = None, params_file: Optional[Path] = None, log: Callable = print) -> List[Path]:
    """Every FMU of the project and the open-loop bench SSP, into dest_dir (default ./dist); their paths."""
    dest_dir = Path(dest_dir) if dest_dir is not None else default_dist()
    log(f"build: IPMC.fmu (pythonfmu) into {dest_dir} ...")
    ipmc = build_ipmc(dest_dir, params_file)
    log("build: IPMC_native.fmu (casadi C code, cc, MinGW-w64; about 20 s) ...")
    native = build_native(dest_dir, ipmc, params_file, log)
    log(f"build: VoltageDriver.fmu, LaserSensor.fmu, {', '.join(SSP_FILES.values())} ...")
    fmus = [ipmc, native, build_driver(dest_dir), build_sensor(dest_dir)]
    return fmus + build_ssps(dest_dir)
