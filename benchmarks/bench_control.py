"""Closed-loop figures of the MPC (and the baselines) through the three FMUs.

usage: python benchmarks/bench_control.py [--quick]
Prints, per scenario: RMS / max tracking error, settling and overshoot (step),
V_peak, MPC solve time (median, p95, p99, max), solver failures and the
real-time factor of the whole co-simulation (1 ms communication step).
"""
from __future__ import annotations

import argparse
import os
import platform
import tempfile
from pathlib import Path

import numpy as np

from ipmc_fmu import build_fmu
from ipmc_fmu.controller.experiments.closed_loop import R_SHUNT, parse_mismatch, run
from ipmc_fmu.models import IPMCParams

ROOT = Path(__file__).resolve().parent.parent


def realtime_median(dist: Path, T: float, plant: str, compile_flag: str, repeats: int = 3) -> float:
    """Median real-time factor of the nominal sine under MPC with IPMC_COMPILE set to compile_flag."""
    from ipmc_fmu.controller.cosim import fast_loop

    saved = os.environ.get("IPMC_COMPILE")
    os.environ["IPMC_COMPILE"] = compile_flag
    fast_loop._LIB.clear()  # the loop library is looked up again under this setting
    try:
        return float(np.median([run(dist, controller="mpc", scenario="sine", duration=T, plant=plant)
                                .summary["realtime_factor"] for _ in range(repeats)]))
    finally:
        os.environ.pop("IPMC_COMPILE") if saved is None else os.environ.__setitem__("IPMC_COMPILE", saved)
        fast_loop._LIB.clear()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument("--dist", type=Path, default=None, help="use FMUs from here instead of building them")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        dist = args.dist or Path(tmp)
        if args.dist is None:
            build_fmu.build_all(dist)
        nominal = IPMCParams(R_series=R_SHUNT)
        T = 8.0 if args.quick else 20.0
        cases = [
            ("sine, nominal", dict(scenario="sine", duration=T)),
            ("sine, nominal, native plant", dict(scenario="sine", duration=T, plant="native")),
            ("sine, realistic, r_0 C_0 k_y x1.2", dict(scenario="sine", duration=T, realistic=True,
                                                     mismatch=parse_mismatch(["r_0=1.2", "C_0=1.2", "k_y=1.2"],
                                                                             nominal))),
            ("sine, realistic, r_0 C_0 k_y x0.8", dict(scenario="sine", duration=T, realistic=True,
                                                     mismatch=parse_mismatch(["r_0=0.8", "C_0=0.8", "k_y=0.8"],
                                                                             nominal))),
            ("step, nominal", dict(scenario="step", duration=3.0 if args.quick else 5.0)),
        ]
        print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
        head = (f"{'case':38s} {'rms um':>8s} {'max um':>8s} {'settle s':>8s} {'oversh %':>8s} {'V_peak':>7s} "
                f"{'med ms':>7s} {'p95 ms':>7s} {'p99 ms':>7s} {'max ms':>7s} {'fails':>5s} {'x real':>7s}")
        print(head)
        ys = {}
        for label, kw in cases:
            r = run(dist, controller="mpc", **kw)
            s = r.summary
            ys[label] = r.columns["y_tip"]
            settle = f"{s['settling_time_s']:8.3f}" if "settling_time_s" in s else f"{'-':>8s}"
            over = f"{100 * s['overshoot_frac']:8.2f}" if "overshoot_frac" in s else f"{'-':>8s}"
            print(f"{label:38s} {s['rms_error_m'] * 1e6:8.2f} {s['max_abs_error_m'] * 1e6:8.2f} {settle} {over} "
                  f"{s['V_peak']:7.3f} {s['solve_ms_median']:7.3f} {s['solve_ms_p95']:7.3f} {s['solve_ms_p99']:7.3f} "
                  f"{s['solve_ms_max']:7.3f} {s['solver_failures']:5d} {s['realtime_factor']:7.1f}")
        a, b = ys["sine, nominal"], ys["sine, nominal, native plant"]
        print(f"\nnominal sine, IPMC.fmu against IPMC_native.fmu under MPC: max |y_tip difference| "
              f"{np.max(np.abs(a - b)) * 1e6:.2e} um (ideal instruments; docs/model.md N5)")
        print("\nspeed of the nominal sine under MPC (1 ms communication step, 10 ms samples), median of 3 runs:")
        for label, env in (("compiled hot paths (C master loop, generated EKF + MPC)", "1"),
                           ("Python paths (IPMC_COMPILE=0: Python master loop, casadi-interpreted functions)", "0")):
            factors = {plant: realtime_median(dist, T, plant, env) for plant in ("python", "native")}
            print(f"  {label}:\n    IPMC.fmu x{factors['python']:.1f} real time, IPMC_native.fmu "
                  f"x{factors['native']:.1f} (ratio {factors['native'] / factors['python']:.2f})")
        s_py = run(dist, controller="pid", scenario="sine", duration=T).summary
        s_c = run(dist, controller="pid", scenario="sine", duration=T, plant="native").summary
        print(f"\nplant FMU in the loop (PID, a continuous control law): IPMC.fmu x{s_py['realtime_factor']:.1f} "
              "real time,"
              f" IPMC_native.fmu x{s_c['realtime_factor']:.1f}; rms {s_py['rms_error_m'] * 1e6:.4f} vs"
              f" {s_c['rms_error_m'] * 1e6:.4f} um")
        baselines(dist, T, nominal)
        robustness(dist, T, nominal)
        if not args.quick:
            mismatch_sets(dist, nominal)
    return 0


