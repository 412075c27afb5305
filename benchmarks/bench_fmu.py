"""Per-step cost of IPMC.fmu and IPMC_native.fmu against floors of their own kind, in fmpy, in a C host and in fmusim.

usage: python benchmarks/bench_fmu.py [--steps N] [--repeats R]

Prints medians over R repeats of N steps (1 ms communication step) and ratios within this one run:
* floors: an empty pythonfmu FMU ('plain' as pythonfmu builds it, the C host needs LD_PRELOAD=libpython;
  'ours' packaged like IPMC.fmu, on this project's C front and Python back end) and a minimal native FMU (one state,
  one output: a casadi-generated
  step and a minimal wrapper, compiled like IPMC_native);
* recording: the cost of reading i and y_tip after every step against reading every output
  (i, y_tip, slope_tip, y_profile[1..10], v_shunt, V_applied) in fmpy (FMU2Slave's calls), through the
  master's preallocated calls (controller.cosim RealIO) and in the C host; in one process and one
  instance, blocks of 1000 steps alternate between the two readings (the machine's speed drifts even
  within seconds, so two separate runs measure the drift as much as the reading), 10 N steps per
  repeat for the native FMU; and fmpy's own cost of the extra values, on the minimal native FMU;
* fmusim (modelica/Reference-FMUs' simulator, $IPMC_FMUSIM, default /opt/fmusim/fmusim): IPMC_native.fmu and
  IPMC3.fmu against the Reference FMU Dahlquist ($IPMC_DAHLQUIST), skipped with a note where they are absent.
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sysconfig
import tempfile
import time
import xml.etree.ElementTree as ET
import zipfile
from functools import partial
from pathlib import Path

from ipmc_fmu import build_fmu
from ipmc_fmu.controller.cosim.fmu_instance import FMUInstance
from ipmc_fmu.fmu_src.build.documentation import documentation_html
from ipmc_fmu.fmu_src.build.python_fmu import package_fmu

ROOT = Path(__file__).resolve().parent.parent

ALL_OUTPUTS = ["i", "y_tip", "slope_tip"] + [f"y_profile[{k}]" for k in range(1, 11)] + ["v_shunt", "V_applied"]


def fmpy_interleaved(fmus: dict, steps: int, repeats: int, outputs=("i", "y_tip")) -> tuple:
    """({name: median seconds per step}, {name: [seconds per step of each repeat]}) through fmpy.

    One instance per FMU, all open at once; every repeat runs each of them for `steps` steps in turn, so that
    the ratio of two FMUs within a repeat sees the same phase of a shared machine.
    """
    runs = {}
    for name, fmu in fmus.items():
        s = FMUInstance(fmu, f"bench_{name}")
        s.initialize()
        names = [n for n in outputs if n in s.vars]
        vin, vout = s.vr(["V"]), s.vr(names)
        runs[name] = [s, partial(s.fmu.setReal, vin, [0.1714]), s.fmu.doStep, partial(s.fmu.getReal, vout), 0.0]
    samples = {name: [] for name in fmus}
    for _ in range(repeats):
        for name, run in runs.items():
            spent, run[4] = _timed_steps(run[1], run[2], run[3], run[4], steps)
            samples[name].append(spent / steps)
    for run in runs.values():
        run[0].close()
    return {name: statistics.median(v) for name, v in samples.items()}, samples


def _timed_steps(set_v, step, get, t: float, steps: int) -> tuple:
    """(seconds, end time) of `steps` times set V, doStep(t, 1 ms), get the outputs."""
    t0 = time.perf_counter()
    for _k in range(steps):
        set_v()
        step(t, 1e-3)
        get()
        t += 1e-3
    return time.perf_counter() - t0, t


BLOCK = 1000  # steps per block of one reading when the two alternate


def _alternate(set_v, step, gets: list, steps: int) -> tuple:
    """(seconds per step with gets[0], with gets[1]): set V, doStep, get, in alternating blocks of BLOCK steps."""
    spent, done, t = [0.0, 0.0], [0, 0], 0.0
    for b in range(max(2, steps // BLOCK)):
        seconds, t = _timed_steps(set_v, step, gets[b % 2], t, BLOCK)
        spent[b % 2] += seconds
        done[b % 2] += BLOCK
    return spent[0] / done[0], spent[1] / done[1]


def fmpy_alternating(fmu: Path, steps: int) -> tuple:
    """(seconds per step reading i and y_tip, reading every output): alternating blocks on one instance."""
    s = FMUInstance(fmu, "bench")
    s.initialize()
    try:
        reads = [s.vr([n for n in names if n in s.vars]) for names in (("i", "y_tip"), ALL_OUTPUTS)]
        return _alternate(partial(s.fmu.setReal, s.vr(["V"]), [0.1714]), s.fmu.doStep,
                          [partial(s.fmu.getReal, vr) for vr in reads], steps)
    finally:
        s.close()


def master_alternating(fmu: Path, steps: int) -> tuple:
    """The same through controller.cosim's preallocated calls (RealIO, fast_step): how the master reads."""
    s = FMUInstance(fmu, "bench")
    s.initialize()
    try:
        vin = s.real_io(s.vr(["V"]))
        reads = [s.real_io(s.vr([n for n in names if n in s.vars])) for names in (("i", "y_tip"), ALL_OUTPUTS)]
        return _alternate(partial(vin.set, [0.1714]), s.fast_step, [r.get for r in reads], steps)
    finally:
        s.close()


