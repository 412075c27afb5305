"""2000 instantiate/free cycles of each Python FMU grow a host's resident memory by less than 5 MB, in fmpy and in
the C host (the slave module is imported once per process; each instance is one slave object)."""
from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest
from hosts import c_host, unpack

CYCLES = 2000
LIMIT_KB = 5 * 1024
INPUT = {"IPMC": "V", "LaserSensor": "y", "VoltageDriver": "V_cmd"}

FMPY_CHILD = textwrap.dedent("""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    d = extract({fmu!r})
    md = read_model_description(d)
    f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
    def rss():
        return next(int(ln.split()[1]) for ln in open("/proc/self/status") if ln.startswith("VmRSS"))
    def cycle():
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        f.doStep(0.0, 1e-3)
        f.terminate()
        f.freeInstance()
    for _ in range(50):
        cycle()
    r0 = rss()
    for _ in range({cycles}):
        cycle()
    import sys
    print("GROWTH", rss() - r0, len(sys.path))
""")


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["IPMC", "LaserSensor", "VoltageDriver"])
def test_instantiate_free_cycles_do_not_leak_in_fmpy(fmu_dir, kind):
    r = subprocess.run([sys.executable, "-c", FMPY_CHILD.format(fmu=str(fmu_dir / f"{kind}.fmu"), cycles=CYCLES)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    growth, path_len = map(int, next(ln for ln in r.stdout.splitlines() if ln.startswith("GROWTH")).split()[1:])
    assert growth < LIMIT_KB, f"{kind}: {growth} KB over {CYCLES} cycles"
    assert path_len < 20  # the resources folder is on sys.path once, not once per instance


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["IPMC", "LaserSensor", "VoltageDriver"])
def test_instantiate_free_cycles_do_not_leak_in_a_c_host(fmu_dir, tmp_path, kind):
    exe = c_host(tmp_path)
    d = tmp_path / kind
    guid, vrs = unpack(fmu_dir / f"{kind}.fmu", d)
    out = next(v for n, v in vrs.items() if n != INPUT[kind])
    r = subprocess.run([str(exe), str(d), kind, guid, vrs[INPUT[kind]], "0.0", "0.001", "10", out],
                       capture_output=True, text=True, env={"PATH": "/usr/bin:/bin", "HOST_CYCLES": str(CYCLES + 50)},
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    growth = int(next(ln for ln in r.stdout.splitlines() if ln.startswith("rss_kb_growth")).split()[1])
    assert growth < LIMIT_KB, f"{kind}: {growth} KB over {CYCLES} cycles"
