"""The open-loop bench of thesis chapter 5: run its SSPs (written by fmu_src/build/ssp.py) with fmpy.

`run_bench` runs a thesis experiment with fmpy's SSP simulator and writes results.csv and a plot.
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict

import numpy as np

from ipmc_fmu.controller.reporting.results import write_csv
from ipmc_fmu.models.experiments import EXPERIMENTS, STEP_SIZE


def simulate(ssp: Path, experiment: str, stop_time: float = None,
             step_size: float = STEP_SIZE) -> Dict[str, np.ndarray]:
    """Run a thesis experiment's SSP (its driver starts in the waveform) with fmpy.ssp.simulate_ssp, as shipped."""
    from fmpy.ssp.simulation import simulate_ssp

    if experiment not in EXPERIMENTS:
        raise ValueError(f"experiment {experiment!r} is unknown; choose one of {', '.join(EXPERIMENTS)}")
    stop = EXPERIMENTS[experiment]["stop_time"] if stop_time is None else stop_time
    res = simulate_ssp(str(ssp), stop_time=stop, step_size=step_size)
    return {n: np.asarray(res[n], dtype=float) for n in res.dtype.names}


def ssp_contents(ssp: Path) -> Dict[str, dict]:
    """The SSP's SHA-256 and, per FMU inside it, its SHA-256 and GUID: what ran."""
    import zipfile

    from ipmc_fmu.controller.reporting.provenance import fmu_record

    out = {Path(ssp).name: fmu_record(Path(ssp).read_bytes())}
    with zipfile.ZipFile(ssp) as z:
        for name in sorted(n for n in z.namelist() if n.endswith(".fmu")):
            out[name] = fmu_record(z.read(name))
    return out


def run_bench(ssp: Path, experiment: str, out_dir: Path, stop_time: float = None,
              parameters: dict = None) -> Dict[str, Path]:
    """Simulate a thesis experiment; write results.csv, summary.json and bench.png (thesis Figs. 25/27 layout)."""
    from ipmc_fmu.controller.reporting.plots import plot_bench
    from ipmc_fmu.controller.reporting.results import write_json

    res = simulate(ssp, experiment, stop_time)
    # simulate_ssp stores the values at the start of each step; shift to the end-of-step times
    cols = {"time": res["time"] + STEP_SIZE, "V": res["driver.V"], "i": res["ipmc.i"], "y_tip": res["ipmc.y_tip"],
            "y_meas": res["sensor.y_meas"], "v_out": res["sensor.v_out"], "in_range": res["sensor.in_range"]}
    out_dir = Path(out_dir)
    csv = write_csv(out_dir / "results.csv", cols)
    summary = write_json(out_dir / "summary.json", {
        "experiment": experiment, "stop_time_s": float(cols["time"][-1]) if len(cols["time"]) else 0.0,
        "y_tip_final_m": float(cols["y_tip"][-1]) if len(cols["time"]) else None,
        "y_tip_peak_to_peak_m": float(np.ptp(cols["y_tip"])) if len(cols["time"]) else None,
        "parameters": parameters, "fmus": ssp_contents(ssp)})
    png = plot_bench(cols, out_dir / "bench.png", title=f"Open-loop bench: {experiment} (thesis section 5.5)")
    return {"csv": csv, "summary": summary, "png": png}