def fmpy_floor(minimal_dir: Path, steps: int) -> tuple:
    """The same on the minimal native FMU, its one output read 2 and 15 times: fmpy's own per-value cost."""
    from fmpy.fmi2 import FMU2Slave

    fmu = FMU2Slave(guid="{minimal}", unzipDirectory=str(minimal_dir), modelIdentifier="Minimal",
                    instanceName="floor")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    try:
        return _alternate(partial(fmu.setReal, [0], [0.1714]), fmu.doStep,
                          [partial(fmu.getReal, vr) for vr in ([1, 1], [1] * len(ALL_OUTPUTS))], steps)
    finally:
        fmu.terminate()
        fmu.freeInstance()


def c_alternating(fmu_dir: Path, ident: str, guid: str, vrs: dict, steps: int, exe: Path) -> tuple:
    """(seconds per step reading i and y_tip, reading every output) in the C host, alternating blocks."""
    out_vrs = [vrs[n] for n in ALL_OUTPUTS if n in vrs]
    env = {"PATH": os.environ["PATH"], "HOST_ALTERNATE": "2"}
    r = subprocess.run([str(exe), str(fmu_dir), ident, guid, vrs["V"], "0.1714", "0.001", str(steps), *out_vrs],
                       capture_output=True, text=True, check=True, env=env)
    first = float(r.stdout.split("ns_per_step_first")[1].split()[0]) * 1e-9
    every = float(r.stdout.split("ns_per_step_all")[1].split()[0]) * 1e-9
    return first, every


def unpack(fmu: Path, dest: Path) -> tuple:
    """Extract an FMU; return (guid, {name: vr})."""
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
        root = ET.fromstring(z.read("modelDescription.xml"))
    return root.get("guid"), {sv.get("name"): sv.get("valueReference") for sv in root.iter("ScalarVariable")}


def c_cost(fmu_dir: Path, ident: str, guid: str, vrs: dict, steps: int, repeats: int, exe: Path, outputs=("i", "y_tip"),
           preload: str = "") -> float:
    """Median seconds per step (doStep + fmi2GetReal of the outputs) in the C host (tests/c_host/host.c)."""
    out_vrs = [vrs[n] for n in outputs if n in vrs]
    env = {"PATH": os.environ["PATH"], "HOST_READ_EVERY_STEP": "1", **({"LD_PRELOAD": preload} if preload else {})}
    samples = []
    for _ in range(repeats):
        r = subprocess.run([str(exe), str(fmu_dir), ident, guid, vrs["V"], "0.1714", "0.001", str(steps), *out_vrs],
                           capture_output=True, text=True, check=True, env=env)
        samples.append(float(r.stdout.split("ns_per_step")[1]) * 1e-9)
    return statistics.median(samples)


def minimal_native(work: Path) -> Path:
    """The floor of a native FMU: one state x' = (u - x)/tau, y = x, built like IPMC_native."""
    import casadi as ca

    from ipmc_fmu.fmu_src.build import ipmc_native

    x, u, h = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("h")
    step = ca.Function("minn_step", [x, u, h], [u + (x - u) * ca.exp(-h / 0.5)])
    src = work / "minimal_src"
    src.mkdir(parents=True)
    gen = ca.CodeGenerator("minn_model.c", {"with_header": True})
    gen.add(step)
    gen.generate(str(src) + "/")
    for hdr in ipmc_native.FMI_HEADERS:
        shutil.copy2(ipmc_native.fmi_header_dir() / hdr, src / hdr)
    shutil.copy2(ROOT / "benchmarks" / "minimal_native.c", src / "minimal_native.c")
    lib = work / "minimal" / "binaries" / "linux64" / "Minimal.so"
    lib.parent.mkdir(parents=True)
    objs = []
    for stem in ("minimal_native", "minn_model"):
        obj = work / f"{stem}.o"
        subprocess.run(["cc", "-c", "-O2", "-std=c99", "-fPIC", "-fvisibility=hidden", "-DCASADI_SYMBOL_EXPORT=",
                        f"-I{src}", "-o", str(obj), str(src / f"{stem}.c")], check=True)
        objs.append(str(obj))
    subprocess.run(["cc", "-shared", "-o", str(lib), *objs, "-lm"], check=True)
    return work / "minimal"


