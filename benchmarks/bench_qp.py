"""The MPC's constrained QP: the shipped Goldfarb-Idnani solver against DAQP and qpOASES on QPs from closed loops.

usage: python benchmarks/bench_qp.py [--qps 100000] [--cache out/bench_qp/qps.npz] [--record-only]

1. Recording (once; cached in --cache): closed-loop runs of the Python MPC path (IPMC_COMPILE=0, whose QP is the
   C controller's, built the same way) on references that make the constraints bind: sines beyond what V_max
   drives (saturated), a small --du-max (rate-limited), steps beyond the sensor's +-10 mm (output rows), plants
   25 % off the controller's model, a strip whose tip runs past the sensor's range (infeasible QPs), the realistic
   instruments; every QP the iteration hands
   to its solver is kept (H, g, A and the bounds), until --qps of them.
2. Solving: each QP by
   - GI: controller/control/csrc/ipmcctl_qp.c (the C library's and IPMC_MPC.fmu's), compiled here with -O2, timed
     in C around the call (clock_gettime);
   - DAQP (pip install daqp; MIT): its solve_time + setup_time, which it measures in C; with its default
     primal tolerance (1e-6) and with 1e-10;
   - qpOASES (casadi's conic, as the Python path calls it): the wall time of the call, casadi's overhead included.
   Ground truth for feasibility: scipy's HiGHS on the constraints alone (for every QP that a solver calls
   infeasible); for the solution: the lowest objective among the answers that keep the constraints (1e-9).
Printed per solver: failures (a wrong status, a constraint broken by more than 1e-7, an objective more than 1e-7
of its terms' size above the best, or a solution more than 1e-6 from it), infeasible QPs detected, median and p99 time.
The figures are medians of times on a shared machine: compare the ratios, run to run.
"""
from __future__ import annotations

import argparse
import ctypes
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
QP_C = ROOT / "controller" / "control" / "csrc"
FIELDS = ("h", "g", "a", "lbx", "ubx", "lba", "uba")


def record(target: int, cache: Path) -> dict:
    """QPs from closed-loop runs until `target` of them (kept in cache)."""
    os.environ["IPMC_COMPILE"] = "0"  # the Python MPC: its QPs go through _qp_solver, where they are recorded
    from ipmc_fmu.controller.control import mpc as mpc_module
    from ipmc_fmu.controller.control.mpc import MPCConfig
    from ipmc_fmu.controller.experiments.closed_loop import RunSettings, run
    from ipmc_fmu.models import IPMCParams

    kept, kinds = {k: [] for k in FIELDS}, []
    original = mpc_module.MPC._qp_solver

    def recording(self, with_outputs):
        qp = original(self, with_outputs)

        def call(**kw):
            for k in FIELDS:
                kept[k].append(np.array(kw[k], dtype=float))
            kinds.append(current[0])
            return qp(**kw)
        call.stats = qp.stats
        return call
    mpc_module.MPC._qp_solver = recording
    dist = ROOT / "dist"
    rng, current, j = np.random.default_rng(1), ["none"], 0
    p0 = IPMCParams()
    while len(kinds) < target:
        kind = ("saturated", "rate-limited", "outputs", "mismatched", "infeasible")[j % 5]
        mismatch = {n: getattr(p0, n) * float(rng.uniform(0.75, 1.25)) for n in rng.choice(
            ["R_p", "r_0", "r_1", "C_0", "c_1", "k_y", "zeta"], 3, replace=False)}
        st = {"saturated": dict(amplitude=float(rng.uniform(7.5e-3, 10e-3)), frequency=float(rng.uniform(0.3, 1.5))),
              "rate-limited": dict(amplitude=float(rng.uniform(2e-3, 5e-3)), frequency=float(rng.uniform(0.5, 3.0)),
                                   mpc=MPCConfig(du_max=float(rng.uniform(0.005, 0.05)))),
              "outputs": dict(scenario="step", step_height=float(rng.uniform(9.5e-3, 12e-3)), duration=10.0),
              "mismatched": dict(amplitude=float(rng.uniform(5e-3, 8e-3)), mismatch=mismatch,
                                 mpc=MPCConfig(V_max=float(rng.uniform(2.0, 4.0)))),
              # a strip 1.5-2x stiffer in its gain and half as damped, stepped to the sensor's edge with a slow
              # command: the tip runs past +-10 mm, where no command within the rate limit keeps the outputs in
              "infeasible": dict(scenario="step", step_height=float(rng.uniform(9.5e-3, 9.9e-3)), duration=5.0,
                                 mismatch={"k_y": p0.k_y * float(rng.uniform(1.5, 2.0)), "zeta": p0.zeta * 0.4},
                                 mpc=MPCConfig(du_max=float(rng.uniform(0.005, 0.02))))}[kind]
        current[0] = kind
        before = len(kinds)
        run(dist, RunSettings(realistic=bool(j % 2), seed=j + 1, **st))
        j += 1
        print(f"  run {j} ({kind}): {len(kinds) - before} QPs, {len(kinds)} in all", file=sys.stderr, flush=True)
    cache.parent.mkdir(parents=True, exist_ok=True)
    data = {k: _objects(v[:target]) for k, v in kept.items()}
    np.savez(cache, kinds=np.array(kinds[:target]), **data)
    return {"kinds": np.array(kinds[:target]), **data}


