"""Build every FMU of the project and the bench SSPs: IPMC.fmu, IPMC_native.fmu, VoltageDriver.fmu,
LaserSensor.fmu, OpenLoopBench.ssp (step) and OpenLoopBench_sine.ssp, and, given the controller's sources,
IPMC_MPC.fmu, ipmc_controller/, ClosedLoop_step.ssp and ClosedLoop_sine.ssp (`python build_fmu.py`, `ipmc build`)."""
from __future__ import annotations

import html
import tempfile
import zipfile
from pathlib import Path
from typing import Callable, Dict, List, Optional, Union

from ipmc_fmu.models.params_file import ParameterSet, parameter_set

from . import documentation as doc
from .manifest import beside, manifest_parameters, read_manifest, stale_files, write_manifest
from .python_fmu import package_fmu
from .sources import SLAVES
from .ssp import CLOSED_LOOP_FILES, SSP_FILES, closed_loop_bench, driver_defaults, start_values, write_ssp, write_ssps

Params = Union[ParameterSet, Path, str, None]  # a parameter set, a params.json, or None for Table 1
# the controller's C sources for a parameter set (name -> text), handed in by the composition root: the FMU side
# never imports the controller (docs/architecture.md)
ControllerSources = Callable[[ParameterSet], Dict[str, str]]
PLANT_FILES = ("IPMC.fmu", "IPMC_native.fmu", "IPMC3.fmu")  # IPMC3: the native plant as FMI 3.0
BENCH_FILES = ("VoltageDriver.fmu", "LaserSensor.fmu")
NATIVE_BENCH_FILES = ("VoltageDriver_native.fmu", "LaserSensor_native.fmu")  # the same instruments in C
CONTROLLER_FMU = "IPMC_MPC.fmu"
CONTROLLER_LIBRARY = "ipmc_controller"  # dist/ipmc_controller/: the controller as C sources
ALL_FILES = PLANT_FILES + BENCH_FILES + NATIVE_BENCH_FILES + tuple(SSP_FILES.values())


CONTROLLER_FILES = (CONTROLLER_FMU,) + tuple(CLOSED_LOOP_FILES.values())


def files_to_build(controller: Optional[ControllerSources]) -> List[str]:
    """What a complete build holds: the FMUs and SSPs, and the controller's FMU and SSPs when its sources are given."""
    return list(ALL_FILES) + (list(CONTROLLER_FILES) if controller is not None else [])

PYTHON_DEFAULTS = "specimen A, Table 1 of the thesis, R_p = 351 Ohm"


def default_dist() -> Path:
    """Where the FMUs go by default: ./dist of the working directory."""
    return Path.cwd() / "dist"


def as_parameter_set(params: Params) -> ParameterSet:
    """A ParameterSet from any of the accepted forms."""
    return params if isinstance(params, ParameterSet) else parameter_set(Path(params) if params else None)


def _defaults(params: ParameterSet) -> Dict[str, float]:
    """The values of params that differ from Table 1: the FMU's defaults where they are not the built-in ones."""
    table = as_parameter_set(None).values
    return {k: v for k, v in params.values.items() if v != table[k]}


def _source(params: ParameterSet) -> str:
    values = _defaults(params)
    if not values:
        return PYTHON_DEFAULTS
    return f"values from {Path(params.source).name}: " + ", ".join(f"{k} = {v:.6g}" for k, v in values.items())


def build_ipmc(dest_dir: Path, params: Params = None, start: Optional[Dict[str, float]] = None) -> Path:
    """IPMC.fmu (defaults: specimen A, Table 1, or the values of params; start: other start values)."""
    params = as_parameter_set(params)
    return package_fmu(SLAVES / "ipmc.py", "IPMC", lambda meta: doc.ipmc_documentation(meta, _source(params)),
                       dest_dir, defaults={**_defaults(params), **(start or {})}, profile_in_c=True)


