"""Time to identify all 10 parameters (electrical + mechanical) jointly, from Table 1 as the initial guess.

usage: python benchmarks/bench_identify.py [--repeats R] [--quick]

Cases (records from models.trajectory, the FMU's own discretisation, with 1 % white noise on i and y_tip;
the truth differs from Table 1 by 20-50 % in every parameter):
  two 40 s records at 1 kHz           (the issue's target: <= 3 s on a calm 2-core machine)
  two 30 s constant-voltage steps     (0.12 and 0.25 V: no bending-mode excitation; <= 3 s)
  a designed 60 s record              (`ipmc design` for Table 1 within 0.3 V; <= 3 s, the design's own time apart)
  50 separate 10 s experiments        (<= 20 s)
  one record of 1e6 samples (1000 s)  (<= 30 s)
Printed per case: the median wall time of R repeats (and the fastest), the model evaluations (the same on
every run: no limit depends on the clock) and the largest relative error of an estimate.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from ipmc_fmu.controller.identification.design import DesignLimits, design
from ipmc_fmu.controller.identification.fit import Record, fit, step_sequence
from ipmc_fmu.models import IPMCParams
from ipmc_fmu.models.trajectory import simulate_record

TRUTH = IPMCParams().replace(R_p=480.0, r_0=125.0, r_1=0.15, beta_r=0.6, C_0=0.03, c_1=0.15, beta_c=0.45,
                             k_y=3.4, E=330e6, zeta=0.07)
FITTED = ("R_p", "r_0", "r_1", "beta_r", "C_0", "c_1", "beta_c", "k_y", "E", "zeta")


def record(seed: int, duration: float, dt: float = 1e-3, V: np.ndarray = None) -> Record:
    """A synthetic record of TRUTH, 1 % noise (seeded): for V (default: voltage steps held 0.05-0.5 s within +-1 V)."""
    rng = np.random.default_rng(seed + 1000)
    V = step_sequence(seed, duration, dt) if V is None else V
    n = len(V)
    sim = simulate_record(V, dt, TRUTH)
    noisy = {c: sim[c] + rng.normal(0, 0.01 * np.sqrt(np.mean(sim[c] ** 2)), n) for c in ("i", "y_tip")}
    return Record(Path(f"synthetic{seed}"), np.arange(1, n + 1) * dt, V, noisy["i"], noisy["y_tip"], dt)


def designed() -> np.ndarray:
    """`ipmc design --duration 60 --V-max 0.3 --rate 1000` for Table 1 (the time it takes printed)."""
    t0 = time.perf_counter()
    d = design(IPMCParams(), DesignLimits(duration=60.0, rate=1000.0, V_max=0.3))
    print(f"{'  (the design itself':32s} {time.perf_counter() - t0:6.2f} s, {d.evaluations} model evaluations)")
    return d.V


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="the first case only")
    args = ap.parse_args()
    cases = [("two 40 s records at 1 kHz", lambda: [record(1, 40.0), record(2, 40.0)], 3.0),
             ("50 separate 10 s experiments", lambda: [record(100 + k, 10.0) for k in range(50)], 20.0),
             ("one record of 1e6 samples", lambda: [record(7, 1000.0)], 30.0),
             ("two 30 s constant-voltage steps", lambda: [record(3, 30.0, V=np.full(30000, 0.12)),
                                                          record(4, 30.0, V=np.full(30000, 0.25))], 3.0),
             ("a designed 60 s record", lambda: [record(5, 60.0, V=designed())], 3.0)]
    for label, make, target in cases[:1] if args.quick else cases:
        records = make()
        times, evaluations, worst = [], set(), 0.0
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = fit(records)
            times.append(time.perf_counter() - t0)
            evaluations.add(res.evaluations)
            worst = max(abs(res.estimates[n].value / getattr(TRUTH, n) - 1) for n in FITTED)
            if not res.converged:
                print(f"  {label}: did not converge: {res.warnings[0]}")
        print(f"{label:32s} median {statistics.median(times):6.2f} s (fastest {min(times):.2f} s, target <= "
              f"{target:g} s), {sorted(evaluations)} model evaluations, worst parameter error {100 * worst:.2f} %",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
