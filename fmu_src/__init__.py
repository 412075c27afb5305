"""FMU side of ipmc-fmu: the slaves (FMI variables -> `models` calls) and the tooling that builds the FMUs.

Slaves (they travel inside the FMUs' resources/ and import each other as top-level modules):
`guarded_slave.py` (FMI error semantics, self-describing model description), `ipmc_fmu.py`,
`laser_sensor_fmu.py`, `voltage_driver_fmu.py`.  Tooling: `build.py` (orchestration), `packaging.py`
(pythonfmu + the C front), `python_build.py` (the Python FMUs' C: the one front, front/, with python_backend.c), `documentation.py`,
`model_description.py` (reading a finished modelDescription.xml),
`ssp.py` (the open-loop bench SSPs), `native_codegen.py` + `native_build.py` + `native/` (IPMC_native.fmu).
"""