def build_native(dest_dir: Path, ipmc_fmu: Path, params: Params = None, log: Callable = print,
                 start: Optional[Dict[str, float]] = None, platforms: str = "host") -> Path:
    """IPMC_native.fmu: the plant and interface of ipmc_fmu (built with the same start), in C generated from models/."""
    from . import ipmc_native

    params = as_parameter_set(params)
    with zipfile.ZipFile(ipmc_fmu) as z:
        meta = doc.variables_of(z.read("modelDescription.xml"))
    html_doc = doc.ipmc_documentation(meta, _source(params), native=True)
    return ipmc_native.build(ipmc_fmu, dest_dir, html_doc, {**_defaults(params), **(start or {})}, log=log,
                              platforms=platforms)


def build_fmi3(dest_dir: Path, ipmc_fmu: Path, params: Params = None, log: Callable = print,
               platforms: str = "host") -> Path:
    """IPMC3.fmu: IPMC_native's C (the same start values) behind an FMI 3.0 co-simulation front."""
    from . import ipmc3

    params = as_parameter_set(params)
    with zipfile.ZipFile(ipmc_fmu) as z:
        meta = doc.variables_of(z.read("modelDescription.xml"))
    html_doc = doc.ipmc_documentation(meta, _source(params), native=True)
    return ipmc3.build(ipmc_fmu, dest_dir, html_doc, _defaults(params), log=log, platforms=platforms)


def _bench_fmu(script: str, ident: str, title: str, summary: str, model_module: str, dest_dir: Path,
               defaults: Optional[dict] = None) -> Path:
    import importlib

    model_doc = importlib.import_module(model_module).__doc__
    return package_fmu(SLAVES / script, ident, lambda meta: doc.model_documentation(title, html.escape(summary),
                                                                                   model_doc, meta), dest_dir,
                       defaults=defaults)


def build_sensor(dest_dir: Path, defaults: Optional[dict] = None) -> Path:
    """LaserSensor.fmu (OMRON Z4M-W40); defaults: other start values of its parameters."""
    return _bench_fmu("laser_sensor.py", "LaserSensor", "LaserSensor.fmu: OMRON Z4M-W40 laser displacement sensor",
                      "Input: the true deflection y. Output: the reading y_meas, the analog voltage v_out and "
                      "in_range.",
                      "ipmc_fmu.models.laser_sensor", dest_dir, defaults)


def build_driver(dest_dir: Path, defaults: Optional[dict] = None) -> Path:
    """VoltageDriver.fmu (DAQ analog output / function generator); defaults: other start values of its parameters."""
    return _bench_fmu("voltage_driver.py", "VoltageDriver", "VoltageDriver.fmu: DAQ analog output / function generator",
                      "Input: the commanded voltage V_cmd (external mode). Output: the voltage V applied to the strip.",
                      "ipmc_fmu.models.voltage_driver", dest_dir, defaults)


def build_ssp(dest_dir: Path, experiment: str) -> Path:
    """The open-loop bench SSP of one thesis experiment (from IPMC.fmu and LaserSensor.fmu in dest_dir), its
    driver starting in the experiment's waveform."""
    with tempfile.TemporaryDirectory(prefix="ipmc_ssp_") as tmp:
        return write_ssps(dest_dir, {experiment: build_driver(Path(tmp), driver_defaults(experiment))})[0]


def build_ssps(dest_dir: Path) -> List[Path]:
    """The open-loop bench SSPs, one per thesis experiment."""
    return [build_ssp(dest_dir, e) for e in SSP_FILES]


def build_controller(dest_dir: Path, files: Dict[str, str], platforms: str = "host") -> Path:
    """dist/IPMC_MPC.fmu and dist/ipmc_controller/ (the same C sources) from the controller's sources."""
    from . import ipmc_mpc

    lib = Path(dest_dir) / CONTROLLER_LIBRARY
    lib.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (lib / name).write_text(text, encoding="utf-8")
    return ipmc_mpc.build(files, Path(dest_dir), platforms=platforms)


