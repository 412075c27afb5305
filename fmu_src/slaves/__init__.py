"""The slaves: what travels inside a Python FMU's resources/ (FMI variables -> `models` calls).

`guarded_slave.py` (FMI error semantics, the self-describing model description) and one slave per FMU:
`ipmc.py` (IPMC.fmu), `laser_sensor.py` (LaserSensor.fmu), `voltage_driver.py` (VoltageDriver.fmu).  They import
`models` and each other only, never `fmu_src.build` (tests/test_architecture.py).  An FMU carries them without
this file, as `ipmc_fmu_<tag>/fmu_src/slaves/`: the build renames what an FMU carries (fmu_src/build/isolation.py).
"""
