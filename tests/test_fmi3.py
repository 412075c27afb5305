"""IPMC3.fmu: the native plant as an FMI 3.0 FMU, against IPMC_native.fmu (FMI 2.0, the same C); its Model
Exchange interface is tested in test_model_exchange.py."""
from __future__ import annotations

import contextlib
import math
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from ipmc_fmu.models.mechanical import N_PROFILE


def _vrs(path) -> dict:
    return {v.name: v.valueReference for v in read_model_description(str(path)).modelVariables}


def _run(path, fmi3: bool, steps: int, h: float, params: dict) -> np.ndarray:
    """y_tip, i, v_shunt and the profile after each step of a 1.5 V, 0.6 Hz sine (and, FMI 3.0, the time)."""
    md = read_model_description(str(path))
    vr = _vrs(path)
    where = extract(str(path))
    cls = FMU3Slave if fmi3 else FMU2Slave
    s = cls(guid=md.guid, unzipDirectory=where, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
    set_real = s.setFloat64 if fmi3 else s.setReal
    try:
        s.instantiate()
        if fmi3:
            s.enterInitializationMode(startTime=0.0)
        else:
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
        set_real([vr[k] for k in params], list(params.values()))
        s.exitInitializationMode()
        out = []
        for k in range(steps):
            set_real([vr["V"]], [1.5 * math.sin(2 * math.pi * 0.6 * k * h)])
            s.doStep(k * h, h)
            if fmi3:
                out.append(s.getFloat64([vr["y_tip"], vr["i"], vr["v_shunt"], vr["y_profile"], vr["time"]],
                                        nValues=4 + N_PROFILE))
            else:
                refs = [vr["y_tip"], vr["i"], vr["v_shunt"]] + [vr[f"y_profile[{j}]"] for j in range(1, N_PROFILE + 1)]
                out.append(s.getReal(refs))
        s.terminate()
        s.freeInstance()
    finally:
        shutil.rmtree(where, ignore_errors=True)
    return np.array(out)


def test_ipmc3_validates_and_declares_the_profile_as_arrays(fmu_dir):
    from fmpy.validation import validate_fmu

    path = fmu_dir / "IPMC3.fmu"
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.fmiVersion == "3.0" and md.coSimulation.modelIdentifier == "IPMC3"
    by_name = {v.name: v for v in md.modelVariables}
    assert by_name["time"].causality == "independent"
    assert [int(d.start) for d in by_name["y_profile"].dimensions] == [N_PROFILE]
    assert by_name["y_profile"].causality == "output" and by_name["y_profile"].unit == "m"
    assert by_name["V"].unit == "V" and by_name["i"].unit == "A" and by_name["y_tip"].unit == "m"
    native = {v.name: v for v in read_model_description(str(fmu_dir / "IPMC_native.fmu")).modelVariables}
    for name, v in native.items():  # every scalar keeps its value reference, causality and start
        if "[" not in name and not name.startswith("der(x."):  # FMI 3.0 refers to states by value reference
            assert by_name[name].valueReference == v.valueReference and by_name[name].causality == v.causality
            assert by_name[name].start == v.start, name
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    assert "binaries/x86_64-linux/IPMC3.so" in names and "sources/fmi3_front.c" in names


def test_ipmc3_gives_ipmc_natives_numbers_bit_for_bit(fmu_dir):
    params = {"R_series": 10.0, "r_0": 100.0}
    a = _run(fmu_dir / "IPMC3.fmu", True, 3000, 1e-3, params)
    b = _run(fmu_dir / "IPMC_native.fmu", False, 3000, 1e-3, params)
    assert np.array_equal(a[:, :-1], b)
    assert a[-1, -1] == pytest.approx(3.0, abs=1e-12)  # the independent variable
    assert np.max(np.abs(b[:, 0])) > 1e-4  # it moved


def test_fmpy_simulates_ipmc3_with_an_input_and_records_the_array(fmu_dir, tmp_path):
    t = np.linspace(0.0, 2.0, 201)
    signal = np.array(list(zip(t, 1.0 * np.sin(2 * np.pi * 0.6 * t), strict=True)),
                      dtype=[("time", float), ("V", float)])
    res = simulate_fmu(str(fmu_dir / "IPMC3.fmu"), stop_time=2.0, output_interval=1e-3, input=signal,
                       output=["y_tip", "i", "y_profile"], start_values={"R_series": 10.0})
    ref = simulate_fmu(str(fmu_dir / "IPMC_native.fmu"), stop_time=2.0, output_interval=1e-3, input=signal,
                       output=["y_tip", "i", f"y_profile[{N_PROFILE}]"], start_values={"R_series": 10.0})
    assert np.array_equal(res["y_tip"], ref["y_tip"]) and np.array_equal(res["i"], ref["i"])
    assert res["y_profile"].shape == (len(res), N_PROFILE)
    assert np.array_equal(res["y_profile"][:, -1], ref[f"y_profile[{N_PROFILE}]"])


def test_ipmc3_exports_the_fmi3_functions_only(fmu_dir, tmp_path):
    with zipfile.ZipFile(fmu_dir / "IPMC3.fmu") as z:
        z.extract("binaries/x86_64-linux/IPMC3.so", tmp_path)
    nm = shutil.which("nm")
    if not nm:
        pytest.skip("nm (binutils) is not installed")
    out = subprocess.run([nm, "-D", "--defined-only", str(tmp_path / "binaries/x86_64-linux/IPMC3.so")],
                         capture_output=True, text=True, check=True).stdout.split()
    exported = [s for s in out if s.startswith(("fmi", "ipmc"))]
    assert exported and all(s.startswith("fmi3") for s in exported), exported
    assert len(exported) == 75  # every function of fmi3Functions.h


FAULTS = r"""
import ctypes, sys
from fmpy import read_model_description, extract
from fmpy.fmi3 import FMU3Slave, fmi3Float64, fmi3ValueReference, fmi3Boolean
md = read_model_description(PATH)
vr = {v.name: v.valueReference for v in md.modelVariables}
where = extract(PATH)
msgs = []
def log(env, status, category, message):
    msgs.append(message.decode())
s = FMU3Slave(guid=md.guid, unzipDirectory=where, modelIdentifier="IPMC3", instanceName="x")
s.instantiate(logMessage=log)
inst = ctypes.c_void_p(s.component)
lib = s.dll
def status(name, *args):
    f = getattr(lib, name)
    f.restype = ctypes.c_int
    return f(inst, *args)
s.enterInitializationMode(startTime=0.0)
s.exitInitializationMode()
refs = (fmi3ValueReference * 1)(vr["y_profile"])
vals = (fmi3Float64 * 3)()
print("short", status("fmi3GetFloat64", refs, ctypes.c_size_t(1), vals, ctypes.c_size_t(3)))
refs = (fmi3ValueReference * 1)(vr["overvoltage"])
print("type", status("fmi3GetFloat64", refs, ctypes.c_size_t(1), vals, ctypes.c_size_t(1)))
refs = (fmi3ValueReference * 1)(999999)
print("unknown", status("fmi3GetFloat64", refs, ctypes.c_size_t(1), vals, ctypes.c_size_t(1)))
lib.fmi3DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool, ctypes.c_void_p,
                           ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
print("null outs", status("fmi3DoStep", 0.0, 1e-3, True, None, None, None, None))
refs = (fmi3ValueReference * 1)(vr["V"])
nan = (fmi3Float64 * 1)(float("nan"))
print("nan", status("fmi3SetFloat64", refs, ctypes.c_size_t(1), nan, ctypes.c_size_t(1)))
refs = (fmi3ValueReference * 1)(vr["time"])
one = (fmi3Float64 * 1)(1.0)
print("time", status("fmi3SetFloat64", refs, ctypes.c_size_t(1), one, ctypes.c_size_t(1)))
print("float32", status("fmi3GetFloat32", refs, ctypes.c_size_t(0), None, ctypes.c_size_t(0)))
print("event", status("fmi3EnterEventMode"))
me = lib.fmi3InstantiateModelExchange
me.restype = ctypes.c_void_p
print("me", me(b"y", b"{not-this-fmu}", None, False, False, None, s.logMessage))
s.doStep(0.0, 1e-3)
s.terminate()
s.freeInstance()
print("MESSAGES", " | ".join(msgs))
print("ALIVE")
"""


def test_ipmc3_refuses_bad_calls_with_messages_in_a_child(fmu_dir):
    """Each refused call is fmi3Error (3) with a message; the host lives on and the instance stays usable."""
    script = "PATH = %r\n" % str(fmu_dir / "IPMC3.fmu") + textwrap.dedent(FAULTS)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    out = dict(line.split(" ", 1) for line in r.stdout.splitlines() if " " in line)
    for case in ("short", "type", "unknown", "null", "nan", "time", "float32", "event"):
        assert out[case].strip().split()[-1] == "3", (case, r.stdout)
    assert out["me"].strip() == "None"
    msgs = out["MESSAGES"]
    assert "nValues = 3, but the 1 value references hold 10 values" in msgs
    assert "is not a Float64 variable of IPMC3" in msgs and "value reference 999999" in msgs
    assert "NULL pointer for eventHandlingNeeded" in msgs
    assert "fmi3SetFloat64: V = nan is not finite" in msgs and "fmi2" not in msgs
    assert "time is the independent variable" in msgs
    assert "fmi3InstantiateModelExchange" in msgs and "{not-this-fmu}" in msgs
    assert "IPMC3 has no Float32 variables" in msgs and "IPMC3 has no event mode in co-simulation" in msgs
    assert r.stdout.strip().endswith("ALIVE")


STOP = r"""
from fmpy import read_model_description, extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave
md = read_model_description(PATH)
msgs = []
s = FMU3Slave(guid=md.guid, unzipDirectory=extract(PATH), modelIdentifier="IPMC3", instanceName="x")
s.instantiate(logMessage=lambda env, status, category, message: msgs.append(message.decode()))
s.enterInitializationMode(startTime=0.0, stopTime=0.0105)
s.exitInitializationMode()
for k in range(10):
    s.doStep(k * 1e-3, 1e-3)
try:
    s.doStep(0.01, 1e-3)
    print("past OK")
except FMICallException as err:
    print("past", err.status)
s.doStep(0.01, 0.0005)
print("to_stop OK")
s.terminate()
s.freeInstance()
print("MESSAGES", " | ".join(msgs))
"""


def test_ipmc3_refuses_a_step_past_its_stop_time(fmu_dir):
    """FMI 3.0 (fmi3EnterInitializationMode's stopTime): fmi3DoStep past it is fmi3Error with an FMI 3.0 message."""
    script = "PATH = %r\n" % str(fmu_dir / "IPMC3.fmu") + textwrap.dedent(STOP)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    out = dict(line.split(" ", 1) for line in r.stdout.splitlines() if " " in line)
    assert out["past"].strip() == "3" and out["to_stop"].strip() == "OK", r.stdout
    msgs = out["MESSAGES"]
    assert "ends after the stop time 0.0105" in msgs and "set by fmi3EnterInitializationMode" in msgs, msgs
    assert "fmi2" not in msgs, msgs


@contextlib.contextmanager
def _initialising(fmu_dir):
    """An IPMC3 instance in initialisation mode and its value references; terminated and freed afterwards."""
    md = read_model_description(str(fmu_dir / "IPMC3.fmu"))
    where = extract(str(fmu_dir / "IPMC3.fmu"))
    s = FMU3Slave(guid=md.guid, unzipDirectory=where, modelIdentifier="IPMC3", instanceName="x")
    try:
        s.instantiate()
        s.enterInitializationMode(startTime=0.0)
        yield s, _vrs(fmu_dir / "IPMC3.fmu")
        s.terminate()
        s.freeInstance()
    finally:
        shutil.rmtree(where, ignore_errors=True)


def test_ipmc3_state_round_trips_through_serialisation(fmu_dir):
    with _initialising(fmu_dir) as (s, vr):
        s.exitInitializationMode()
        s.setFloat64([vr["V"]], [2.0])
        for k in range(100):
            s.doStep(k * 1e-3, 1e-3)
        state = s.getFMUState()
        blob = s.serializeFMUState(state)
        after = []
        for k in range(100, 200):
            s.doStep(k * 1e-3, 1e-3)
            after.append(s.getFloat64([vr["y_tip"], vr["time"]]))
        s.setFMUState(s.deserializeFMUState(blob))
        assert s.getFloat64([vr["time"]])[0] == pytest.approx(0.1)
        again = []
        for k in range(100, 200):
            s.doStep(k * 1e-3, 1e-3)
            again.append(s.getFloat64([vr["y_tip"], vr["time"]]))
        assert np.array_equal(np.array(after), np.array(again))
        s.freeFMUState(state)


def test_ipmc3_sets_and_gets_int32_and_boolean_parameters(fmu_dir):
    with _initialising(fmu_dir) as (s, vr):
        s.setInt32([vr["specimen"]], [2])
        s.setBoolean([vr["beam"]], [False])
        s.exitInitializationMode()
        assert s.getInt32([vr["specimen"], vr["variant"]]) == [2, 0]
        assert s.getBoolean([vr["beam"], vr["overvoltage"]]) == [False, False]
        s.setFloat64([vr["V"]], [20.0])  # beyond V_max: limited, and said so by the Boolean output
        s.doStep(0.0, 1e-3)
        assert s.getBoolean([vr["overvoltage"]]) == [True]


@pytest.mark.slow
def test_ipmc3s_windows_binary_under_wine_gives_the_linux_numbers(fmu_dir, tmp_path):
    """tests/c_host/host3.c built with MinGW-w64, run under Wine on binaries/x86_64-windows/IPMC3.dll."""
    import os

    from hosts import unpack3
    from test_native_fmu import MINGW, WINE, _skip_without_mingw

    _skip_without_mingw()
    if not WINE.exists():
        print("SKIP reason: wine64 is not installed (apt-get install wine64)")
        pytest.skip("wine64 is not installed (apt-get install wine64)")
    host3 = Path(__file__).parent / "c_host" / "host3.c"
    exe_win, exe = tmp_path / "host3.exe", tmp_path / "host3"
    subprocess.run([MINGW, "-O2", "-o", str(exe_win), str(host3)], check=True)
    subprocess.run(["cc", "-O2", "-o", str(exe), str(host3), "-ldl"], check=True)
    folder = tmp_path / "fmu"
    token, vrs = unpack3(fmu_dir / "IPMC3.fmu", folder)
    args = [token, vrs["V"], "0.1714", "0.001", "3000", vrs["i"], vrs["y_tip"],
            vrs["v_shunt"]]
    linux = subprocess.run([str(exe), str(folder), "IPMC3", *args], capture_output=True, text=True, check=True,
                           timeout=120)
    env = {**os.environ, "WINEDEBUG": "-all", "WINEPREFIX": str(tmp_path / "wineprefix")}
    r = subprocess.run([str(WINE), str(exe_win), "Z:" + str(folder).replace("/", "\\"), "IPMC3", *args],
                       capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    from hosts import host_rows

    a, b = host_rows(r.stdout), host_rows(linux.stdout)
    assert a.shape == b.shape == (10, 4)
    assert np.allclose(a, b, rtol=1e-12, atol=0) and np.any(a[:, 1:] != 0.0)


FMI3_COPIES_MAIN = r"""
#include <stdio.h>
#include <stdlib.h>
#include "fmi3FunctionTypes.h"
#define DECLARE(p)                                                                                           \
    fmi3InstantiateCoSimulationTYPE p##fmi3InstantiateCoSimulation;                                         \
    fmi3EnterInitializationModeTYPE p##fmi3EnterInitializationMode;                                          \
    fmi3ExitInitializationModeTYPE p##fmi3ExitInitializationMode; fmi3SetFloat64TYPE p##fmi3SetFloat64;     \
    fmi3DoStepTYPE p##fmi3DoStep; fmi3GetFloat64TYPE p##fmi3GetFloat64; fmi3FreeInstanceTYPE p##fmi3FreeInstance;
DECLARE(a_)
DECLARE(b_)
static void logger(fmi3InstanceEnvironment e, fmi3Status s, fmi3String c, fmi3String m)
{
    (void)e; (void)s; (void)c;
    fprintf(stderr, "%s\n", m);
}
/* argv: token, V's and y_tip's value references; 100 steps of 1 ms at V = 0.1714 */
#define RUN(p)                                                                                               \
    {                                                                                                        \
        fmi3Instance c = p##fmi3InstantiateCoSimulation(#p, argv[1], "", 0, 0, 0, 0, NULL, 0, NULL, logger, NULL); \
        fmi3ValueReference vi = atoi(argv[2]), vo = atoi(argv[3]);                                           \
        fmi3Float64 v = 0.1714, y = 0.0, last = 0.0;                                                         \
        fmi3Boolean ev = 0, term = 0, early = 0;                                                             \
        if (!c || p##fmi3EnterInitializationMode(c, 0, 0.0, 0.0, 0, 0.0) || p##fmi3ExitInitializationMode(c)) \
            return 1;                                                                                        \
        double t = 0.0;                                                                                      \
        for (int k = 0; k < 100; ++k, t += 1e-3)                                                             \
            if (p##fmi3SetFloat64(c, &vi, 1, &v, 1) || p##fmi3DoStep(c, t, 1e-3, 1, &ev, &term, &early, &last)) \
                return 2;                                                                                    \
        if (p##fmi3GetFloat64(c, &vo, 1, &y, 1)) return 3;                                                   \
        printf(#p " %.17g\n", y);                                                                           \
        p##fmi3FreeInstance(c);                                                                              \
    }
int main(int argc, char** argv)
{
    if (argc < 4) return 4;
    RUN(a_)
    RUN(b_)
    return 0;
}
"""


@pytest.mark.slow  # compiles the large generated C several times (~40 s cold)
def test_two_copies_of_ipmc3_link_into_one_program_with_fmi3_function_prefix(fmu_dir, tmp_path):
    """IPMC3's shipped sources take FMI3_FUNCTION_PREFIX for every external name (its inner FMI 2.0 front and the
    casadi-generated functions too): two copies, a_ and b_, link into one C program and give IPMC_native's y_tip."""
    if shutil.which("cc") is None:
        pytest.skip("no C compiler (cc)")
    src = tmp_path / "src"
    with zipfile.ZipFile(fmu_dir / "IPMC3.fmu") as z:
        z.extractall(src, [n for n in z.namelist() if n.startswith("sources/")])
    import xml.etree.ElementTree as ET

    build = ET.parse(src / "sources" / "buildDescription.xml")
    files = [src / "sources" / f.get("name") for f in build.iter("SourceFile")]  # the ones it compiles
    objects = []
    for prefix in ("a_", "b_"):
        for c_file in files:
            obj = tmp_path / f"{prefix}{c_file.stem}.o"
            subprocess.run(["cc", "-std=c99", "-c", "-O1", f"-DFMI3_FUNCTION_PREFIX={prefix}",
                            "-DCASADI_SYMBOL_EXPORT=", f"-I{src / 'sources'}", "-o", str(obj), str(c_file)],
                           check=True)
            objects.append(str(obj))
    (tmp_path / "main.c").write_text(FMI3_COPIES_MAIN)
    exe = tmp_path / "copies"
    r = subprocess.run(["cc", "-std=c99", f"-I{src / 'sources'}", "-o", str(exe), str(tmp_path / "main.c"), *objects,
                        "-lm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]  # no symbol of the two copies collides
    md, vr = read_model_description(str(fmu_dir / "IPMC3.fmu")), _vrs(fmu_dir / "IPMC3.fmu")
    run = subprocess.run([str(exe), md.guid, str(vr["V"]), str(vr["y_tip"])], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, (run.returncode, run.stderr[-3000:])
    got = dict(line.split() for line in run.stdout.splitlines())
    native = fmu_dir / "IPMC_native.fmu"
    nmd, nvr = read_model_description(str(native)), _vrs(native)
    where = extract(str(native))
    s = FMU2Slave(guid=nmd.guid, unzipDirectory=where, modelIdentifier="IPMC_native", instanceName="x")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    t = 0.0
    for _ in range(100):
        s.setReal([nvr["V"]], [0.1714])
        s.doStep(t, 1e-3)
        t += 1e-3
    expected = s.getReal([nvr["y_tip"]])[0]
    s.terminate()
    s.freeInstance()
    shutil.rmtree(where, ignore_errors=True)
    assert expected != 0.0 and float(got["a_"]) == expected and float(got["b_"]) == expected, (got, expected)
