"""FMI 2.0 co-simulation slave of the laser displacement sensor: maps FMI variables to models.laser_sensor."""
# no "from __future__" import: `build_fmu.py --params` has pythonfmu prepend code to this file
# classes only through their modules: the loader takes the deepest Fmi2Slave subclass among this module's names
from pythonfmu import default_experiment, enums, variables

from ipmc_fmu.fmu_src.slaves import guarded_slave
from ipmc_fmu.models import laser_sensor
from ipmc_fmu.models.laser_sensor import SENSOR_INTEGERS, SENSOR_PARAMETERS

VARIABLES = laser_sensor.SENSOR_IO


class LaserSensor(guarded_slave.GuardedSlave):
    """OMRON Z4M-W40 laser displacement sensor (thesis 5.2)."""

    author = "ipmc-fmu"
    description = "Laser displacement sensor OMRON Z4M-W40: response time, resolution, range, noise"
    version = "0.1.0"
    default_experiment = default_experiment.DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-4)
    PARAM_CLASS = laser_sensor.SensorParams
    PARAM_SPECS = SENSOR_PARAMETERS
    INTEGER_PARAMS = SENSOR_INTEGERS
    VARIABLES = VARIABLES
    INPUTS_HELD = True  # the input setters only store the value

    def __init__(self, defaults: dict = None, **kwargs):
        super().__init__(defaults=defaults, **kwargs)
        self.y = 0.0
        self._model = laser_sensor.LaserSensor(laser_sensor.SensorParams())
        self._reading = self._model.reading()
        cont, causality = enums.Fmi2Variability.continuous, enums.Fmi2Causality
        self._real("y", causality.input, cont)
        self._real("y_meas", causality.output, cont, getter=lambda: self._reading[0])
        self._real("v_out", causality.output, cont, getter=lambda: self._reading[1])
        self.register_variable(variables.Boolean("in_range", causality=causality.output,
                                                 variability=enums.Fmi2Variability.discrete,
                                                 description="false while the deflection is outside the "
                                                             "measuring range",
                                                 getter=lambda: self._reading[2]))
        self.register_parameters()

    def _initialise(self, p: laser_sensor.SensorParams) -> None:
        self._model = laser_sensor.LaserSensor(p)
        self._reading = self._model.reading()

    def _advance(self, t: float, dt: float) -> None:
        self._reading = self._model.step(float(self.y), dt)

    def _mark(self) -> tuple:
        # every step's rollback point: the model's checkpoint, not its JSON state (the generator's dict costs 0.7 us)
        return self._model.checkpoint(), self._reading

    def _rewind(self, mark: tuple) -> None:
        checkpoint, self._reading = mark
        self._model.rewind(checkpoint)

    def _snapshot(self) -> dict:
        return {"model": self._model.get_state(), "y": self.y}

    def _restore(self, s: dict) -> None:
        self._model.set_state(s["model"])
        self.y = float(s["y"])
        self._reading = self._model.reading()
