"""What builds, packages, documents and records the FMUs and SSPs; one entry point, `build_all` (dist.py).

dist.py            every FMU and SSP of dist/, what is stale there (`build_all`, `ensure_built`)
python_fmu.py      a slave of fmu_src/slaves/ as a Python FMU (pythonfmu's packing, this project's C front)
python_binary.py   the Python FMUs' binary: the one front with the Python back end (fmu_src/c/python/)
ipmc_native.py     IPMC_native.fmu: the plant in C generated from models/ (plant_codegen.py)
ipmc3.py           IPMC3.fmu: IPMC_native's C behind the FMI 3.0 front
array_fmu.py       a native FMU on the value-array back end; ipmc_mpc.py (IPMC_MPC.fmu) and
                   instruments_native.py (VoltageDriver_native.fmu, LaserSensor_native.fmu) are two
ssp.py             the open-loop and closed-loop SSPs
front_tables.py    every C table of the fronts and back ends; function_prefix.py: FMI2/FMI3_FUNCTION_PREFIX
platforms.py       the binaries for each platform; archive.py: reproducible archives and GUIDs
documentation.py, model_description.py, manifest.py (dist/manifest.json), sources.py (where the C and slaves are)
"""
from .dist import (
                   ALL_FILES,
                   build_all,
                   build_driver,
                   build_fmi3,
                   build_ipmc,
                   build_native,
                   build_sensor,
                   default_dist,
                   ensure_built,
                   replaced_parameters,
)

__all__ = ["ALL_FILES", "build_all", "build_driver", "build_fmi3", "build_ipmc", "build_native", "build_sensor",
           "default_dist", "ensure_built", "replaced_parameters"]
