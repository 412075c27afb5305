# %% [markdown]
# # ipmc-fmu quickstart
# Build the FMUs, simulate IPMC.fmu with fmpy (the thesis's 171.4 mV step and its 150 mV / 0.6 Hz sine),
# identify the parameters from a synthetic record, and close the loop with the MPC from Python.
# The same steps run without Jupyter: `python examples/quickstart.py` (it writes PNGs instead).
# Everything goes to a folder of its own outside the checkout: ~/ipmc-fmu-examples (or $IPMC_EXAMPLES_DIR).

# %%
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from fmpy import simulate_fmu

from ipmc_fmu.fmu_src.build import ensure_built

WORK = Path(os.environ.get("IPMC_EXAMPLES_DIR") or Path.home() / "ipmc-fmu-examples")
OUT = WORK / "quickstart"
OUT.mkdir(parents=True, exist_ok=True)
DIST = ensure_built(WORK / "dist")  # IPMC.fmu, IPMC_native.fmu, VoltageDriver.fmu, LaserSensor.fmu, the bench SSPs
IPMC = str(DIST / "IPMC.fmu")

# %% [markdown]
# ## The thesis's step: 171.4 mV from rest settles at 4.5 mm (section 5.5)

# %%
step = simulate_fmu(IPMC, stop_time=20.0, output_interval=1e-2, start_values={"V": 0.1714})
fig, ax = plt.subplots(2, 1, sharex=True, figsize=(7, 4))
ax[0].plot(step["time"], step["i"] * 1e3)
ax[0].set_ylabel("i (mA)")
ax[1].plot(step["time"], step["y_tip"] * 1e3)
ax[1].set_ylabel("y_tip (mm)")
ax[1].set_xlabel("t (s)")
print(f"tip after 20 s: {step['y_tip'][-1] * 1e3:.3f} mm")

# %% [markdown]
# ## The thesis's sine: 150 mV at 0.6 Hz, as an input signal

# %%
t = np.arange(0.0, 10.0, 1e-3)
signal = np.array(list(zip(t, 0.150 * np.sin(2 * np.pi * 0.6 * t), strict=True)), dtype=[("time", float), ("V", float)])
sine = simulate_fmu(IPMC, stop_time=10.0, output_interval=1e-2, input=signal)
fig, ax = plt.subplots(figsize=(7, 2.5))
ax.plot(sine["time"], sine["y_tip"] * 1e3)
ax.set_xlabel("t (s)")
ax.set_ylabel("y_tip (mm)")

# %% [markdown]
# ## Identify the parameters from a record
# A synthetic lab record: voltage steps every 0.05-0.5 s (they excite the bending mode), the current and the
# deflection from IPMC.fmu with a strip whose r_0 and C_0 differ from Table 1, plus 1 % noise.

# %%
from ipmc_fmu.controller import fit
from ipmc_fmu.controller.identification import Record, step_sequence
from ipmc_fmu.models import IPMCParams

dt, T = 1e-3, 20.0
V = step_sequence(seed=1, duration=T, dt=dt, amplitude=0.3)
truth = {"r_0": 110.0, "C_0": 0.05}
inputs = np.array(list(zip(np.arange(len(V)) * dt, V, strict=True)), dtype=[("time", float), ("V", float)])
lab = simulate_fmu(IPMC, stop_time=T, step_size=dt, output_interval=dt, input=inputs, start_values=truth)
rng = np.random.default_rng(0)
i_meas = lab["i"][1:] + 0.01 * np.max(np.abs(lab["i"])) * rng.normal(size=len(lab["i"]) - 1)
y_meas = lab["y_tip"][1:] + 0.01 * np.max(np.abs(lab["y_tip"])) * rng.normal(size=len(lab["y_tip"]) - 1)
n = len(i_meas)
record = Record(OUT / "synthetic.csv", lab["time"][1:], V[:n], i_meas, y_meas, dt)
result = fit([record], guess=IPMCParams())
for name in ("r_0", "C_0"):
    e = result.estimates[name]
    print(f"{name}: {e.value:.4g} (95 % [{e.ci95[0]:.4g}, {e.ci95[1]:.4g}]), true {truth[name]}")

# %% [markdown]
# ## Close the loop: the MPC tracks the 3 mm / 0.6 Hz sine through the three FMUs

# %%
from ipmc_fmu.controller import RunSettings, run

loop = run(DIST, RunSettings(scenario="sine", controller="mpc", duration=5.0))
cols = loop.columns
fig, ax = plt.subplots(2, 1, sharex=True, figsize=(7, 4))
ax[0].plot(cols["time"], cols["y_ref"] * 1e3, label="reference")
ax[0].plot(cols["time"], cols["y_tip"] * 1e3, label="tip")
ax[0].set_ylabel("mm")
ax[0].legend()
ax[1].plot(cols["time"], cols["V"])
ax[1].set_ylabel("V (V)")
ax[1].set_xlabel("t (s)")
print(f"RMS tracking error {loop.summary['rms_error_m'] * 1e6:.2f} um, "
      f"x{loop.summary['realtime_factor']:.1f} real time")

# %% [markdown]
# ## Your strip: the identified parameters drive the FMU, the MPC and the EKF
# `ipmc identify` writes this params.json; `ipmc control --params params.json` does what this cell does: the FMUs
# are built for the strip (beside those of Table 1) and the controller uses the same parameters.

# %%
from ipmc_fmu.controller.reporting.results import write_json
from ipmc_fmu.models.params_file import parameter_set

write_json(OUT / "params.json", result.to_json([record.path]))
strip = parameter_set(OUT / "params.json")
bench = ["IPMC.fmu", "VoltageDriver.fmu", "LaserSensor.fmu"]  # what the run loads: built for the strip
mine = run(ensure_built(DIST, strip, needs=bench), RunSettings(scenario="sine", controller="mpc", duration=5.0,
                                                                params=strip))
print(f"your strip: RMS tracking error {mine.summary['rms_error_m'] * 1e6:.2f} um with parameters "
      f"{mine.summary['parameters']['sha256'][:12]} on {mine.summary['fmus']['ipmc']['file']} "
      f"{mine.summary['fmus']['ipmc']['sha256'][:12]}")
s = mine.summary  # what this strip can follow: the command's saturation and the largest sine at 0.6 Hz
print(f"  command at +-V_max in {100 * s['saturated_fraction']:.0f} % of the samples (reachable below "
      f"{100 * s['saturation_limit']:.0f} %); at 0.6 Hz it follows a sine of at most "
      f"{s['follow_amplitude_m'] * 1e3:.3g} mm; reachable: {s['reachable']}")

# %%
if __name__ == "__main__" and "ipykernel" not in __import__("sys").modules:
    for k in plt.get_fignums():
        plt.figure(k).savefig(OUT / f"quickstart_{k}.png", dpi=90)
    print(f"wrote {OUT}/" + ", ".join(f"quickstart_{k}.png" for k in plt.get_fignums()))
