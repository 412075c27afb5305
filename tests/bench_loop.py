"""The bench's loop written out at 1 ms for a controller object (PlantStepper, the FMUs' scheme), as a Jacobi master
runs it: shared by the tests of the C controller and of the command's staircase."""
from __future__ import annotations

import numpy as np

from ipmc_fmu.models.stepper import PlantStepper


def plant_loop(ctl, p, samples: int, d_y: int = 1, d_u: int = 2, fault=None) -> tuple:
    """(commands, tracking RMS after 1 s): the reading d_y ms old, the current fresh, the command reaching the
    plant d_u ms after the sample (held, or the controller's staircase `levels()` when its command_steps > 1);
    fault(t, readings) may change what the controller reads."""
    st = PlantStepper(p)
    y_hist, V, pending, us, err = [0.0] * (d_y + 1), 0.0, {}, [], []
    out = st.outputs(0.0)
    steps = getattr(ctl, "command_steps", 1)
    for k in range(samples * 10):
        t = k * 1e-3
        if k % 10 == 0:
            readings = {"y_meas": y_hist[-1 - d_y], "v_shunt": out.i * p.R_series}
            u = ctl(t, fault(t, readings) if fault else readings)
            us.append(u)
            if steps == 1:
                pending[k + d_u] = u
            else:
                levels, per = ctl.levels(), 10 // steps  # each level over `per` of the sample's 10 steps
                for j in range(10):
                    pending[k + d_u + j] = levels[j // per]
        V = pending.pop(k, V)
        out = st.advance(V, 1e-3)
        y_hist.append(out.y_tip)
        err.append(out.y_tip - ctl.reference(t + 1e-3))
    return np.array(us), float(np.sqrt(np.mean(np.square(err[1000:]))))
