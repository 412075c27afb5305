"""The controller in C, timed: IPMC_MPC.fmu's step in a C host, and the closed loop with every FMU native.

    python benchmarks/bench_controller.py [--dist dist] [--seconds 60] [--repeats 5] [--learn]

A C master (benchmarks/c/closed_loop_host.c) steps IPMC_MPC.fmu, VoltageDriver_native.fmu, IPMC_native.fmu and
LaserSensor_native.fmu Gauss-Seidel at 1 ms, in that order (the master of `ipmc control`), on the nominal bench
(ideal instruments, the 10 Ohm shunt) tracking the 3 mm / 0.6 Hz sine; the controller samples every 10 ms.
Printed, as medians over the repeats (the machine is shared: compare medians, run to run):
the MPC FMU's sampling fmi2DoStep and the whole loop per 10 ms sample (p50, p99, p99.9, max, in us) against a
10 ms deadline, the loop's real-time factor, and its tracking RMS beside `ipmc control --plant native`'s.
"""
from __future__ import annotations

import argparse
import subprocess
import tempfile
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np
from bench_fmu import unpack  # benchmarks/ is this script's folder

from ipmc_fmu.controller.experiments.closed_loop import tracking_rms
from ipmc_fmu.fmu_src.build.ipmc_native import fmi_header_dir
from ipmc_fmu.models.experiments import NOMINAL_BENCH, SINE_AMPLITUDE, SINE_FREQUENCY

ROOT = Path(__file__).resolve().parent.parent

# (component, FMU, start values): the stepping order of `ipmc control` with the controller as an FMU
# (the MPC predicts through the bench's shunt and reads the current as v_shunt / R_series, as the plant has it)
LOOP = [("mpc", "IPMC_MPC", {"scenario": 2, "R_series": NOMINAL_BENCH["ipmc"]["R_series"]}),
        ("driver", "VoltageDriver_native", NOMINAL_BENCH["driver"]),
        ("ipmc", "IPMC_native", NOMINAL_BENCH["ipmc"]), ("sensor", "LaserSensor_native", NOMINAL_BENCH["sensor"])]
LINKS = [("mpc.V_cmd", "driver.V_cmd"), ("driver.V", "ipmc.V"), ("ipmc.y_tip", "sensor.y"),
         ("sensor.y_meas", "mpc.y_meas"), ("ipmc.v_shunt", "mpc.v_shunt")]


def host_arguments(dist: Path, tmp: Path, seconds: float, learn: bool = False) -> List[str]:
    """The C master's command line for the loop of LOOP and LINKS (FMUs unpacked into tmp; learn: the MPC's
    learning layer on)."""
    vrs: Dict[str, Dict[str, str]] = {}
    loop = [(n, i, {**s, "learn": 1} if n == "mpc" and learn else s) for n, i, s in LOOP]
    args = [str(seconds), "10", str(len(loop))]
    for name, ident, start in loop:
        guid, vrs[name] = unpack(dist / f"{ident}.fmu", tmp / name)
        args += [str(tmp / name), ident, guid, str(len(start))]
        for var, value in start.items():
            args += [vrs[name][var], "I" if isinstance(value, int) else "R", repr(value)]
    index = {name: str(k) for k, (name, _, _) in enumerate(LOOP)}

    def ref(r: str) -> Tuple[str, str]:
        comp, var = r.split(".")
        return index[comp], vrs[comp][var]

    args.append(str(len(LINKS)))
    for a, b in LINKS:
        args += [*ref(a), *ref(b)]
    return args + [index["mpc"], *ref("ipmc.y_tip")]


def rms_after_settling(y: np.ndarray) -> float:
    """The tracking RMS `ipmc control` reports, for the tip deflections y after each 1 ms step of the sine."""
    t = np.arange(1, len(y) + 1) * 1e-3
    return tracking_rms(t, y, SINE_AMPLITUDE * np.sin(2 * np.pi * SINE_FREQUENCY * t))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dist", type=Path, default=ROOT / "dist")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--learn", action="store_true", help="the MPC FMU's learning layer on (learn = 1)")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        exe = tmp / "host"
        subprocess.run(["cc", "-O2", "-std=c99", f"-I{fmi_header_dir()}", "-o", str(exe),
                        str(ROOT / "benchmarks" / "c" / "closed_loop_host.c"), "-ldl"], check=True)
        args = [str(exe)] + host_arguments(a.dist, tmp, a.seconds, a.learn)
        rows = []
        for _ in range(a.repeats):
            out = subprocess.run(args, capture_output=True, text=True, check=True).stdout.splitlines()
            samples = np.array([[float(v) for v in ln.split()[1:]] for ln in out if ln.startswith("sample")]) / 1e3
            y = np.array([float(ln.split()[1]) for ln in out if ln.startswith("y ")])
            total = float(out[-1].split()[1])
            ctl, loop = samples[:, 0], samples[:, 1]
            rows.append([*(np.percentile(ctl, q) for q in (50, 99, 99.9)), ctl.max(),
                         *(np.percentile(loop, q) for q in (50, 99, 99.9)), loop.max(), a.seconds / total])
    r = np.median(np.array(rows), axis=0)
    print(f"C master, {a.seconds:g} s of the sine ({int(a.seconds * 100)} samples of 10 ms), median of {a.repeats} "
          f"runs{', learning layer on' if a.learn else ''}:")
    print(f"  IPMC_MPC.fmu sampling step: p50 {r[0]:.1f} us  p99 {r[1]:.1f} us  p99.9 {r[2]:.1f} us  max {r[3]:.1f} us")
    print(f"  whole loop per sample:      p50 {r[4]:.1f} us  p99 {r[5]:.1f} us  p99.9 {r[6]:.1f} us  max {r[7]:.1f} us"
          f"   (deadline 10 ms: {1e4 / r[7]:.0f}x margin at the max)")
    print(f"  closed loop, every FMU native (driver, IPMC, sensor, MPC): {r[8]:.0f}x real time")
    print(f"  tracking RMS {rms_after_settling(y) * 1e6:.4f} um (the last run; `ipmc control --plant native`: the same "
          f"loop in the Python master)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
