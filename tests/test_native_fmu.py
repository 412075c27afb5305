"""IPMC_native.fmu: the plant as generated C, against IPMC.fmu, in fmpy, libcosim, a C host and Wine.

Every comparison is against the Python FMU (an independent path to the same numbers: the
models package on floats in an embedded interpreter) or against a closed-form limit; every
fault case runs in a child process, so that a crash fails one test, not the run.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import struct
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hosts import c_host, host_rows, libcosim_last, run_c_host, unpack

from ipmc_fmu.controller.cosim.fmu_instance import FMUError, FMUInstance
from ipmc_fmu.models.parameters import IPMCParams

ROOT = Path(__file__).resolve().parent.parent
V_STEP = 0.1714
OUTS = ("i", "y_tip", "slope_tip", "y_profile[3]", "y_profile[10]", "v_shunt", "V_applied", "v_C", "R_s", "C",
        "V_s", "y_qs")
WINE = Path("/usr/lib/wine/wine64")
MINGW = "x86_64-w64-mingw32-gcc"


@pytest.fixture(scope="module")
def native(fmu_dir) -> Path:
    return fmu_dir / "IPMC_native.fmu"


def _pair(ipmc_fmu, native, name, start=None):
    a, b = FMUInstance(ipmc_fmu, f"py-{name}"), FMUInstance(native, f"c-{name}")
    for s in (a, b):
        s.initialize(start_values=dict(start or {}))
    return a, b


def _drive(slave: FMUInstance, voltages, dt: float, names=OUTS) -> np.ndarray:
    vin, vout = slave.vr(["V"]), slave.vr(names)
    out = np.empty((len(voltages), len(names)))
    for k, V in enumerate(voltages):
        slave.set_real_vr(vin, [float(V)])
        slave.step(dt)
        out[k] = slave.get_real_vr(vout)
    return out


def _close(*slaves):
    for s in slaves:
        s.close()


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """Largest deviation of each output relative to that output's largest magnitude."""
    scale = np.maximum(np.max(np.abs(b), axis=0), 1e-300)
    return float(np.max(np.abs(a - b) / scale))


def _md(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


# ---- the package ----


def test_same_interface_as_ipmc_fmu_and_validates(ipmc_fmu, native):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(native)) == []
    py, c = _md(ipmc_fmu), _md(native)
    assert c.find("CoSimulation").get("modelIdentifier") == "IPMC_native"
    assert c.get("guid") != py.get("guid")

    def canonical(el):
        for e in el.iter():
            e.text, e.tail = (e.text or "").strip() or None, None
        return ET.tostring(el)

    def table(root):
        return [canonical(sv) for sv in root.iter("ScalarVariable")]

    n = len(table(py))
    assert table(c)[:n] == table(py)  # names, vrs, causality, variability, units, starts, min/max, descriptions
    extra = [sv.get("name") for sv in c.iter("ScalarVariable")][n:]  # and its Model Exchange states
    assert extra == [f"{p}x.{s}{q}" for p, q in (("", ""), ("der(", ")")) for s in
                     ("q", "m_r", "m_c", "w", "eta", "eta_dot")]
    units_c = {u.get("name"): canonical(u) for u in c.find("UnitDefinitions")}
    assert all(units_c[u.get("name")] == canonical(u) for u in py.find("UnitDefinitions"))  # and the states' units
    assert canonical(c.find("ModelStructure/Outputs")) == canonical(py.find("ModelStructure/Outputs"))
    ders = [int(u.get("index")) for u in c.find("ModelStructure/Derivatives")]
    assert ders == list(range(n + 7, n + 13))  # der(x.q) .. der(x.eta_dot), 1-based
    initial = [int(u.get("index")) for u in c.find("ModelStructure/InitialUnknowns")]
    assert initial == [int(u.get("index")) for u in py.find("ModelStructure/InitialUnknowns")] + ders
    with zipfile.ZipFile(native) as z:
        names = set(z.namelist())
        doc = z.read("documentation/index.html").decode()
        build = ET.fromstring(z.read("sources/buildDescription.xml"))
    assert {"binaries/linux64/IPMC_native.so", "sources/fmi2_front.c", "sources/ipmc_backend.c",
            "sources/ipmcn_model.c", "sources/ipmcn_vars.h", "sources/fmi2_vars.h", "sources/fmi2Functions.h"} <= names
    assert not any(n.startswith("resources/") for n in names)  # no Python inside
    assert [f.get("name") for f in build.iter("SourceFile")] == ["fmi2_front.c", "ipmc_backend.c", "ipmcn_model.c",
                                                                 "ipmcn_setup.c"]
    assert "No Python" in doc and "(3.19)" in doc and "V_max" in doc


