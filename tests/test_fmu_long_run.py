"""10^6 steps of IPMC.fmu in a child process: flat memory, no drift from the analytic steady state."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from ipmc_fmu.models import IPMCParams, algebraic, steady_state

ROOT = Path(__file__).resolve().parent.parent

CHILD = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {root!r})
    from ipmc_fmu.controller.cosim.fmu_instance import FMUInstance

    def rss_kib():
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * 4

    s = FMUInstance({fmu!r}, "long")
    s.initialize(start_values={{"V": 0.1714}})
    step, getr = s.fmu.doStep, s.fmu.getReal
    vr = s.vr(["i", "y_tip", "v_C", "R_s", "C"])
    samples, t, h = [], 0.0, 1e-3
    for block in range(10):
        for _ in range(100000):
            step(t, h)
            t += h
            getr(vr)
        samples.append({{"t": t, "rss_kib": rss_kib(), "values": getr(vr)}})
    s.close()
    print("RESULT", json.dumps(samples))
""")


@pytest.mark.slow
def test_a_million_steps_with_flat_memory_and_no_drift(ipmc_fmu):
    code = CHILD.format(root=str(ROOT), fmu=str(ipmc_fmu))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stderr[-2000:]
    samples = json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT"))[7:])
    assert samples[-1]["t"] == pytest.approx(1000.0)
    rss = [s["rss_kib"] for s in samples]
    assert max(rss[2:]) - rss[2] < 2048, rss  # no growth after warm-up (2 MiB slack for allocator noise)
    p = IPMCParams()
    a = algebraic(steady_state(0.1714, p), 0.1714, p)
    expected = [a.i, a.y_tip, a.v_C, a.R_s, a.C]
    for s in samples[2:]:  # t >= 300 s: settled; from then on every value sits on the analytic equilibrium
        assert s["values"] == pytest.approx(expected, rel=1e-12)
    assert samples[-1]["values"][1] == pytest.approx(4.5e-3, rel=1e-12)