def _objects(arrays) -> np.ndarray:
    """A 1-D object array of float arrays (np.array would stack those of one shape into one block)."""
    out = np.empty(len(arrays), dtype=object)
    for j, a in enumerate(arrays):
        out[j] = a
    return out


def gi_library() -> ctypes.CDLL:
    """ipmcctl_qp.c with a timing wrapper, compiled -O2 into a temporary shared library."""
    folder = Path(tempfile.mkdtemp(prefix="bench_qp_"))
    (folder / "timed.c").write_text(
        '#define _POSIX_C_SOURCE 199309L\n#include <time.h>\n#include "ipmcctl_qp.h"\n'
        "int timed(int n, int m, const double* H, const double* g, const double* A, const double* lb,"
        " const double* ub, const double* lbA, const double* ubA, int max_iter, double* z, int* it, double* s)"
        "{ struct timespec a, b; clock_gettime(CLOCK_MONOTONIC, &a);"
        " int rc = ipmcctl_qp_solve(n, m, H, g, A, lb, ub, lbA, ubA, max_iter, z, it);"
        " clock_gettime(CLOCK_MONOTONIC, &b); *s = (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec -"
        " a.tv_nsec); return rc; }\n")
    lib = folder / "libgi.so"
    subprocess.run(["cc", "-O2", "-std=c99", "-fPIC", "-shared", f"-I{QP_C}", "-o", str(lib), str(folder / "timed.c"),
                    str(QP_C / "ipmcctl_qp.c"), "-lm"], check=True)
    gi = ctypes.CDLL(str(lib))
    P, Int = ctypes.POINTER(ctypes.c_double), ctypes.c_int
    gi.timed.argtypes = [Int, Int] + [P] * 7 + [Int, P, ctypes.POINTER(Int), P]
    return gi


def _ptr(x: np.ndarray):
    return x.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def solve_gi(gi, q):
    """(x or None, 'ok' / 'infeasible' / 'failed', seconds)."""
    H, A = np.asfortranarray(q["h"]), np.asfortranarray(q["a"])
    n, m = H.shape[0], A.shape[0]
    arrays = [np.ascontiguousarray(v, dtype=float) for v in (q["g"], q["lbx"], q["ubx"], q["lba"], q["uba"])]
    z, it, s = np.zeros(n), ctypes.c_int(0), ctypes.c_double(0.0)
    rc = gi.timed(n, m, _ptr(H), _ptr(arrays[0]), _ptr(A), _ptr(arrays[1]), _ptr(arrays[2]), _ptr(arrays[3]),
                  _ptr(arrays[4]), 10 * (n + m) + 50, _ptr(z), ctypes.byref(it), ctypes.byref(s))
    return (z if rc == 0 else None), {0: "ok", 1: "infeasible"}.get(rc, "failed"), s.value


def solve_daqp(q, **settings):
    import daqp

    x, _, flag, info = daqp.solve(np.ascontiguousarray(q["h"]), np.ascontiguousarray(q["g"]),
                                  np.ascontiguousarray(q["a"]), np.r_[q["ubx"], q["uba"]], np.r_[q["lbx"], q["lba"]],
                                  **settings)
    status = "ok" if flag in (1, 2) else ("infeasible" if flag == -1 else "failed")
    return (np.asarray(x) if status == "ok" else None), status, info["solve_time"] + info["setup_time"]


def qpoases_solvers():
    import casadi as ca

    from ipmc_fmu.controller.control.mpc import quiet_stdout

    cache = {}

    def solve(q):
        key = q["a"].shape
        if key not in cache:
            with quiet_stdout():
                cache[key] = ca.conic(f"qp{key[0]}", "qpoases", {"h": ca.Sparsity.dense(*q["h"].shape),
                                                                  "a": ca.Sparsity.dense(*key)},
                                      {"printLevel": "none", "sparse": False, "error_on_fail": False,
                                       "terminationTolerance": 1e-13, "boundTolerance": 1e-13})
        t0 = time.perf_counter()
        sol = cache[key](**{k: q[k] for k in FIELDS})
        s = time.perf_counter() - t0
        stats = cache[key].stats()
        ok = stats["success"]
        status = "ok" if ok else ("infeasible" if "INFEAS" in str(stats.get("return_status", "")).upper() else
                                  "failed")
        return (np.asarray(sol["x"]).ravel() if ok else None), status, s
    return solve


