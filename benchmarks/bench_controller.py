"""The controller in C, timed: IPMC_MPC.fmu's step in a C host and the closed loop with the native plant.

    python benchmarks/bench_controller.py [--dist dist] [--seconds 60] [--repeats 5]

A C master (benchmarks/c/closed_loop_host.c) runs IPMC_native.fmu at 1 ms steps and IPMC_MPC.fmu at its 10 ms
sample time on the 3 mm / 0.6 Hz sine, ideal instruments; it times each of the MPC FMU's sampling steps.
Printed: the per-sample time distribution (p50, p99, p99.9, max, in us) against a 10 ms deadline, and the
loop's real-time factor, as medians over the repeats (the machine is shared: compare medians, run to run).
The voltage driver and the laser sensor are Python FMUs (pythonfmu), so this loop leaves them out.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench_fmu import unpack  # noqa: E402  (benchmarks/ is this script's folder)
from fmu_src.native_build import fmi_header_dir  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dist", type=Path, default=ROOT / "dist")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        gp, vp = unpack(a.dist / "IPMC_native.fmu", tmp / "plant")
        gm, vm = unpack(a.dist / "IPMC_MPC.fmu", tmp / "mpc")
        exe = tmp / "host"
        subprocess.run(["cc", "-O2", "-std=c99", f"-I{fmi_header_dir()}", "-o", str(exe),
                        str(ROOT / "benchmarks" / "c" / "closed_loop_host.c"), "-ldl"], check=True)
        args = [str(exe), str(tmp / "plant"), gp, str(tmp / "mpc"), gm, str(a.seconds), vp["V"], vp["y_tip"],
                vp["v_shunt"], vp["R_series"], vm["y_meas"], vm["v_shunt"], vm["V_cmd"], vm["scenario"]]
        rows = []
        for _ in range(a.repeats):
            out = subprocess.run(args, capture_output=True, text=True, check=True).stdout.splitlines()
            us = np.array([float(v) for v in out[:-1]]) / 1e3
            total = float(out[-1].split()[1])
            rows.append([np.median(us), np.percentile(us, 99), np.percentile(us, 99.9), us.max(), a.seconds / total])
    r = np.median(np.array(rows), axis=0)
    print(f"IPMC_MPC.fmu fmi2DoStep per sample, C host, {a.seconds:g} s of the sine ({int(a.seconds * 100)} samples), "
          f"median of {a.repeats} runs:")
    print(f"  p50 {r[0]:.1f} us   p99 {r[1]:.1f} us   p99.9 {r[2]:.1f} us   max {r[3]:.1f} us   "
          f"(deadline 10 ms: {1e4 / r[3]:.0f}x margin at the max)")
    print(f"closed loop IPMC_native.fmu + IPMC_MPC.fmu, C master: {r[4]:.0f}x real time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
