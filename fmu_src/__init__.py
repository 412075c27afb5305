"""The FMU side of ipmc-fmu, in three wings (docs/architecture.md):

slaves/  the Python an FMU carries in its resources/: the slaves of IPMC.fmu, LaserSensor.fmu, VoltageDriver.fmu
c/       the C a host loads: front/ (the FMI 2.0 and 3.0 fronts), python/ (the Python back end), native/ (every
         native back end)
build/   what builds, packages, documents and records the FMUs and SSPs (`build.build_all`)

Nothing in slaves/ or c/ uses build/; build/ reads both.
"""
