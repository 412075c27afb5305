"""Campaign throughput: samples per second with 1 and 2 dask workers, and the speed-up.

usage: python benchmarks/bench_sweep.py [--samples N] [--duration S]
Each sample is a closed-loop MPC run on the sine scenario through the three FMUs.
The rate excludes the LocalCluster's start-up.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

from ipmc_fmu import build_fmu
from ipmc_fmu.controller.experiments.sweep import CampaignSettings, ClusterSettings, sweep


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        dist = Path(tmp) / "dist"
        build_fmu.build_all(dist)
        rates = {}
        for workers in (1, 2):
            r = []
            for rep in range(args.repeats):
                s = sweep(dist, Path(tmp) / f"w{workers}-{rep}",
                          CampaignSettings(args.samples, {"r_0": 0.2, "C_0": 0.2}, seed=rep, duration=args.duration),
                          ClusterSettings(workers=workers, progress=False))
                r.append(s["samples_per_s_this_call"])
            rates[workers] = statistics.median(r)
            print(f"{workers} worker(s): {rates[workers]:.2f} samples/s (median of {args.repeats} campaigns of "
                  f"{args.samples} x {args.duration} s closed loop)")
        print(f"speed-up 2 vs 1 worker: {rates[2] / rates[1]:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
