"""The model variants side by side (docs/models.md): fit errors, FMU step cost, tracking inside the MPC.

usage: python benchmarks/bench_variants.py [--duration S]
Errors are RMS relative to the peak of the physics model's tip deflection (specimen A).
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from ipmc_fmu import build_fmu
from ipmc_fmu.controller.cosim.fmu_instance import FMUInstance
from ipmc_fmu.controller.experiments.closed_loop import run
from ipmc_fmu.models import IPMCParams
from ipmc_fmu.models.trajectory import simulate_record
from ipmc_fmu.models.variants import VARIANT_IDS, VARIANTS, chapter4_tip, load_fitted


def step_cost(fmu: Path, variant: int, steps: int = 5000, repeats: int = 3) -> float:
    """Median seconds per doStep of IPMC.fmu with this variant (fmpy)."""
    s = FMUInstance(fmu, f"cost{variant}")
    s.initialize(start_values={"variant": variant, "V": 0.1714})
    do, t, out = s.fmu.doStep, 0.0, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            do(t, 1e-3)
            t += 1e-3
        out.append((time.perf_counter() - t0) / steps)
    s.close()
    return statistics.median(out)


def plot_chapter4(path: Path) -> Path:
    """The chapter-4 law beside the physics model on the 171.4 mV step, with their difference."""
    from ipmc_fmu.controller.reporting.plots import _figure, _save

    p, dt, n = IPMCParams(), 1e-2, 4000
    t = np.arange(1, n + 1) * dt
    phys = simulate_record(np.full(n, 0.1714), dt, p)["y_tip"]
    ch4 = chapter4_tip(t)
    plt, fig, (ax, ax_e) = _figure(2)
    ax.plot(t, phys * 1e3, label="physics model (chapter 3)")
    ax.plot(t[t > 0.16], ch4[t > 0.16] * 1e3, "--", label="chapter 4 power law (4.8)")
    ax.set_ylabel("tip [mm]")
    ax.set_title("171.4 mV step from rest")
    ax.legend(loc="best")
    ax_e.plot(t[t > 0.16], (ch4 - phys)[t > 0.16] * 1e3)
    ax_e.set_ylabel("chapter 4 - physics [mm]")
    ax_e.set_xlabel("time [s]")
    return _save(plt, fig, path)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=10.0, help="MPC sine run per prediction model (s)")
    ap.add_argument("--plot", type=Path, help="also write the chapter-4 step comparison PNG here")
    args = ap.parse_args()
    if args.plot:
        print(f"wrote {plot_chapter4(args.plot)}")
    p = IPMCParams()
    dt, n = 1e-2, 4000
    step = simulate_record(np.full(n, 0.1714), dt, p)
    sine_V = 0.15 * np.sin(2 * np.pi * 0.6 * np.arange(n) * dt)
    sine = simulate_record(sine_V, dt, p)
    fitted = load_fitted("A")
    t = np.arange(1, n + 1) * dt
    with tempfile.TemporaryDirectory() as tmp:
        dist = Path(tmp)
        build_fmu.build_all(dist)
        print("| variant | parameters | fit (3 steps) | 171.4 mV step | 150 mV sine | FMU step [us] "
              "| MPC sine RMS [um] |")
        print("|---|---|---|---|---|---|---|")
        for name, vid in VARIANT_IDS.items():
            cost = step_cost(dist / "IPMC.fmu", vid) * 1e6
            if name == "physics":
                fit, e_step, e_sine, npar = "-", 0.0, 0.0, 19
            elif name == "chapter4":
                m = t > 0.16
                e_step = np.sqrt(np.mean((chapter4_tip(t[m]) - step["y_tip"][m]) ** 2)) / step["y_tip"].max()
                fit, e_sine, npar = "-", float("nan"), 3
            else:
                v, par = VARIANTS[name], fitted[name]["params"]
                fit = f"{100 * fitted[name]['fit_error']:.2f} %"
                y_step = v.response(np.full(n, 0.1714), step["i"], dt, par, p.L)
                e_step = np.sqrt(np.mean((y_step - step["y_tip"]) ** 2))
                e_step /= step["y_tip"].max()
                e_sine = np.sqrt(np.mean((v.response(sine_V, sine["i"], dt, par, p.L) - sine["y_tip"]) ** 2))
                e_sine /= np.abs(sine["y_tip"]).max()
                npar = len(par)
            if name == "chapter4":
                mpc = "not controllable"
            else:
                s = run(dist, scenario="sine", controller="mpc", duration=args.duration, prediction_model=name).summary
                mpc = f"{s['rms_error_m'] * 1e6:.1f}"
            sine_txt = "n/a" if np.isnan(e_sine) else f"{100 * e_sine:.1f} %"
            print(f"| {name} | {npar} | {fit} | {100 * e_step:.2f} % | {sine_txt} | {cost:.1f} | {mpc} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
