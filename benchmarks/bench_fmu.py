"""Per-step cost of IPMC.fmu against an empty pythonfmu FMU (the floor), in fmpy and in a C host.

usage: python benchmarks/bench_fmu.py [--steps N] [--repeats R]
Prints medians over R repeats of N steps (1 ms communication step) and the ratio to the floor.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sysconfig
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import build_fmu  # noqa: E402
from controller.fmi_slave import Slave  # noqa: E402


def fmpy_cost(fmu: Path, steps: int, repeats: int) -> float:
    """Median seconds per step of set V / doStep / get (i, y_tip) through fmpy."""
    s = Slave(fmu, "bench")
    s.initialize()
    vin, vout = s.vr(["V"]), s.vr(["i", "y_tip"])
    setr, getr, step = s.fmu.setReal, s.fmu.getReal, s.fmu.doStep
    samples = []
    t = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(steps):
            setr(vin, [0.1714])
            step(t, 1e-3)
            getr(vout)
            t += 1e-3
        samples.append((time.perf_counter() - t0) / steps)
    s.close()
    return statistics.median(samples)


def c_cost(fmu: Path, ident: str, steps: int, repeats: int, exe: Path, work: Path, preload: str = "") -> float:
    """Median seconds per doStep in the C host (tests/c_host/host.c); preload: libpython for plain pythonfmu."""
    d = work / ident
    with zipfile.ZipFile(fmu) as z:
        z.extractall(d)
        root = ET.fromstring(z.read("modelDescription.xml"))
    vrs = {sv.get("name"): sv.get("valueReference") for sv in root.iter("ScalarVariable")}
    samples = []
    for _ in range(repeats):
        r = subprocess.run([str(exe), str(d), ident, root.get("guid"), vrs["V"], "0.1714", "0.001", str(steps),
                            vrs["i"], vrs["y_tip"]], capture_output=True, text=True, check=True,
                           env={"PATH": os.environ["PATH"], **({"LD_PRELOAD": preload} if preload else {})})
        samples.append(float(r.stdout.split("ns_per_step")[1]) * 1e-9)
    return statistics.median(samples)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ipmc = build_fmu.build_ipmc(tmp)
        empty = build_fmu.package_fmu(ROOT / "benchmarks" / "empty_slave.py", "Empty",
                                      {"V": ("V", None, None, "input"), "i": ("A", None, None, "output"),
                                       "y_tip": ("m", None, None, "output")},
                                      build_fmu.documentation_html("Empty", "floor", {}, []), tmp)
        from pythonfmu.builder import FmuBuilder

        plain = FmuBuilder.build_FMU(ROOT / "benchmarks" / "empty_slave.py", dest=tmp / "plain")
        libpython = os.path.join(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME"))
        exe = tmp / "host"
        subprocess.run(["cc", "-O2", "-o", str(exe), str(ROOT / "tests/c_host/host.c"), "-ldl"], check=True)
        fmpy_costs = {name: fmpy_cost(f, args.steps, args.repeats)
                      for name, f in (("plain", plain), ("shim", empty), ("IPMC", ipmc))}
        c_costs = {"plain": c_cost(plain, "Empty", args.steps, args.repeats, exe, tmp / "p", preload=libpython),
                   "shim": c_cost(empty, "Empty", args.steps, args.repeats, exe, tmp / "s"),
                   "IPMC": c_cost(ipmc, "IPMC", args.steps, args.repeats, exe, tmp / "i")}
    print(f"per-step cost, median of {args.repeats} x {args.steps} steps at h = 1 ms (fmpy: setReal+doStep+getReal,"
          " C host: doStep)")
    print("floor = an empty pythonfmu FMU: 'plain' as pythonfmu builds it (the C host needs LD_PRELOAD=libpython),")
    print("        'shim' packaged like IPMC.fmu (loader shim, pinned thread state)")
    print(f"{'host':8s} {'floor plain [us]':>16s} {'floor shim [us]':>15s} {'IPMC [us]':>10s} "
          f"{'IPMC/plain':>10s} {'IPMC/shim':>9s}")
    for host, c in (("fmpy", fmpy_costs), ("C host", c_costs)):
        print(f"{host:8s} {c['plain'] * 1e6:16.2f} {c['shim'] * 1e6:15.2f} {c['IPMC'] * 1e6:10.2f} "
              f"{c['IPMC'] / c['plain']:10.2f} {c['IPMC'] / c['shim']:9.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
