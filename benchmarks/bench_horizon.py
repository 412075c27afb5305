"""First use of a long MPC horizon: `ipmc control --horizon N --duration 1` with an empty compile cache.

usage: python benchmarks/bench_horizon.py [--horizons 20 100 200] [--dist DIST]

Per horizon: the whole command's wall time (start-up, the compile of the controller's generated C, the 1 s
sine), the peak memory of the command and of the compiler it runs (the largest resident set of the process
tree), and the MPC's solve time per sample (median and p99, from summary.json). The target of the issue:
N = 200 in <= 60 s including the compile, under 1 GB.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def first_run(N: int, dist: Path) -> dict:
    """One command in a child process with a fresh cache; its figures."""
    with tempfile.TemporaryDirectory(prefix="ipmc_horizon_") as tmp:
        env = {**os.environ, "IPMC_CACHE_DIR": str(Path(tmp) / "cache"), "PYTHONPATH": str(ROOT)}
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "ipmc_fmu.controller.cli.main", "--dist", str(dist), "control",
                            "--horizon", str(N), "--duration", "1", "--no-progress", "--out", str(Path(tmp) / "o")],
                           capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(f"N = {N}: {r.stderr[-2000:]}")
        s = json.loads((Path(tmp) / "o" / "summary.json").read_text())
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # the largest child so far (KiB)
    return {"wall_s": wall, "peak_mb": peak_mb, "solve_ms_median": s["solve_ms_median"],
            "solve_ms_p99": s["solve_ms_p99"], "rms_um": s["rms_error_m"] * 1e6}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--horizons", type=int, nargs="+", default=[20, 100, 200])
    ap.add_argument("--dist", type=Path, default=ROOT / "dist")
    args = ap.parse_args()
    from ipmc_fmu.fmu_src.build import ensure_built

    dist = ensure_built(args.dist, None, log=lambda m: print(m, file=sys.stderr))
    for N in sorted(args.horizons):  # ascending: the peak memory of children only grows
        f = first_run(N, dist)
        print(f"horizon {N:4d}: first run {f['wall_s']:6.1f} s (compile included), peak memory of the process tree "
              f"so far {f['peak_mb']:6.0f} MB, solve median {f['solve_ms_median']:.3f} ms, p99 "
              f"{f['solve_ms_p99']:.3f} ms, RMS {f['rms_um']:.2f} um", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
