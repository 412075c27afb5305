"""Where hosts put the FMU: '%' and spaces in paths (percent-encoded URIs) work; a bad resourceLocation, a
missing resources/ folder or a wrong GUID give NULL with a logged message; a NULL logger is tolerated.
Non-ASCII paths work in a host left in the C locale too (an ASCII alias made by the Python back end).
Each case runs in a child process (the C host, or ctypes), so that a crash fails one test."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import urllib.parse

import pytest
from hosts import c_host, unpack

KINDS = {"IPMC": ("V", "0.1714", "y_tip"), "LaserSensor": ("y", "0.001", "y_meas"),
         "VoltageDriver": ("V_cmd", "0.5", "V")}


def _host(exe, folder, kind, guid, vrs, uri=None):
    inp, value, out = KINDS[kind]
    env = {"PATH": "/usr/bin:/bin", **({"HOST_RESOURCE_URI": uri} if uri is not None else {})}
    return subprocess.run([str(exe), str(folder), kind, guid, vrs[inp], value, "0.001", "20", vrs[out]],
                          capture_output=True, text=True, env=env, timeout=120)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_non_ascii_and_percent_paths_work_bad_locations_give_null(fmu_dir, tmp_path, kind):
    exe = c_host(tmp_path)
    for folder_name in ("100%done", "a b+c"):
        folder = tmp_path / folder_name / "fmu"
        guid, vrs = unpack(fmu_dir / f"{kind}.fmu", folder)
        uri = "file://" + urllib.parse.quote(str(folder / "resources"))  # as RFC 3986 hosts (fmpy) spell it
        r = _host(exe, folder, kind, guid, vrs, uri)
        assert r.returncode == 0, (folder_name, r.returncode, r.stderr[-2000:])
    # non-ASCII folders in a host left in the C locale (no LANG: the embedded Python's file system encoding is
    # ASCII): the Python back end hands Python an ASCII alias; the numbers are those of a plain folder
    rows = {}
    for folder_name in ("répertoire", "100%done é", "plain-ascii"):
        folder = tmp_path / folder_name / "fmu"
        guid, vrs = unpack(fmu_dir / f"{kind}.fmu", folder)
        r = _host(exe, folder, kind, guid, vrs, "file://" + urllib.parse.quote(str(folder / "resources")))
        assert r.returncode == 0, (folder_name, r.returncode, r.stderr[-2000:])
        rows[folder_name] = [ln for ln in r.stdout.splitlines() if not ln.startswith("ns_")]
    assert rows["répertoire"] == rows["plain-ascii"] == rows["100%done é"]
    folder = tmp_path / "plain" / "fmu"
    guid, vrs = unpack(fmu_dir / f"{kind}.fmu", folder)
    bad = {"NULL": "NULL", "empty": "", "not a file URI": "http://example.invalid/resources",
           "missing folder": "file:///nonexistent-ipmc-folder/resources"}
    for what, uri in bad.items():
        r = _host(exe, folder, kind, guid, vrs, uri)
        assert r.returncode == 4 and "instantiate failed" in r.stderr, (what, r.returncode, r.stderr[-2000:])
        assert "resourceLocation" in r.stderr or "resources folder" in r.stderr, (what, r.stderr)
    r = _host(exe, folder, kind, "{00000000-0000-0000-0000-000000000000}", vrs)
    assert r.returncode == 4 and "does not match" in r.stderr, r.stderr[-2000:]
    shutil.rmtree(folder / "resources")
    r = _host(exe, folder, kind, guid, vrs)
    assert r.returncode == 4 and "does not exist" in r.stderr, r.stderr[-2000:]


NULL_LOGGER = textwrap.dedent("""
    import ctypes, json, sys, zipfile, tempfile, xml.etree.ElementTree as ET
    d = tempfile.mkdtemp()
    zipfile.ZipFile({fmu!r}).extractall(d)
    root = ET.parse(d + "/modelDescription.xml").getroot()
    vr = {{sv.get("name"): int(sv.get("valueReference")) for sv in root.iter("ScalarVariable")}}
    lib = ctypes.CDLL(d + "/binaries/linux64/{kind}.so")
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p,
                                    ctypes.c_int, ctypes.c_int]
    cb = (ctypes.c_void_p * 5)()  # logger, allocateMemory, freeMemory, stepFinished, environment: all NULL
    c = lib.fmi2Instantiate(b"x", 1, root.get("guid").encode(), ("file://" + d + "/resources").encode(), cb, 0, 0)
    out = {{"instance": c is not None}}
    c = ctypes.c_void_p(c)
    for f in ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2FreeInstance"):
        getattr(lib, f).argtypes = [ctypes.c_void_p]
    lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    lib.fmi2SetReal.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                                ctypes.POINTER(ctypes.c_double)]
    out["enter"] = lib.fmi2EnterInitializationMode(c)
    out["exit"] = lib.fmi2ExitInitializationMode(c)
    out["step"] = lib.fmi2DoStep(c, 0.0, 1e-3, 1)
    bad = (ctypes.c_double * 1)(float("nan"))
    out["nan"] = lib.fmi2SetReal(c, (ctypes.c_uint * 1)(vr[{inp!r}]), 1, bad)  # an error, logged to nobody
    out["step_again"] = lib.fmi2DoStep(c, 1e-3, 1e-3, 1)
    lib.fmi2FreeInstance(c)
    lib.fmi2FreeInstance(c)  # a second free: detected while the memory is not reused
    out["after_free"] = lib.fmi2DoStep(c, 2e-3, 1e-3, 1)
    print("RESULT", json.dumps(out))