def test_the_front_and_back_end_have_no_physics_and_the_model_c_is_not_committed():
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    assert not [f for f in tracked if f.startswith("ipmcn_") or "/ipmcn_" in f]
    for path in ("c/front/fmi2_front.c", "c/native/ipmc_backend.c"):
        code = (ROOT / "fmu_src" / path).read_text()
        for formula in ("tanh", "exp(", "sqrt(", "r_0", "C_0", "beta"):  # the model's operations: generated C
            assert formula not in code, (path, formula)


def test_linux_binary_needs_only_libc_and_libm(native, tmp_path):
    with zipfile.ZipFile(native) as z:
        z.extract("binaries/linux64/IPMC_native.so", tmp_path)
    so = tmp_path / "binaries/linux64/IPMC_native.so"
    dyn = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True, check=True).stdout
    needed = sorted(ln.split("[")[1].rstrip("]") for ln in dyn.splitlines() if "(NEEDED)" in ln)
    assert needed == ["libc.so.6", "libm.so.6"]
    syms = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True).stdout
    exported = {ln.split()[-1] for ln in syms.splitlines() if ln.split()[-2] == "T"}
    assert "fmi2DoStep" in exported and all(s.startswith("fmi2") for s in exported)  # no ipmcn_* leaks out


def _skip_without_mingw():
    if shutil.which(MINGW) is None:
        print(f"SKIP reason: {MINGW} is not installed (apt-get install gcc-mingw-w64-x86-64)")
        pytest.skip(f"{MINGW} is not installed (apt-get install gcc-mingw-w64-x86-64)")


def test_windows_dll_imports_only_system_dlls_and_exports_undecorated_names(native, tmp_path):
    _skip_without_mingw()
    with zipfile.ZipFile(native) as z:
        z.extract("binaries/win64/IPMC_native.dll", tmp_path)
    dump = subprocess.run(["x86_64-w64-mingw32-objdump", "-p", str(tmp_path / "binaries/win64/IPMC_native.dll")],
                          capture_output=True, text=True, check=True).stdout
    dlls = sorted({ln.split(":")[1].strip().lower() for ln in dump.splitlines() if "DLL Name:" in ln})
    assert dlls == ["kernel32.dll", "msvcrt.dll"]
    exports = dump.split("[Ordinal/Name Pointer] Table")[1]
    names = {ln.split()[-1] for ln in exports.splitlines() if ln.strip().startswith("[")}
    assert {"fmi2Instantiate", "fmi2DoStep", "fmi2GetReal", "fmi2SerializeFMUstate"} <= names
    assert not any("@" in n or n.startswith("_") for n in names)


# ---- the same numbers as IPMC.fmu ----

TOL = 1e-9


