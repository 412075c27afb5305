"""A strip as a lab records it: driven through IPMC.fmu from rest, read with white sensor noise (seeded)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ipmc_fmu.controller.cosim.fmu_instance import FMUInstance

# a strip the project does not start from: every fitted parameter off Table 1
STRIP = dict(R_p=500.0, r_0=120.0, r_1=0.25, beta_r=0.5, C_0=0.02, c_1=0.3, beta_c=1.2, k_y=1.5, zeta=0.05,
             E=400e6)


def drive(fmu: Path, start: dict, V: np.ndarray, dt: float, name: str) -> np.ndarray:
    """(i, y_tip) per row: row 0 at rest, row k + 1 after V[k] held for dt (the CSV convention of a lab record)."""
    s = FMUInstance(fmu, name)
    s.initialize(start_values={**start, "V": V[0]})
    vin, vout = s.vr(["V"]), s.vr(["i", "y_tip"])
    out = np.zeros((len(V), 2))
    out[0] = s.get_real_vr(vout)
    for j in range(len(V) - 1):
        s.set_real_vr(vin, [V[j]])
        s.step(dt)
        out[j + 1] = s.get_real_vr(vout)
    s.close()
    return out


def lab_columns(fmu: Path, V: np.ndarray, dt: float, seed: int, noise_i: float = 1e-5,
                noise_y: float = 5e-6) -> dict:
    """STRIP driven by V, as the columns of a lab record: i and y_tip with white noise of noise_i A, noise_y m."""
    out = drive(fmu, STRIP, V, dt, f"lab{seed}")
    rng = np.random.default_rng(seed)
    return {"time": np.arange(len(V)) * dt, "V": V, "i": out[:, 0] + rng.normal(0, noise_i, len(V)),
            "y_tip": out[:, 1] + rng.normal(0, noise_y, len(V))}