def build_closed_loop_ssp(dest_dir: Path, params: Params, files: Dict[str, str], scenario: str,
                          log: Callable = print, platforms: str = "host") -> Path:
    """ClosedLoop_<scenario>.ssp: the nominal bench, IPMC_MPC.fmu closing the loop.

    Every FMU inside is native (no Python needed to run them): copies built with the bench's start values
    (models.experiments.NOMINAL_BENCH) and, for IPMC_MPC, the scenario's reference generator.
    """
    from . import ipmc_mpc
    from .instruments_native import build_driver_native, build_sensor_native

    params = as_parameter_set(params)
    with tempfile.TemporaryDirectory(prefix="ipmc_closed_loop_") as tmp:
        tmp = Path(tmp)
        bench = closed_loop_bench(scenario)
        plant_start = start_values(bench, "ipmc")
        ipmc = build_ipmc(tmp / "python", params, plant_start)
        fmus = {"ipmc": build_native(tmp, ipmc, params, log, plant_start, platforms),
                "driver": build_driver_native(tmp, start_values(bench, "driver"), log, platforms=platforms),
                "sensor": build_sensor_native(tmp, start_values(bench, "sensor"), log, platforms=platforms),
                "mpc": ipmc_mpc.build(files, tmp / scenario, start_values(bench, "mpc"), log, platforms=platforms)}
        return write_ssp(Path(dest_dir) / CLOSED_LOOP_FILES[scenario], bench, scenario, fmus)


def build_closed_loop_ssps(dest_dir: Path, params: Params, files: Dict[str, str], log: Callable = print,
                           platforms: str = "host") -> List[Path]:
    """ClosedLoop_step.ssp and ClosedLoop_sine.ssp."""
    return [build_closed_loop_ssp(dest_dir, params, files, sc, log, platforms) for sc in CLOSED_LOOP_FILES]


# the files a build of each file reads from the folder it builds into
INPUTS = {"IPMC_native.fmu": ("IPMC.fmu",), "IPMC3.fmu": ("IPMC.fmu",),
          **{ssp: ("IPMC.fmu", "LaserSensor.fmu") for ssp in SSP_FILES.values()}}
# files whose binaries depend on --platforms (the Python FMUs are linux64 only)
NATIVE_FILES = ("IPMC_native.fmu", "IPMC3.fmu", *NATIVE_BENCH_FILES, *CONTROLLER_FILES)


def _builders(dest: Path, params: ParameterSet, log: Callable, platforms: str,
              controller: Optional[ControllerSources]) -> Dict[str, tuple]:
    """file -> (what the log says, the call that builds it and returns the paths written), in build order."""
    from .instruments_native import build_driver_native, build_sensor_native

    sources: Dict[str, Dict[str, str]] = {}

    def controller_files() -> Dict[str, str]:  # generated once per build, for the FMU and the SSPs
        if "files" not in sources:
            sources["files"] = controller(params)
        return sources["files"]

    return {
        "IPMC.fmu": ("IPMC.fmu (pythonfmu)", lambda: [build_ipmc(dest, params)]),
        "IPMC_native.fmu": ("IPMC_native.fmu (casadi C code, cc, MinGW-w64)",
                            lambda: [build_native(dest, dest / "IPMC.fmu", params, log, platforms=platforms)]),
        "IPMC3.fmu": ("IPMC3.fmu (IPMC_native's C behind an FMI 3.0 front)",
                      lambda: [build_fmi3(dest, dest / "IPMC.fmu", params, log, platforms=platforms)]),
        "VoltageDriver.fmu": ("VoltageDriver.fmu", lambda: [build_driver(dest)]),
        "LaserSensor.fmu": ("LaserSensor.fmu", lambda: [build_sensor(dest)]),
        "VoltageDriver_native.fmu": ("VoltageDriver_native.fmu",
                                     lambda: [build_driver_native(dest, log=log, platforms=platforms)]),
        "LaserSensor_native.fmu": ("LaserSensor_native.fmu",
                                   lambda: [build_sensor_native(dest, log=log, platforms=platforms)]),
        **{ssp: (ssp, lambda e=e: [build_ssp(dest, e)]) for e, ssp in SSP_FILES.items()},
        CONTROLLER_FMU: (f"{CONTROLLER_FMU} and {CONTROLLER_LIBRARY}/ (the controller as C)",
                         lambda: [build_controller(dest, controller_files(), platforms)]),
        **{ssp: (f"{ssp} (copies of the native FMUs with the bench's start values)",
                 lambda sc=sc: [build_closed_loop_ssp(dest, params, controller_files(), sc, log, platforms)])
           for sc, ssp in CLOSED_LOOP_FILES.items()},
    }


