"""Drive an FMU in hosts other than fmpy, for the tests: the C host of tests/c_host and libcosim (in a child)."""
from __future__ import annotations

import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Dict, List, Sequence, Tuple

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
HOST_C = ROOT / "tests" / "c_host" / "host.c"


def unpack(fmu: Path, dest: Path) -> Tuple[str, Dict[str, str]]:
    """Extract an FMU; (GUID, {variable name: value reference})."""
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
        root = ET.fromstring(z.read("modelDescription.xml"))
    return root.get("guid"), {sv.get("name"): sv.get("valueReference") for sv in root.iter("ScalarVariable")}


def c_host(tmp_path: Path) -> Path:
    """tests/c_host/host.c compiled for this machine."""
    exe = tmp_path / "host"
    subprocess.run(["cc", "-O2", "-o", str(exe), str(HOST_C), "-ldl"], check=True)
    return exe


def host_rows(stdout: str) -> np.ndarray:
    """The host's printed rows (t, outputs...) without its timing line."""
    return np.array([[float(v) for v in ln.split()] for ln in stdout.splitlines() if not ln.startswith(("ns_", "rss_"))])


def run_c_host(exe: Path, fmu_dir: Path, ident: str, guid: str, vr_in: str, value: float, dt: float, steps: int,
               vr_outs: Sequence[str]) -> np.ndarray:
    """Rows printed by the C host (ten, evenly spaced), run with no Python in its environment."""
    r = subprocess.run([str(exe), str(fmu_dir), ident, guid, vr_in, str(value), str(dt), str(steps), *vr_outs],
                       capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"}, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return host_rows(r.stdout)


def libcosim_last(fmu: Path, vr_in: str, value: float, vr_outs: Sequence[str], stop_s: float) -> List[float]:
    """The last values of vr_outs after stop_s at 1 ms steps in libcosim (a child process); skips without it."""
    pytest.importorskip("libcosimpy")
    script = textwrap.dedent(f"""
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimSlave import CosimLocalSlave
        from libcosimpy.CosimObserver import CosimObserver
        ex = CosimExecution.from_step_size(step_size=1000000)
        idx = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path={str(fmu)!r}, instance_name="x"))
        obs = CosimObserver.create_last_value()
        ex.add_observer(observer=obs)
        ex.real_initial_value(slave_index=idx, variable_reference={vr_in}, value={value})
        assert ex.simulate_until(target_time={int(round(stop_s * 1e9))})
        print("RESULT", *obs.last_real_values(slave_index=idx, variable_references=[{", ".join(vr_outs)}]))
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT"))
    return [float(v) for v in line.split()[1:]]