def feasible(q) -> bool:
    """Whether the QP's constraints can hold (scipy HiGHS on a zero objective)."""
    from scipy.optimize import linprog

    A = np.vstack([q["a"], -q["a"]])
    b = np.r_[q["uba"], -q["lba"]]
    r = linprog(np.zeros(q["h"].shape[0]), A_ub=A, b_ub=b, bounds=list(zip(q["lbx"], q["ubx"], strict=True)),
                method="highs")
    return r.status == 0


def violation(q, x) -> float:
    ax = q["a"] @ x
    return float(max(np.max(q["lbx"] - x), np.max(x - q["ubx"]), np.max(q["lba"] - ax), np.max(ax - q["uba"]), 0.0))


def objective(q, x) -> float:
    return float(0.5 * x @ q["h"] @ x + q["g"] @ x)


def judge(qps, answers: dict) -> dict:
    """Per solver: failures, infeasible detected, wrong answers."""
    out = {name: {"failures": 0, "infeasible_detected": 0, "worst_distance": 0.0,
                  "why": {"status": 0, "constraint": 0, "objective": 0, "distance": 0, "answered": 0}}
           for name in answers}
    infeasible = 0
    for k, q in enumerate(qps):
        got = {name: a[k] for name, a in answers.items()}
        good = [(objective(q, x), name) for name, (x, status, _) in got.items()
                if status == "ok" and violation(q, x) <= 1e-9 * max(1.0, float(np.max(np.abs(q["uba"]))))]
        truly_feasible = bool(good) or feasible(q)
        infeasible += not truly_feasible
        best = min(good)[1] if good else None
        for name, (x, status, _) in got.items():
            o = out[name]
            if not truly_feasible:
                o["infeasible_detected"] += status == "infeasible"
                o["failures"] += status == "ok"  # an answer to a QP that has none
                o["why"]["answered"] += status == "ok"
                continue
            if status != "ok" or violation(q, x) > 1e-7:
                o["failures"] += 1
                o["why"]["status" if status != "ok" else "constraint"] += 1
                continue
            xb = got[best][0]
            d = float(np.max(np.abs(x - xb))) / max(1.0, float(np.max(np.abs(xb))))
            scale = 1.0 + abs(float(xb @ q["h"] @ xb)) + abs(float(q["g"] @ xb))  # the terms' size, not their sum
            worse = objective(q, x) - objective(q, xb) > 1e-7 * scale
            o["failures"] += bool(d > 1e-6 or worse)
            o["why"]["objective"] += bool(worse)
            o["why"]["distance"] += bool(d > 1e-6 and not worse)
            o["worst_distance"] = max(o["worst_distance"], d)
    return {"infeasible": infeasible, **out}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--qps", type=int, default=100_000)
    ap.add_argument("--cache", type=Path, default=ROOT / "out" / "bench_qp" / "qps.npz")
    ap.add_argument("--record-only", action="store_true")
    args = ap.parse_args()
    if args.cache.is_file() and len(np.load(args.cache, allow_pickle=True)["kinds"]) >= args.qps:
        data = dict(np.load(args.cache, allow_pickle=True))
    else:
        data = record(args.qps, args.cache)
    kinds = data["kinds"][:args.qps]
    qps = [{k: np.asarray(data[k][j], dtype=float) for k in FIELDS} for j in range(len(kinds))]
    print(f"{len(qps)} QPs: " + ", ".join(f"{k} {int(np.sum(kinds == k))}" for k in sorted(set(kinds))) +
          f"; {qps[0]['h'].shape[0]} variables, {sorted({q['a'].shape[0] for q in qps})} general rows")
    if args.record_only:
        return 0
    solvers = {"GI (shipped)": (lambda g: (lambda q: solve_gi(g, q)))(gi_library()), "qpOASES": qpoases_solvers()}
    try:
        import daqp  # noqa: F401

        solvers["DAQP"] = solve_daqp  # its defaults: primal_tol 1e-6
        solvers["DAQP 1e-10"] = lambda q: solve_daqp(q, primal_tol=1e-10)  # as exact as the others
    except ImportError:
        print("DAQP: not installed (pip install daqp); left out", file=sys.stderr)
    answers = {name: [f(q) for q in qps] for name, f in solvers.items()}
    verdict = judge(qps, answers)
    print(f"infeasible QPs (HiGHS): {verdict['infeasible']}")
    print(f"{'solver':14s} {'failures':>9s} {'infeasible found':>17s} {'worst distance':>15s} {'median':>10s} "
          f"{'p99':>10s}")
    for name, a in answers.items():
        t = np.array([s for _, _, s in a]) * 1e6
        v = verdict[name]
        print(f"{name:14s} {v['failures']:9d} {v['infeasible_detected']:>10d} of {verdict['infeasible']:<4d} "
              f"{v['worst_distance']:15.2e} {statistics.median(t):8.2f}us {np.percentile(t, 99):8.2f}us  "
              + ", ".join(f"{k} {n}" for k, n in v["why"].items() if n))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
