"""The floor of pythonfmu: a slave that does nothing (one input, two outputs)."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.variables import Real


class Empty(Fmi2Slave):
    """Does nothing per step; measures the cost of pythonfmu and the host alone."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.V = 0.0
        self.i = 0.0
        self.y_tip = 0.0
        self.register_variable(Real("V", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        self.register_variable(Real("i", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))
        self.register_variable(Real("y_tip", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))

    def do_step(self, current_time, step_size):
        return True
