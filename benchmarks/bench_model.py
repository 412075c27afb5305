"""Cost of one evaluation of the plant's right-hand side: plain floats vs the casadi Function.

usage: python benchmarks/bench_model.py [--calls N] [--repeats R]
Prints the median over R repeats of N calls, per call, and the FMU sub-step for scale.
"""
from __future__ import annotations

import argparse
import statistics
import time

import casadi as ca

from ipmc_fmu.models import IPMCParams, rhs
from ipmc_fmu.models.stepper import PlantStepper


def median_per_call(fn, calls: int, repeats: int) -> float:
    """Median seconds per call of fn() over repeats of `calls` calls."""
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        samples.append((time.perf_counter() - t0) / calls)
    return statistics.median(samples)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    p = IPMCParams(R_series=10.0)
    x = [1e-3, 0.3, 0.2, 1e-5, 1e-3, 1e-2]
    V = 0.1714
    xs, vs = ca.SX.sym("x", 6), ca.SX.sym("V")
    f = ca.Function("rhs", [xs, vs], [ca.vertcat(*rhs([xs[k] for k in range(6)], vs, p))])
    xdm = ca.DM(x)
    st = PlantStepper(IPMCParams())
    rows = [
        ("rhs, Python floats", median_per_call(lambda: rhs(x, V, p), args.calls, args.repeats)),
        ("rhs, casadi Function (DM in/out)", median_per_call(lambda: f(xdm, V), args.calls, args.repeats)),
        ("FMU step (PlantStepper.advance, 1 ms)", median_per_call(lambda: st.advance(V, 1e-3), args.calls,
                                                                  args.repeats)),
    ]
    print(f"median of {args.repeats} x {args.calls} calls")
    for name, sec in rows:
        print(f"{name:40s} {sec * 1e6:8.2f} us")
    print(f"{'ratio casadi / floats':40s} {rows[1][1] / rows[0][1]:8.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