def build_all(dest_dir: Optional[Path] = None, params: Params = None, log: Callable = print,
              only: Optional[List[str]] = None, controller: Optional[ControllerSources] = None,
              platforms: str = "host") -> List[Path]:
    """Every FMU of the project and the bench SSPs into dest_dir (default ./dist), with its manifest; their paths.

    only: the files to build (what `stale` found missing or stale); the others are left as they are, and a file
    another one is built from (IPMC.fmu for IPMC_native, the bench FMUs for the SSPs) is built too only where it is
    itself stale.  Builds are reproducible, so a file built again from the same source is the same bytes.
    controller: the controller's C sources for a parameter set; given, IPMC_MPC.fmu, ipmc_controller/ and the
    closed-loop SSPs too.  platforms: the native FMUs' binaries, "host" (this machine, and win64 with MinGW-w64) or
    "all" (build/platforms.py: Linux x86-64 and aarch64 for glibc >= 2.17, Windows, macOS universal).
    """
    from .platforms import require

    require(platforms)  # before anything is built
    dest_dir = Path(dest_dir) if dest_dir is not None else default_dist()
    params = as_parameter_set(params)
    todo = set(files_to_build(controller) if only is None else only)
    inputs = {i for name in todo for i in INPUTS.get(name, ())} - todo
    stale_inputs = stale(dest_dir, params, sorted(inputs), platforms)
    todo |= set(inputs if stale_inputs is None else stale_inputs)
    built: List[Path] = []
    for name, (label, make) in _builders(dest_dir, params, log, platforms, controller).items():
        if name in todo and (controller is not None or name not in CONTROLLER_FILES):
            log(f"build: {label} into {dest_dir} ...")
            built += make()
    write_manifest(dest_dir, params, built, platforms)
    return built


def stale(folder: Path, params: Params, names: List[str], platforms: str = "host") -> Optional[List[str]]:
    """Which of names must be built in folder for params and platforms (None: the folder holds another set)."""
    return stale_files(folder, as_parameter_set(params), names, platforms, NATIVE_FILES)


def replaced_parameters(dist: Path, params: Params = None) -> Optional[str]:
    """The parameter set whose FMUs `build_all(dist, params)` would replace, if it is another; else None."""
    old = read_manifest(Path(dist))
    if old is None or old.get("parameters", {}).get("sha256") == as_parameter_set(params).sha256:
        return None
    return manifest_parameters(Path(dist))


def ensure_built(dist: Path, params: Params = None, log: Callable = print,
                 controller: Optional[ControllerSources] = None, needs: Optional[List[str]] = None) -> Path:
    """The folder holding FMUs built from this source for params: dist, or beside it if dist holds another set.

    needs: the files the caller uses (default: a complete build); builds only those of them that are missing or
    stale there (and what they are built from); never replaces FMUs built for other parameters.
    """
    params = as_parameter_set(params)
    folder = Path(dist)
    names = list(needs) if needs is not None else files_to_build(controller)
    todo = stale(folder, params, names)
    if todo is None:
        other = manifest_parameters(folder)
        folder = beside(folder, params)
        todo = stale(folder, params, names)
        if todo is None:
            raise ValueError(f"{folder} holds FMUs of {manifest_parameters(folder)}, not of {params.label()}; "
                             f"remove it or use another --dist")
        if todo:
            log(f"ipmc: {dist} holds the FMUs of {other}; building those of {params.label()} beside them in "
                f"{folder}")
    if CONTROLLER_FMU in names and CONTROLLER_FMU not in todo and not (folder / CONTROLLER_LIBRARY).is_dir():
        todo.append(CONTROLLER_FMU)  # the library folder goes with the FMU
    if todo:
        log(f"building {', '.join(todo)} into {folder}")
        build_all(folder, params, log, only=todo, controller=controller)
    return folder