@pytest.mark.parametrize("spec", [1, 2, 3])
@pytest.mark.parametrize("R_series", [0.0, 10.0])
def test_step_and_thesis_sine_agree_with_ipmc_fmu(ipmc_fmu, native, spec, R_series):
    a, b = _pair(ipmc_fmu, native, f"s{spec}{R_series}", {"specimen": spec, "R_series": R_series})
    dt = 1e-3
    step = np.full(2000, V_STEP)
    sine = 0.150 * np.sin(2 * math.pi * 0.6 * (np.arange(2000) + 2000) * dt)  # 150 mV, 0.6 Hz (Figs. 26-27)
    V = np.r_[step, sine]
    ya, yb = _drive(a, V, dt), _drive(b, V, dt)
    _close(a, b)
    assert _rel(yb, ya) < TOL
    assert np.max(np.abs(ya[:, 1])) > 1e-6  # the runs really moved


def test_random_piecewise_constant_voltages_and_every_step_size(ipmc_fmu, native):
    rng = np.random.default_rng(7)
    for dt, n in ((1e-5, 3000), (1e-4, 2000), (1e-3, 2000), (1e-2, 400), (0.1, 60), (1.0, 20)):
        V = np.repeat(rng.uniform(-0.6, 0.6, max(1, n // 50)), 50)[:n]
        start = {"specimen": int(rng.integers(1, 4)), "R_series": float(rng.choice([0.0, 10.0]))}
        a, b = _pair(ipmc_fmu, native, f"dt{dt}", start)
        ya, yb = _drive(a, V, dt), _drive(b, V, dt)
        _close(a, b)
        assert _rel(yb, ya) < TOL, (dt, start)


@pytest.mark.parametrize("variant", [1, 2, 3, 4, 5])
def test_every_tip_model_variant_agrees_with_ipmc_fmu(ipmc_fmu, native, variant):
    a, b = _pair(ipmc_fmu, native, f"v{variant}", {"variant": variant, "specimen": 1 + variant % 3})
    V = np.r_[np.zeros(20), np.full(800, V_STEP), np.full(400, -0.1)]
    ya, yb = _drive(a, V, 1e-2), _drive(b, V, 1e-2)
    _close(a, b)
    assert _rel(yb, ya) < TOL
    assert np.max(np.abs(ya[:, 1])) > 1e-5


def test_long_steps_agree_and_a_1e7_s_step_is_bounded(ipmc_fmu, native):
    a, b = _pair(ipmc_fmu, native, "long", {"V": V_STEP})
    for dt in (10.0, 60.0, 1e3):
        ya, yb = _drive(a, [V_STEP], dt), _drive(b, [V_STEP], dt)
        assert _rel(yb, ya) < TOL, dt
    _close(a, b)
    from timing import fastest, timed

    def trial():
        s = FMUInstance(native, "huge")
        s.initialize(start_values={"V": V_STEP})
        elapsed, _ = timed(lambda: s.step(1e7))
        out = s.get(["y_tip"])[0]
        s.close()
        return elapsed, out

    elapsed, y = fastest(trial)
    assert elapsed < 0.010, elapsed
    assert y == pytest.approx(4.5e-3, rel=1e-6)  # the settled thesis value (section 5.5)


# ---- FMU state, reset, instances ----


def test_state_restore_is_bit_exact_and_serialises(native):
    s = FMUInstance(native, "state")
    s.initialize(start_values={"V": V_STEP, "variant": 2})
    _drive(s, [V_STEP] * 300, 1e-3)
    state = s.get_state()
    a = _drive(s, [-0.3] * 200, 1e-3)
    s.set_state(state)
    b = _drive(s, [-0.3] * 200, 1e-3)
    blob = s.serialize(state)
    _drive(s, [1.0] * 50, 1e-3)
    s.set_state(s.deserialize(blob, state[1]))
    c = _drive(s, [-0.3] * 200, 1e-3)
    s.close()
    assert np.array_equal(a, b) and np.array_equal(a, c)


def _fnv1a(data: bytes) -> int:
    h = 1469598103934665603
    for byte in data:
        h = ((h ^ byte) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def test_serialised_state_is_validated_and_a_refused_one_changes_nothing(native):
    s, twin = FMUInstance(native, "ser"), FMUInstance(native, "twin")
    for x in (s, twin):
        x.initialize(start_values={"V": V_STEP})
        _drive(x, [V_STEP] * 100, 1e-3)
    good = s.serialize(s.get_state())
    assert good[:7] == b"IPMCNST" and good[7] == 1
    payload = bytearray(good[12:-8])
    for k in range(56, len(payload) - 7, 8):  # past the integer header: parameters, states, times
        payload[k:k + 8] = struct.pack("<d", float("nan"))
    def reseal(body: bytes) -> bytes:  # a correct checksum over wrong values: the value checks must catch them
        head = good[:12] + body
        return head + struct.pack("<Q", _fnv1a(head))

    resealed = reseal(bytes(payload))
    from ipmc_fmu.fmu_src.build.plant_codegen import PARAM_NAMES

    n = len(PARAM_NAMES)
    p_at = (32 + n + 7) // 8 * 8 + 8 * n  # State: 8 int32, the n set-flags, then pset[n], p[n], x[6]
    x_at = p_at + 8 * n
    huge, negative = bytearray(good[12:-8]), bytearray(good[12:-8])
    huge[x_at:x_at + 8] = struct.pack("<d", 1e300)  # the charge q
    r_p = p_at + 8 * PARAM_NAMES.index("R_p")
    assert struct.unpack("<d", negative[r_p:r_p + 8])[0] == pytest.approx(IPMCParams().R_p)  # the layout is right
    negative[r_p:r_p + 8] = struct.pack("<d", -5.0)
    flipped = bytearray(good)
    flipped[20] ^= 0x01
    bad = {"short": good[:-1], "long": good + b"\0", "tag": b"XPMCNST" + good[7:],
           "version": good[:7] + b"\x02" + good[8:],
           "checksum": bytes(flipped), "nan": resealed, "state 1e300": reseal(bytes(huge)),
           "R_p < 0": reseal(bytes(negative))}
    for what, blob in bad.items():
        with pytest.raises(FMUError) as err:
            s.deserialize(blob, 0.1)
        assert err.value.status == 3 and err.value.messages, what
    with pytest.raises(FMUError, match="NULL"):
        s._call("fmi2SetFMUstate", s.fmu.setFMUstate, None)
    assert np.array_equal(_drive(s, [0.2] * 100, 1e-3), _drive(twin, [0.2] * 100, 1e-3))
    _close(s, twin)


@pytest.mark.slow  # ~3-6 s: the full suite's
def test_reset_and_fifty_independent_instances(native):
    s = FMUInstance(native, "reset")
    s.initialize(start_values={"specimen": 2})
    first = _drive(s, [0.2] * 200, 1e-3)
    s.reset()
    s.initialize(start_values={"specimen": 2})
    assert np.array_equal(first, _drive(s, [0.2] * 200, 1e-3))
    s.close()
    rng = np.random.default_rng(3)
    starts = [{"specimen": int(rng.integers(1, 4)), "r_0": float(rng.uniform(60, 120)),
               "R_series": float(rng.choice([0.0, 10.0]))} for _ in range(50)]
    volts = [0.05 + 0.01 * k for k in range(50)]
    alone = []
    for k, st in enumerate(starts):  # each on its own
        x = FMUInstance(native, f"alone{k}")
        x.initialize(start_values=st)
        alone.append(_drive(x, [volts[k]] * 100, 1e-3, ("i", "y_tip")))
        x.close()
    many = [FMUInstance(native, f"many{k}") for k in range(50)]
    for x, st in zip(many, starts, strict=True):
        x.initialize(start_values=st)
    outs = [np.empty((100, 2)) for _ in many]
    for n in range(100):  # interleaved in one process
        for k, x in enumerate(many):
            outs[k][n] = _drive(x, [volts[k]], 1e-3, ("i", "y_tip"))[0]
    _close(*many)
    assert all(np.array_equal(a, b) for a, b in zip(alone, outs, strict=True))
    assert len({round(o[-1, 1], 15) for o in outs}) == 50


# ---- bad input and bad calls: each in a child process, the same outcome as IPMC.fmu ----

CHILD = textwrap.dedent("""
    import json, math, sys
    sys.path.insert(0, {root!r})
    from ipmc_fmu.controller.cosim.fmu_instance import FMUError, FMUInstance
    fmu = {fmu!r}
    out = {{}}
    def attempt(key, fn):
        try:
            fn()
            out[key] = [0, ""]
        except FMUError as err:
            out[key] = [err.status, " | ".join(err.messages)]
    {body}
    print("RESULT", json.dumps(out))
""")


def child(fmu: Path, body: str) -> dict:
    code = CHILD.format(root=str(ROOT), fmu=str(fmu), body=textwrap.dedent(body))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"child crashed ({r.returncode}): {r.stderr[-3000:]}"
    return json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT"))[7:])


BAD_CALLS = """
s = FMUInstance(fmu, "bad")
attempt("step_before_init", lambda: s.step(1e-3))
attempt("init_range", lambda: s.initialize(start_values={"R_p": -1.0}))
s.reset()
s.initialize(start_values={"V_max": 1.0})
attempt("nan", lambda: s.set({"V": float("nan")}))
attempt("inf", lambda: s.set({"V": float("inf")}))
s.set({"V": 3.0})
s.step(1e-3)
s.step(1e-3)
out["clamped"] = s.get(["V_applied"])
out["warnings"] = sum("exceeds V_max" in m for m in s.messages(1))
attempt("time_gap", lambda: s.step(1e-3, t=5.0))
s.fmu.terminate()
attempt("step_after_terminate", lambda: s.step(1e-3))
s.fmu.freeInstance()
"""


def test_bad_calls_give_errors_like_the_python_fmu(ipmc_fmu, native):
    c = child(native, BAD_CALLS)
    assert c["step_before_init"][0] == 3 and "before the FMU was initialised" in c["step_before_init"][1]
    assert c["init_range"][0] == 3
    assert "R_p = -1.0 Ohm is outside the allowed range [1e-06, 1e+12]" in c["init_range"][1]
    assert c["nan"][0] == 3 and "not finite" in c["nan"][1] and c["inf"][0] == 3
    assert c["clamped"] == [1.0] and c["warnings"] == 1
    assert c["time_gap"][0] == 3 and "does not continue" in c["time_gap"][1]
    assert c["step_after_terminate"][0] == 3
    py = child(ipmc_fmu, BAD_CALLS.replace('attempt("time_gap"', '#').replace('attempt("step_after_terminate"', '#'))
    for key in ("step_before_init", "init_range", "nan", "inf"):  # the same status and message as IPMC.fmu
        assert py[key][0] == c[key][0] == 3, key
    assert py["init_range"][1].endswith(c["init_range"][1].split("failed: ")[-1])
    assert py["clamped"] == c["clamped"] and py["warnings"] == c["warnings"]


RAW = """
import ctypes, zipfile, tempfile, xml.etree.ElementTree as ET
d = tempfile.mkdtemp()
zipfile.ZipFile(fmu).extractall(d)
guid = ET.parse(d + "/modelDescription.xml").getroot().get("guid")
lib = ctypes.CDLL(d + "/binaries/linux64/IPMC_native.so")
lib.fmi2Instantiate.restype = ctypes.c_void_p
lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p,
                                ctypes.c_int, ctypes.c_int]
for f in ("fmi2DoStep", "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode",
          "fmi2FreeInstance", "fmi2GetReal", "fmi2SetReal"):
    getattr(lib, f).argtypes = None
LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
logged = []
keep = LOGGER(lambda env, name, status, cat, text: logged.append((status, text.decode())))
with_logger = (ctypes.c_void_p * 5)(ctypes.cast(keep, ctypes.c_void_p).value, None, None, None, None)
out["wrong_guid"] = lib.fmi2Instantiate(b"x", 1, b"{nope}", b"file:///nowhere", with_logger, 0, 0) is None
out["wrong_guid_log"] = logged
cb = (ctypes.c_void_p * 5)()  # logger, allocate, free, stepFinished, environment: all NULL
c = lib.fmi2Instantiate(b"x", 1, guid.encode(), None, cb, 0, 0)  # no resources needed, no logger
out["null_logger_instance"] = c is not None
c = ctypes.c_void_p(c)
lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
out["step_uninitialised"] = lib.fmi2DoStep(c, 0.0, 1e-3, 1)  # an error, logged to nobody
lib.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_double, ctypes.c_int,
                                    ctypes.c_double]
lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0)
lib.fmi2EnterInitializationMode.argtypes = [ctypes.c_void_p]
lib.fmi2ExitInitializationMode.argtypes = [ctypes.c_void_p]
out["enter"] = lib.fmi2EnterInitializationMode(c)
out["exit"] = lib.fmi2ExitInitializationMode(c)
out["exit_twice"] = lib.fmi2ExitInitializationMode(c)
out["step"] = lib.fmi2DoStep(c, 0.0, 1e-3, 1)
out["step_nan"] = lib.fmi2DoStep(c, 1e-3, float("nan"), 1)
out["step_negative"] = lib.fmi2DoStep(c, 1e-3, -1.0, 1)
lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
lib.fmi2FreeInstance(c)
lib.fmi2FreeInstance(c)  # a second free: detected while the memory is not reused
out["survived"] = True
"""


def test_wrong_guid_null_logger_and_double_free(native):
    c = child(native, RAW)
    assert c["wrong_guid"] is True and c["null_logger_instance"] is True
    assert c["wrong_guid_log"][0][0] == 3 and "GUID {nope} does not match" in c["wrong_guid_log"][0][1]
    assert c["step_uninitialised"] == 3 and (c["enter"], c["exit"]) == (0, 0)
    assert c["exit_twice"] == 3 and c["step"] == 0 and c["step_nan"] == 3 and c["step_negative"] == 3
    assert c["survived"] is True


# ---- hosts ----


def test_fmpy_simulate_fmu_same_as_ipmc_fmu(ipmc_fmu, native):
    from fmpy import simulate_fmu

    kw = dict(stop_time=4.0, output_interval=1e-3, start_values={"V": V_STEP})
    a, b = simulate_fmu(str(native), **kw), simulate_fmu(str(ipmc_fmu), **kw)
    for name in ("i", "y_tip", "slope_tip", "y_profile[5]"):
        assert np.max(np.abs(a[name] - b[name])) <= TOL * np.max(np.abs(b[name])), name


def test_fmpy_command_line_simulate(native, tmp_path):
    out = tmp_path / "out.csv"
    fmpy_cli = Path(sys.executable).parent / "fmpy"
    r = subprocess.run([str(fmpy_cli), "simulate", str(native), "--start-values", "V", str(V_STEP),
                        "--output-file", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert data["y_tip"][-1] == pytest.approx(4.5e-3, rel=1e-3)


def _reference(ipmc_fmu, n: int) -> np.ndarray:
    s = FMUInstance(ipmc_fmu, "ref")
    s.initialize()
    out = _drive(s, [V_STEP] * n, 1e-3, ("i", "y_tip"))
    s.close()
    return out


def test_c_host_and_libcosim_give_the_same_numbers(ipmc_fmu, native, tmp_path):
    guid, vrs = unpack(native, tmp_path / "fmu")
    rows = run_c_host(c_host(tmp_path), tmp_path / "fmu", "IPMC_native", guid, vrs["V"], V_STEP, 1e-3, 2000,
                      [vrs["i"], vrs["y_tip"]])
    ref = _reference(ipmc_fmu, 2000)
    assert np.allclose(rows[:, 1:], ref[199::200], rtol=TOL, atol=0)
    last = libcosim_last(native, vrs["V"], V_STEP, [vrs["i"], vrs["y_tip"]], 2.0)
    assert tuple(last) == pytest.approx(tuple(ref[-1]), rel=TOL)


@pytest.mark.slow
def test_windows_build_under_wine_gives_the_linux_numbers(native, tmp_path):
    _skip_without_mingw()
    if not WINE.exists():
        print("SKIP reason: wine64 is not installed (apt-get install wine64)")
        pytest.skip("wine64 is not installed (apt-get install wine64)")
    exe_win, exe = tmp_path / "host.exe", tmp_path / "host"
    subprocess.run([MINGW, "-O2", "-o", str(exe_win), str(ROOT / "tests/c_host/host.c")], check=True)
    subprocess.run(["cc", "-O2", "-o", str(exe), str(ROOT / "tests/c_host/host.c"), "-ldl"], check=True)
    guid, vrs = unpack(native, tmp_path / "fmu")
    args = [guid, vrs["V"], str(V_STEP), "0.001", "3000", vrs["i"], vrs["y_tip"], vrs["y_profile[7]"]]
    linux = subprocess.run([str(exe), str(tmp_path / "fmu"), "IPMC_native", *args], capture_output=True, text=True,
                           check=True, timeout=120)
    win_dir = "Z:" + str(tmp_path / "fmu").replace("/", "\\")
    env = {**os.environ, "WINEDEBUG": "-all", "WINEPREFIX": str(tmp_path / "wineprefix")}
    r = subprocess.run([str(WINE), str(exe_win), win_dir, "IPMC_native", *args], capture_output=True, text=True,
                       env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    a, b = host_rows(r.stdout), host_rows(linux.stdout)
    assert a.shape == b.shape == (10, 4)
    assert np.allclose(a, b, rtol=1e-12, atol=0)


# ---- the closed loop on native code ----


def test_closed_loop_on_the_native_plant(fmu_dir):
    from ipmc_fmu.controller.experiments import closed_loop

    kw = dict(scenario="sine", duration=3.0, progress=False)
    # a continuous control law: the loop on either plant is the same trajectory
    py = closed_loop.run(fmu_dir, controller="pid", **kw)
    c = closed_loop.run(fmu_dir, controller="pid", plant="native", **kw)
    assert c.summary["plant"] == "native" and c.summary["completed"]
    assert _rel(c.columns["y_tip"][:, None], py.columns["y_tip"][:, None]) < TOL
    mpc = closed_loop.run(fmu_dir, controller="mpc", plant="native", **kw)
    assert mpc.summary["completed"] and mpc.summary["rms_error_m"] < 6e-6


@pytest.mark.slow
def test_the_nominal_sine_under_mpc_tracks_the_same_on_both_plants(fmu_dir):
    """The 20 s nominal sine (ideal instruments, docs/model.md N5): the MPC loops on IPMC.fmu and IPMC_native.fmu
    agree to 0.1 um in RMS error and sample by sample; the realistic bench's 16-bit DAC is what would split them."""
    from ipmc_fmu.controller.experiments import closed_loop

    runs = [closed_loop.run(fmu_dir, controller="mpc", scenario="sine", duration=20.0, plant=plant, progress=False)
            for plant in ("python", "native")]
    py, c = (r.summary for r in runs)
    assert py["completed"] and c["completed"] and py["rms_error_m"] < 6e-6
    assert abs(py["rms_error_m"] - c["rms_error_m"]) < 0.1e-6, (py["rms_error_m"], c["rms_error_m"])
    assert np.max(np.abs(runs[0].columns["y_tip"] - runs[1].columns["y_tip"])) < 0.1e-6