def baselines(dist: Path, T: float, nominal: IPMCParams) -> None:
    """Open loop and PID on the sine."""
    print("\nbaselines on the sine, nominal:")
    for kind in ("open-loop", "pid"):
        s = run(dist, controller=kind, scenario="sine", duration=T).summary
        print(f"  {kind:10s} rms {s['rms_error_m'] * 1e6:9.2f} um, max {s['max_abs_error_m'] * 1e6:9.2f} um, "
              f"V_peak {s['V_peak']:.3f} V")
    s = run(dist, controller="open-loop", scenario="sine", duration=T, realistic=True,
            mismatch=parse_mismatch(["r_0=1.2", "C_0=1.2", "k_y=1.2"], nominal)).summary
    print(f"  open-loop, realistic x1.2: rms {s['rms_error_m'] * 1e6:9.2f} um")


# issue #33's table (20 s sine, --realistic): the figure it measured, then this checkout's without and with --learn
ISSUE_33 = (("the same strip", {}, "physics", 3.12),
            ("R_p x0.8, r_0 x1.15, C_0 x0.85, k_y x1.25", {"R_p": 0.8, "r_0": 1.15, "C_0": 0.85, "k_y": 1.25},
             "physics", 18.9),
            ("--prediction-model xiao", {}, "xiao", 402.0), ("--prediction-model kanno", {}, "kanno", 557.0),
            ("--prediction-model asaka", {}, "asaka", None),
            ("--prediction-model mallavarapu_leo", {}, "mallavarapu_leo", None))


def robustness(dist: Path, T: float, nominal: IPMCParams) -> None:
    """The MPC on plants its model does not describe: RMS over the run and over its last five periods."""
    print("\nthe MPC on a strip it does not know (sine, realistic; RMS in um over the run / its last five periods):")
    print(f"  {'plant against the controller':44s} {'at #33':>8s} {'learn off':>17s} {'learn on':>17s}")
    for label, factors, model, issue in ISSUE_33:
        mismatch = parse_mismatch([f"{k}={v}" for k, v in factors.items()], nominal)
        cells = []
        for learn in (False, True):
            r = run(dist, controller="mpc", scenario="sine", duration=T, realistic=True, mismatch=mismatch,
                    prediction_model=model, learn=learn)
            t, c = r.columns["time"], r.columns
            last = t >= t[-1] - 5 / 0.6
            tail = float(np.sqrt(np.mean((c["y_tip"][last] - c["y_ref"][last]) ** 2)))
            cells.append(f"{r.summary['rms_error_m'] * 1e6:8.2f} / {tail * 1e6:6.2f}")
        print(f"  {label:44s} {'-' if issue is None else f'{issue:.2f}':>8s} {cells[0]:>17s} {cells[1]:>17s}")


MISMATCHED = ("R_p", "r_0", "r_1", "beta_r", "C_0", "c_1", "beta_c", "k_y", "zeta", "E")


def mismatch_sets(dist: Path, nominal: IPMCParams, seed: int = 33, count: int = 20) -> None:
    """Issue #33 point 1: random strips four of ten parameters up to 25 % off; how many hold the bounds."""
    rng = np.random.default_rng(seed)
    sets = [dict(zip(rng.choice(MISMATCHED, 4, replace=False), rng.uniform(0.75, 1.25, 4), strict=True))
            for _ in range(count)]

    def go(factors: dict) -> tuple:
        mismatch = {str(k): getattr(nominal, str(k)) * float(v) for k, v in factors.items()}
        sine = run(dist, scenario="sine", duration=20.0, realistic=True, mismatch=mismatch, learn=True).summary
        step = run(dist, scenario="step", duration=5.0, realistic=True, mismatch=mismatch).summary
        return sine["rms_error_m"], step["settling_time_s"], step["overshoot_frac"]

    r0, st0, ov0 = go({})
    held = [r <= 1.5 * r0 and st <= 1.5 * st0 and ov <= ov0 + 0.02 for r, st, ov in map(go, sets)]
    print(f"\nrandom strips (seed {seed}; sine with --learn on within 1.5x the matched {r0 * 1e6:.2f} um, step's "
          f"settling within 1.5x, overshoot +2 points): {sum(held)} of {count} hold")


if __name__ == "__main__":
    raise SystemExit(main())