""")


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_null_logger_is_tolerated(fmu_dir, kind):
    code = NULL_LOGGER.format(fmu=str(fmu_dir / f"{kind}.fmu"), kind=kind, inp=KINDS[kind][0])
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": ""})
    assert r.returncode == 0, (r.returncode, r.stderr[-3000:])
    out = json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT"))[7:])
    assert out == {"instance": True, "enter": 0, "exit": 0, "step": 0, "nan": 3, "step_again": 0, "after_free": 3}, out


@pytest.mark.parametrize("kind", sorted(KINDS) + ["IPMC_native"])
def test_model_exchange_is_refused_and_any_instance_name_works(fmu_dir, tmp_path, kind):
    """fmuType Model Exchange where not offered (or any other value): NULL with a message; a NULL or non-UTF-8
    instanceName: the FMU runs (pythonfmu threw std::logic_error on NULL, a SIGABRT of the host)."""
    exe = c_host(tmp_path)
    ident = "IPMC_native" if kind == "IPMC_native" else kind
    folder = tmp_path / "fmu"
    guid, vrs = unpack(fmu_dir / f"{ident}.fmu", folder)
    inp, value, out = KINDS["IPMC" if kind == "IPMC_native" else kind]

    def host(**env):
        return subprocess.run([str(exe), str(folder), ident, guid, vrs[inp], value, "0.001", "20", vrs[out]],
                              capture_output=True, text=True, errors="replace", timeout=120,
                              env={"PATH": "/usr/bin:/bin", **env})

    reference = host()
    assert reference.returncode == 0, reference.stderr[-2000:]
    # IPMC_native offers Model Exchange too (tests/test_model_exchange.py): only an unknown fmuType is refused
    for fmu_type in ("7",) if kind == "IPMC_native" else ("0", "7"):
        r = host(HOST_FMU_TYPE=fmu_type)
        assert r.returncode == 4 and "instantiate failed" in r.stderr, (fmu_type, r.returncode, r.stderr[-2000:])
        expected = ("is neither fmi2ModelExchange (0) nor fmi2CoSimulation (1)" if kind == "IPMC_native" else
                    f"co-simulation only (fmuType = {fmu_type})")
        assert expected in r.stderr, r.stderr[-2000:]
    for name in ("NULL", "BAD"):
        r = host(HOST_INSTANCE_NAME=name)
        assert r.returncode == 0, (name, r.returncode, r.stderr[-2000:])
        assert r.stdout == reference.stdout or [ln for ln in r.stdout.splitlines() if not ln.startswith("ns_")] == \
            [ln for ln in reference.stdout.splitlines() if not ln.startswith("ns_")]


FREE_STATE = textwrap.dedent("""
    import sys
    from ipmc_fmu.controller.cosim.fmu_instance import FMUInstance
    s = FMUInstance(sys.argv[1], "state")
    s.initialize()
    state = s.get_state()
    s.free_state(state)
    print("RESULT", state[0].value is None)  # (the ctypes pointer, the master-side time)
    s.close()
""")


@pytest.mark.parametrize("kind", sorted(KINDS) + ["IPMC_native"])
def test_free_fmu_state_sets_the_pointer_to_null(fmu_dir, kind):
    ident = "IPMC_native" if kind == "IPMC_native" else kind
    r = subprocess.run([sys.executable, "-c", FREE_STATE, str(fmu_dir / f"{ident}.fmu")], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "RESULT True" in r.stdout, r.stdout


MANY = textwrap.dedent("""
    import glob, os, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    fmu, folder = sys.argv[1], sys.argv[2]
    md = read_model_description(fmu)
    where = extract(fmu, unzipdir=folder)
    before = len(sys.path)
    for k in range(200):
        s = FMU2Slave(guid=md.guid, unzipDirectory=where, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="i%d" % k)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        s.doStep(0.0, 1e-3)
        s.terminate()
        s.freeInstance()
    aliases = [p for d in glob.glob(os.path.join(os.environ["TMPDIR"], "ipmc-fmu-*")) for p in os.listdir(d)]
    print("RESULT", len(sys.path) - before, len(aliases))
""")


@pytest.mark.slow  # ~3-6 s: the full suite's
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_two_hundred_instances_from_a_non_ascii_folder_reuse_one_alias_and_one_path_entry(fmu_dir, tmp_path, kind):
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    r = subprocess.run([sys.executable, "-c", MANY, str(fmu_dir / f"{kind}.fmu"), str(tmp_path / "dossier é")],
                       capture_output=True, text=True, timeout=600, env={**os.environ, "TMPDIR": str(tmpdir)})
    assert r.returncode == 0, r.stderr[-3000:]
    grown, aliases = (int(v) for v in next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")).split()[1:])
    assert grown <= 1 and aliases == 1, (grown, aliases)
