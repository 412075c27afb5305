"""FMI 2.0 co-simulation slave of the voltage driver (DAQ analog output / function generator)."""
# no "from __future__" import: `build_fmu.py --params` has pythonfmu prepend code to this file
# classes only through their modules: the loader takes the deepest Fmi2Slave subclass among this module's names
from pythonfmu import default_experiment, enums

from ipmc_fmu.fmu_src.slaves import guarded_slave
from ipmc_fmu.models import voltage_driver
from ipmc_fmu.models.voltage_driver import DRIVER_INTEGERS, DRIVER_PARAMETERS

VARIABLES = voltage_driver.DRIVER_IO


class VoltageDriver(guarded_slave.GuardedSlave):
    """NI PCI-6014 analog output with built-in step / sine / square waveforms (thesis 5.4-5.5)."""

    author = "ipmc-fmu"
    description = "Voltage driver: DAC update rate, resolution, saturation, slew rate; step/sine/square waveforms"
    version = "0.1.0"
    default_experiment = default_experiment.DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)
    PARAM_CLASS = voltage_driver.DriverParams
    PARAM_SPECS = DRIVER_PARAMETERS
    INTEGER_PARAMS = DRIVER_INTEGERS
    VARIABLES = VARIABLES
    INPUTS_HELD = True  # the input setters only store the value

    def __init__(self, defaults: dict = None, **kwargs):
        super().__init__(defaults=defaults, **kwargs)
        self.V_cmd = 0.0
        self._model = voltage_driver.VoltageDriver(voltage_driver.DriverParams())
        cont, causality = enums.Fmi2Variability.continuous, enums.Fmi2Causality
        self._real("V_cmd", causality.input, cont)
        self._real("V", causality.output, cont, getter=lambda: self._model.V)
        self.register_parameters()

    def _initialise(self, p: voltage_driver.DriverParams) -> None:
        self._model = voltage_driver.VoltageDriver(p)

    def _advance(self, t: float, dt: float) -> None:
        self._model.step(float(self.V_cmd), dt)  # undone by do_step's rollback if it fails

    def _snapshot(self) -> dict:
        return {"model": self._model.get_state(), "V_cmd": self.V_cmd}

    def _restore(self, s: dict) -> None:
        self._model.set_state(s["model"])
        self.V_cmd = float(s["V_cmd"])
