"""Drive an FMU in hosts other than fmpy, for the tests: the C host of tests/c_host and libcosim (in a child)."""
from __future__ import annotations

import json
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


def nonfatal_call(fn, *args, **kw) -> Tuple[bool, object]:
    """(True, result), or (False, None) where fmpy raised for fmiDiscard or fmiError: a call may fail, but never
    with Fatal (the call-sequence fuzz drivers' property)."""
    from fmpy.fmi1 import FMICallException

    try:
        return True, fn(*args, **kw)
    except FMICallException as err:
        assert err.status in (2, 3), err
        return False, None


def describe(fmu: Path) -> Tuple[str, Dict[str, str]]:
    """An FMI 2.0 FMU's (GUID, {variable name: value reference}), without extracting it."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return root.get("guid"), {sv.get("name"): sv.get("valueReference") for sv in root.iter("ScalarVariable")}


def describe3(fmu: Path) -> Tuple[str, Dict[str, str]]:
    """An FMI 3.0 FMU's (instantiation token, {variable name: value reference}), without extracting it."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return root.get("instantiationToken"), {el.get("name"): el.get("valueReference")
                                            for el in root.find("ModelVariables")}


def unpack(fmu: Path, dest: Path) -> Tuple[str, Dict[str, str]]:
    """Extract an FMU; (GUID, {variable name: value reference})."""
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return describe(fmu)


def unpack3(fmu: Path, dest: Path) -> Tuple[str, Dict[str, str]]:
    """Extract an FMI 3.0 FMU; (instantiation token, {variable name: value reference})."""
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return describe3(fmu)


def c_host(tmp_path: Path) -> Path:
    """tests/c_host/host.c compiled for this machine."""
    exe = tmp_path / "host"
    subprocess.run(["cc", "-O2", "-o", str(exe), str(HOST_C), "-ldl"], check=True)
    return exe


def host_rows(stdout: str) -> np.ndarray:
    """The host's printed rows (t, outputs...) without its timing line."""
    return np.array([[float(v) for v in ln.split()] for ln in stdout.splitlines()
                     if not ln.startswith(("ns_", "rss_"))])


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


SSP_TRAJECTORY = textwrap.dedent("""
    import json, sys
    ssp, host, T, comp, var = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4], sys.argv[5]
    h, n = 1e-3, int(round(float(sys.argv[3]) / 1e-3))
    ys = []
    if host == "fmpy":  # as shipped: no parameter_set argument; it records after each step at the step's start
        from fmpy.ssp.simulation import simulate_ssp
        ys = [float(v) for v in simulate_ssp(ssp, stop_time=T, step_size=h)[comp + "." + var]]
    elif host == "ecospy":
        from ecospy import EcosSimulation
        with EcosSimulation(step_size=h, ssp_path=ssp) as sim:
            sim.init()
            for _ in range(n):
                sim.step(1)
                ys.append(sim.get_real(comp + "::" + var))
    else:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimObserver import CosimObserver
        ex = CosimExecution.from_ssp_file(ssp_path=ssp, step_size=int(round(h * 1e9)))
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        idx = {s.name.decode(): s.index for s in ex.slave_infos()}[comp]
        ref = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}[var]
        for _ in range(n):
            assert ex.step()
            ys.append(obs.last_real_values(idx, [ref])[0])
    print("RESULT", json.dumps(ys))
""")
SSP_HOST_MODULES = {"fmpy": "fmpy", "libcosimpy": "libcosimpy.CosimExecution", "ecospy": "ecospy"}


def ssp_host_missing(host: str) -> str:
    """Why an SSP host cannot run here ('' if it can): its package is absent or does not import."""
    import importlib.util

    module = SSP_HOST_MODULES[host]
    if importlib.util.find_spec(module.split(".")[0]) is None:
        return f"the Python package {module} is not installed"
    probe = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True, text=True, timeout=120)
    if probe.returncode != 0:  # e.g. ecospy without the system's libtbb12 (apt-get install libtbb12)
        return f"{module} cannot be imported here: {(probe.stderr.strip().splitlines() or ['?'])[-1]}"
    return ""


def ssp_trajectory(ssp: Path, host: str, stop: float, comp: str, var: str) -> np.ndarray:
    """comp.var after each 1 ms communication step of the SSP, as shipped, in host (a child process)."""
    r = subprocess.run([sys.executable, "-c", SSP_TRAJECTORY, str(ssp), host, str(stop), comp, var],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, (host, r.stderr[-3000:])
    return np.array(json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT"))[7:]))


def omsimulator() -> str:
    """OMSimulator 2.1.3's executable: $IPMC_OMSIMULATOR, on PATH, or where its source build installs it ('' if
    none)."""
    import os
    import shutil

    for cand in (os.environ.get("IPMC_OMSIMULATOR"), shutil.which("OMSimulator"), "/opt/omsimulator/bin/OMSimulator"):
        if cand and Path(cand).is_file():
            return cand
    return ""


def fmusim() -> str:
    """fmusim of modelica/Reference-FMUs (its v0.0.39 source): $IPMC_FMUSIM, on PATH, or /opt/fmusim ('' if none)."""
    import os
    import shutil

    for cand in (os.environ.get("IPMC_FMUSIM"), shutil.which("fmusim"), "/opt/fmusim/fmusim"):
        if cand and Path(cand).is_file():
            return cand
    return ""


def fmu_checker() -> str:
    """The FMU Compliance Checker (modelica-tools/FMUComplianceChecker with FMI Library 2.0.3, built from source):
    $IPMC_FMUCHECK, on PATH as fmuCheck.linux64, or /opt/fmuchecker ('' if none)."""
    import os
    import shutil

    for cand in (os.environ.get("IPMC_FMUCHECK"), shutil.which("fmuCheck.linux64"),
                 "/opt/fmuchecker/fmuCheck.linux64"):
        if cand and Path(cand).is_file():
            return cand
    return ""


OMS_SCRIPT = """oms_setCommandLineOption("--suppressPath=true")
model = oms_importFile("{ssp}")
oms_setResultFile(model, "{csv}", 100)
oms_instantiate(model)
oms_initialize(model)
oms_simulate(model)
oms_terminate(model)
oms_delete(model)
"""


def omsimulator_run(exe: str, ssp: Path, work: Path) -> Tuple[List[str], np.ndarray]:
    """The SSP imported as it is into OMSimulator and simulated (a Lua script sets no parameter, no time).

    Returns the result file's column names (without the model prefix) and its rows.
    """
    import csv

    out = work / "r.csv"
    (work / "run.lua").write_text(OMS_SCRIPT.format(ssp=ssp, csv=out), encoding="utf-8")
    r = subprocess.run([exe, "run.lua"], cwd=work, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0 and "error" not in r.stdout.lower(), r.stdout[-3000:] + r.stderr[-2000:]
    rows = list(csv.reader(out.open()))
    head = [h.strip() for h in rows[0]]
    head = [h if h == "time" else ".".join(h.split(".")[-2:]) for h in head]  # "Model.System.comp.var"
    return head, np.array([[float(v) for v in row] for row in rows[1:]])
