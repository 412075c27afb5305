# %% [markdown]
# # Your own strip, end to end: lab records -> `ipmc identify` -> an FMU and a controller for that strip
# A "lab" strip whose parameters differ from Table 1 by 20-40 % is recorded on the realistic bench (the driver's
# 16-bit DAC, the laser sensor's 2 ms lag, 10 um resolution and 5 um noise, the current through the 10 Ohm shunt
# with 0.5 % noise), identified, built as FMUs and controlled by the MPC with `--params`: plant FMU, prediction
# model and EKF all from the identified parameters.  Run: `python examples/own_strip.py`; it writes into a folder
# of its own outside the checkout, ~/ipmc-fmu-examples/own_strip (or $IPMC_EXAMPLES_DIR/own_strip).

# %%
import json
import os
from pathlib import Path

import numpy as np

from ipmc_fmu.controller.cli.main import main as ipmc
from ipmc_fmu.controller.cosim.master import Master
from ipmc_fmu.controller.experiments.closed_loop import R_SHUNT, bench_system
from ipmc_fmu.controller.identification.fit import step_sequence
from ipmc_fmu.controller.reporting.results import write_csv
from ipmc_fmu.fmu_src.build import ensure_built
from ipmc_fmu.models import IPMCParams

WORK = Path(os.environ.get("IPMC_EXAMPLES_DIR") or Path.home() / "ipmc-fmu-examples")
OUT = WORK / "own_strip"
OUT.mkdir(parents=True, exist_ok=True)
TABLE_1_DIST = ensure_built(WORK / "dist")  # the bench of Table 1, on which the lab strip is recorded
T1 = IPMCParams()
LAB_STRIP = {"R_p": 1.3 * T1.R_p, "r_0": 1.25 * T1.r_0, "r_1": 1.4 * T1.r_1, "beta_r": 0.7 * T1.beta_r,
             "C_0": 0.75 * T1.C_0, "c_1": 1.3 * T1.c_1, "beta_c": 0.65 * T1.beta_c, "k_y": 1.3 * T1.k_y,
             "E": 1.35 * T1.E, "zeta": 0.07}


class Waveform:
    """The lab's voltage programme: steps held 0.05-0.5 s within +-1 V, one per communication step."""

    def __init__(self, seed: int, duration: float, dt: float = 1e-3) -> None:
        self.V, self.dt = step_sequence(seed, duration, dt), dt

    def __call__(self, t: float, meas: dict) -> float:
        return float(self.V[min(int(round(t / self.dt)), len(self.V) - 1)])


def lab_record(seed: int, duration: float, path: Path) -> Path:
    """One experiment on the realistic bench; the CSV holds what a lab measures (docs/model.md, "Identification")."""
    rng = np.random.default_rng(seed)
    master = Master(bench_system(realistic=True, seed=seed), fmu_dir=TABLE_1_DIST,
                    start_overrides={"ipmc": LAB_STRIP})
    res = master.run(duration, Waveform(seed, duration), 1e-3)
    c = res.columns
    i_meas = c["i"] + rng.normal(0.0, 0.005 * np.sqrt(np.mean(c["i"] ** 2)), len(c["i"]))  # shunt voltage / 10 Ohm
    # row k: V across the strip held over [t_k, t_k+1] (driver output less the shunt's drop), i and y at t_k
    return write_csv(path, {"time": np.arange(len(c["time"])) * 1e-3, "V": c["V"] - R_SHUNT * i_meas,
                            "i": np.r_[0.0, i_meas[:-1]], "y_tip": np.r_[0.0, c["y_meas"][:-1]]})


# %% [markdown]
# ## 1. Two 40 s lab records, 2. identify, 3. build the strip's FMUs, 4. control it

# %%
records = [lab_record(1, 40.0, OUT / "lab1.csv"), lab_record(2, 40.0, OUT / "lab2.csv")]
assert ipmc(["identify", *map(str, records), "--out", str(OUT / "params.json"), "--plot", str(OUT / "fit.png")]) == 0
fitted = {k: v["value"] for k, v in json.loads((OUT / "params.json").read_text())["parameters"].items()}
for name, value in fitted.items():
    print(f"{name:7s} identified {value:11.5g}   lab strip {LAB_STRIP[name]:11.5g}   "
          f"({100 * (value / LAB_STRIP[name] - 1):+.2f} %)")

dist = OUT / "dist"
assert ipmc(["--dist", str(dist), "build", "--params", str(OUT / "params.json")]) == 0
runs = {"your strip (--params)": ["--params", str(OUT / "params.json")],
        # the same controller on the true lab strip: the identification's remaining error as a plant mismatch
        "the lab strip itself": ["--params", str(OUT / "params.json"), "--mismatch",
                                 *[f"{k}={LAB_STRIP[k] / v!r}" for k, v in fitted.items()]]}
for label, extra in runs.items():
    out = OUT / ("control" if "params" in label else "control_true_strip")
    assert ipmc(["--dist", str(dist), "control", "--scenario", "sine", *extra, "--no-progress", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    print(f"{label}: sine RMS {s['rms_error_m'] * 1e6:.2f} um, parameters {s['parameters']['sha256'][:12]} "
          f"from {s['parameters']['source']}, plant {s['fmus']['ipmc']['file']} {s['fmus']['ipmc']['sha256'][:12]}")

# %% [markdown]
# ## The nominal bench (Table 1 strip, Table 1 controller) for comparison

# %%
assert ipmc(["--dist", str(TABLE_1_DIST), "control", "--scenario", "sine", "--no-progress", "--out",
             str(OUT / "control_nominal")]) == 0
nominal = json.loads((OUT / "control_nominal" / "summary.json").read_text())["rms_error_m"]
mine = json.loads((OUT / "control" / "summary.json").read_text())["rms_error_m"]
print(f"nominal bench RMS {nominal * 1e6:.2f} um; your strip {mine * 1e6:.2f} um ({mine / nominal:.2f}x)")
