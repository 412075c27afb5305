"""Time to fit the 7 electrical parameters from a 40 000-sample record (and the full 10-parameter fit).

usage: python benchmarks/bench_identify.py [--repeats R]
The record: 40 s at 1 kHz, voltage steps every 0.05-0.5 s within +-1 V, 1 % noise; initial guess 50 % off.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.identification.fit import Record, fit, step_sequence  # noqa: E402
from models import IPMCParams  # noqa: E402
from models.trajectory import simulate_record  # noqa: E402


def record(seed: int, with_y: bool) -> Record:
    """A synthetic record from the model library."""
    rng = np.random.default_rng(seed + 1000)
    n, dt = 40000, 1e-3
    V = step_sequence(seed, n * dt, dt)
    sim = simulate_record(V, dt, IPMCParams())
    noisy = {c: sim[c] + rng.normal(0, 0.01 * np.sqrt(np.mean(sim[c] ** 2)), n) for c in ("i", "y_tip")}
    return Record(Path(f"synthetic{seed}"), np.arange(1, n + 1) * dt, V, noisy["i"],
                  noisy["y_tip"] if with_y else None, dt)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    p = IPMCParams()
    guess = p.replace(R_p=p.R_p * 1.5, r_0=p.r_0 * 0.5, r_1=p.r_1 * 1.5, beta_r=p.beta_r * 0.5, C_0=p.C_0 * 1.5,
                      c_1=p.c_1 * 0.5, beta_c=p.beta_c * 1.5, k_y=p.k_y * 0.5, zeta=0.15)
    for label, with_y in (("7 electrical parameters (current only)", False),
                          ("10 parameters (current + deflection)", True)):
        times, errs = [], []
        for seed in range(args.repeats):
            rec = record(seed, with_y)
            t0 = time.perf_counter()
            res = fit([rec], guess)
            times.append(time.perf_counter() - t0)
            errs.append(max(abs(res.estimates[n].value / getattr(p, n) - 1) for n in res.estimates))
        print(f"{label:42s} median {statistics.median(times):6.2f} s (max {max(times):.2f} s) over "
              f"{args.repeats} records of 40 000 samples; worst parameter error {100 * max(errs):.2f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