FMUSIM = os.environ.get("IPMC_FMUSIM", "/opt/fmusim/fmusim")  # fmusim of modelica/Reference-FMUs (v0.0.39 has it)
DAHLQUIST = os.environ.get("IPMC_DAHLQUIST", "/opt/fmusim/Dahlquist.fmu")  # the Reference FMU, co-simulation


def fmusim_step(fmu: Path, variable: str, steps: int) -> float:
    """Seconds per 1 ms step in fmusim recording one variable, its start-up removed: the difference of a run of
    `steps` and one of steps / 10 (fmusim takes h = t_(k+1) - t_k from its accumulated times)."""
    def run(n: int) -> float:
        t0 = time.perf_counter()
        subprocess.run([FMUSIM, "--interface-type", "cs", "--stop-time", repr(n * 1e-3), "--output-interval", "1e-3",
                        "--output-variable", variable, "--output-file", os.devnull, str(fmu)], check=True,
                       capture_output=True)
        return time.perf_counter() - t0
    return (run(steps) - run(steps // 10)) / (steps - steps // 10)


def fmusim_section(tmp: Path, ipmc: Path, N: int, R: int) -> None:
    """IPMC_native.fmu and IPMC3.fmu against the Reference FMU Dahlquist in fmusim, one variable recorded; the
    three take turns within each repeat, and the ratios are the medians of the repeats' own ratios."""
    if not (os.path.exists(FMUSIM) and os.path.exists(DAHLQUIST)):
        print(f"fmusim: skipped ({FMUSIM} or {DAHLQUIST} not found; set IPMC_FMUSIM and IPMC_DAHLQUIST)")
        return
    fmi3 = build_fmu.build_fmi3(tmp, ipmc)
    runs = (("Dahlquist", Path(DAHLQUIST), "x"), ("IPMC_native", tmp / "IPMC_native.fmu", "y_tip"),
            ("IPMC3", fmi3, "y_tip"))
    samples = [{name: fmusim_step(f, v, 10 * N) for name, f, v in runs} for _ in range(R)]
    cost = {name: statistics.median(s[name] for s in samples) for name, _, _ in runs}
    ratio = {name: statistics.median(s[name] / s["Dahlquist"] for s in samples) for name in ("IPMC_native", "IPMC3")}
    print(f"fmusim (co-simulation, 1 ms steps, one variable recorded, median of {R} x {10 * N} steps, the FMUs "
          f"taking turns; ratios: medians of the repeats' own): Dahlquist {cost['Dahlquist'] * 1e6:.3f} us, "
          f"IPMC_native {cost['IPMC_native'] * 1e6:.3f} us (x{ratio['IPMC_native']:.2f}), "
          f"IPMC3 (FMI 3.0) {cost['IPMC3'] * 1e6:.3f} us (x{ratio['IPMC3']:.2f})")


def report(N: int, R: int, fm: dict, ch: dict, fm_ratio: dict, rec: dict, floor: tuple) -> None:
    """Print the figures: per-step costs in fmpy and the C host, the ratios, the cost of recording every output."""
    us = 1e6
    print(f"per-step cost, median of {R} x {N} steps at h = 1 ms (fmpy: setReal + doStep + getReal; C host:"
          f" doStep + getReal), in us; ratios from this run")
    print(f"{'host':7s} {'empty plain':>11s} {'empty ours':>10s} {'IPMC':>8s} {'native':>8s} {'minimal':>8s} "
          f"{'IPMC/ours':>9s} {'IPMC/native':>11s} {'native/minimal':>14s}")
    for host, cc in (("fmpy", fm), ("C host", ch)):
        mini = cc.get("minimal")
        print(f"{host:7s} {cc['plain'] * us:11.3f} {cc['front'] * us:10.3f} {cc['IPMC'] * us:8.3f} "
              f"{cc['native'] * us:8.3f} "
              f"{(mini or float('nan')) * us:8.3f} {cc['IPMC'] / cc['front']:9.2f} {cc['IPMC'] / cc['native']:11.1f} "
              f"{(cc['native'] / mini) if mini else float('nan'):14.2f}")
    print(f"IPMC.fmu against the empty pythonfmu FMU in fmpy, median of the {R} repeats' own ratios (the FMUs take "
          f"turns within each repeat): x{fm_ratio['plain']:.2f} the plain one, x{fm_ratio['front']:.2f} the one "
          "packaged "
          "like IPMC.fmu (this project's front)")
    print("steps per second (C host, reading i and y_tip): "
          f"IPMC.fmu {1 / ch['IPMC']:,.0f}, IPMC_native.fmu {1 / ch['native']:,.0f}")
    print(f"recording every output ({len(ALL_OUTPUTS)} values) vs i and y_tip only, per step (medians of {R} "
          "repeats, each alternating blocks of the two readings on one instance):")
    for (host, name), (two, every, ratio) in rec.items():
        print(f"  {host:7s} {name:7s} {two * us:8.3f} -> {every * us:8.3f} us  (x{ratio:.2f})")
    extra_fmpy = floor[1] - floor[0]
    print(f"  fmpy's own cost of the 13 extra values (the minimal native FMU's one output read 2 and 15 times): "
          f"{floor[0] * us:.3f} -> {floor[1] * us:.3f} us, +{extra_fmpy * us:.3f} us; IPMC_native.fmu's own share of "
          f"its extra in fmpy: {(rec['fmpy', 'native'][1] - rec['fmpy', 'native'][0] - extra_fmpy) * us:.3f} us")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    N, R = args.steps, args.repeats
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ipmc = build_fmu.build_ipmc(tmp)
        native = build_fmu.build_native(tmp, ipmc)
        empty = package_fmu(ROOT / "benchmarks" / "empty_slave.py", "Empty",
                            lambda meta: documentation_html("Empty", "floor", meta, []), tmp)
        from pythonfmu.builder import FmuBuilder

        plain = FmuBuilder.build_FMU(ROOT / "benchmarks" / "empty_slave.py", dest=tmp / "plain")
        libpython = os.path.join(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME"))
        exe = tmp / "host"
        subprocess.run(["cc", "-O2", "-o", str(exe), str(ROOT / "tests/c_host/host.c"), "-ldl"], check=True)
        minimal = minimal_native(tmp)
        units = {}
        for name, fmu, ident in (("plain", plain, "Empty"), ("front", empty, "Empty"), ("IPMC", ipmc, "IPMC"),
                                 ("native", native, "IPMC_native")):
            units[name] = (tmp / f"u_{name}", ident, *unpack(fmu, tmp / f"u_{name}"))
        units["minimal"] = (minimal, "Minimal", "{minimal}", {"V": "0", "i": "1", "y_tip": "1"})

        def c(name, outputs=("i", "y_tip")):
            d, ident, guid, vrs = units[name]
            return c_cost(d, ident, guid, vrs, N, R, exe, outputs, preload=libpython if name == "plain" else "")

        fm, fm_samples = fmpy_interleaved({"plain": plain, "front": empty, "IPMC": ipmc, "native": native}, N, R)
        fm_ratio = {floor: statistics.median(a / b for a, b in zip(fm_samples["IPMC"], fm_samples[floor], strict=True))
                    for floor in ("plain", "front")}
        ch = {name: c(name) for name in ("plain", "front", "IPMC", "native", "minimal")}
        # recording: both readings on one instance, in alternating blocks; the ratio is the median over repeats
        rec = {}
        fmus = {"IPMC": ipmc, "native": native}
        for host, cost in (("fmpy", lambda name, n: fmpy_alternating(fmus[name], n)),
                           ("master", lambda name, n: master_alternating(fmus[name], n)),
                           ("C host", lambda name, n: c_alternating(*units[name][:4], n, exe))):
            for name in ("IPMC", "native"):
                n = 10 * N if name == "native" else N
                pairs = [cost(name, n) for _ in range(R)]
                rec[host, name] = (statistics.median(p[0] for p in pairs), statistics.median(p[1] for p in pairs),
                                   statistics.median(p[1] / p[0] for p in pairs))
        pairs = [fmpy_floor(minimal, 10 * N) for _ in range(R)]
        floor = (statistics.median(p[0] for p in pairs), statistics.median(p[1] for p in pairs))
        fm["minimal"] = floor[0]  # setReal + doStep + getReal of two values, as for the others
        fmusim_section(tmp, ipmc, N, R)
    report(N, R, fm, ch, fm_ratio, rec, floor)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
