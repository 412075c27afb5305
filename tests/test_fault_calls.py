"""Calls out of FMI order, or of a kind the FMUs do not have, on all four FMUs: fmi2Error with a message, never
fmi2OK or fmi2Fatal, and the instance stays usable.  Each FMU is driven in a child process."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
INPUT = {"IPMC": "V", "IPMC_native": "V", "LaserSensor": "y", "VoltageDriver": "V_cmd"}

CHILD = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {root!r})
    from fmpy.fmi1 import FMICallException
    from controller.cosim.fmu_instance import FMUInstance
    s = FMUInstance({fmu!r}, "faults")
    f = s.fmu
    out = {{}}
    def status(key, fn, *args):
        start = len(s.log)
        try:
            fn(*args)
            out[key] = [0, ""]
        except FMICallException as err:
            out[key] = [err.status, " | ".join(m for st, _, m in s.log[start:] if st >= 1)]
    vin = s.vr([{inp!r}])
    status("exit_without_enter", f.exitInitializationMode)
    f.setupExperiment(None, 0.0)
    f.enterInitializationMode()
    status("enter_twice", f.enterInitializationMode)
    f.exitInitializationMode()
    status("exit_twice", f.exitInitializationMode)
    status("get_string", f.getString, [0])
    status("set_fmu_state_null", f.setFMUstate, None)
    status("step", f.doStep, 0.0, 1e-3)
    status("time_gap", f.doStep, 5.0, 1e-3)
    status("step_continues", f.doStep, 1e-3, 1e-3)
    state = f.getFMUstate()
    status("step_more", f.doStep, 2e-3, 1e-3)
    f.setFMUstate(state)
    status("step_after_restore_any_time", f.doStep, 1e-3, 1e-3)
    f.terminate()
    status("step_after_terminate", f.doStep, 3e-3, 1e-3)
    f.reset()
    f.setupExperiment(None, 0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    status("step_after_reset", f.doStep, 0.0, 1e-3)
    print("RESULT", json.dumps(out))
""")


@pytest.mark.parametrize("kind", ["IPMC", "IPMC_native", "LaserSensor", "VoltageDriver"])
def test_out_of_order_and_unknown_kind_calls_are_errors_and_the_instance_stays_usable(fmu_dir, kind):
    code = CHILD.format(root=str(ROOT), fmu=str(fmu_dir / f"{kind}.fmu"), inp=INPUT[kind])
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT"))[7:])
    for key in ("exit_without_enter", "enter_twice", "exit_twice", "get_string", "set_fmu_state_null", "time_gap",
                "step_after_terminate"):
        assert out[key][0] == 3 and out[key][1], (kind, key, out[key])  # fmi2Error, with a message
    for key in ("step", "step_continues", "step_more", "step_after_restore_any_time", "step_after_reset"):
        assert out[key][0] == 0, (kind, key, out[key])
    assert "does not continue" in out["time_gap"][1] and "String" in out["get_string"][1]


REFS_CHILD = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {root!r})
    from fmpy.fmi1 import FMICallException
    from controller.cosim.fmu_instance import FMUInstance
    s = FMUInstance({fmu!r}, "refs")
    f, md = s.fmu, s.md
    by = lambda pred: next((v for v in md.modelVariables if pred(v)), None)
    out_real = by(lambda v: v.type == "Real" and v.causality == "output")
    calc = by(lambda v: v.type == "Real" and v.causality == "calculatedParameter")
    fixed = by(lambda v: v.type == "Real" and v.causality == "parameter" and v.variability == "fixed")
    local_int = by(lambda v: v.type == "Integer" and v.causality == "local")
    out = {{}}
    def status(key, fn, *args):
        start = len(s.log)
        try:
            fn(*args)
            out[key] = [0, ""]
        except FMICallException as err:
            out[key] = [err.status, " | ".join(m for st, _, m in s.log[start:] if st >= 1)]
    s.initialize()
    f.doStep(0.0, 1e-3)
    before = f.getReal([out_real.valueReference])
    status("get_unknown", f.getReal, [987654])
    status("set_unknown", f.setReal, [987654], [1.0])
    status("get_integer_of_real", f.getInteger, [out_real.valueReference])
    status("get_real_of_integer", f.getReal, [local_int.valueReference])
    status("get_boolean_of_real", f.getBoolean, [out_real.valueReference])
    status("set_output", f.setReal, [out_real.valueReference], [0.5])
    status("set_local_integer", f.setInteger, [local_int.valueReference], [7])
    status("set_fixed_after_init", f.setReal, [fixed.valueReference], [float(fixed.start or 1.0)])
    if calc is not None:
        status("set_calculated", f.setReal, [calc.valueReference], [1.0])
    import ctypes
    one, d, k = (ctypes.c_uint * 1)(0), (ctypes.c_double * 1)(0.0), (ctypes.c_int * 1)(1)
    st = ctypes.c_int(0)
    for name, args in (("fmi2CancelStep", ()), ("fmi2GetStatus", (0, ctypes.byref(st))),
                       ("fmi2GetDirectionalDerivative", (one, ctypes.c_size_t(1), one, ctypes.c_size_t(1), d, d)),
                       ("fmi2SetRealInputDerivatives", (one, ctypes.c_size_t(1), k, d)),
                       ("fmi2GetRealOutputDerivatives", (one, ctypes.c_size_t(1), k, d))):
        fn = getattr(f.dll, name)
        fn.restype = ctypes.c_int
        start = len(s.log)
        code = fn(f.component, *args)
        out["unsupported_" + name] = [code, " | ".join(m for lv, _, m in s.log[start:] if lv >= 1)]
    state = ctypes.c_void_p(None)
    f.dll.fmi2GetFMUstate(f.component, ctypes.byref(state))
    size = ctypes.c_size_t(0)
    short = ctypes.create_string_buffer(8)
    for key, name, args in (("null_state_size", "fmi2SerializedFMUstateSize", (None, ctypes.byref(size))),
                            ("null_state_serialize", "fmi2SerializeFMUstate", (None, short, ctypes.c_size_t(8))),
                            ("short_buffer", "fmi2SerializeFMUstate", (state, short, ctypes.c_size_t(8))),
                            ("null_state_get", "fmi2GetFMUstate", (None,)),
                            ("null_state_free", "fmi2FreeFMUstate", (None,))):
        fn = getattr(f.dll, name)
        fn.restype = ctypes.c_int
        start = len(s.log)
        code = fn(f.component, *args)
        out["unsupported_" + key] = [code, " | ".join(m for lv, _, m in s.log[start:] if lv >= 1)]
    f.dll.fmi2FreeFMUstate(f.component, ctypes.byref(state))
    out["unchanged"] = f.getReal([out_real.valueReference]) == before
    status("step_after", f.doStep, 1e-3, 1e-3)
    status("get_after", f.getReal, [out_real.valueReference])
    print("RESULT", json.dumps(out))
""")


@pytest.mark.parametrize("kind", ["IPMC", "IPMC_native", "LaserSensor", "VoltageDriver"])
def test_unknown_references_wrong_types_sets_of_outputs_and_unsupported_calls_are_errors(fmu_dir, kind):
    code = REFS_CHILD.format(root=str(ROOT), fmu=str(fmu_dir / f"{kind}.fmu"))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT"))[7:])
    bad = [k for k in out if k.startswith(("get_", "set_", "unsupported_")) and k != "get_after"]
    assert len(bad) >= 18
    for key in bad:
        assert out[key][0] == 3 and out[key][1], (kind, key, out[key])  # fmi2Error with a message
    assert "987654" in out["get_unknown"][1] and "fixed" in out["set_fixed_after_init"][1]
    assert out["unchanged"] and out["step_after"][0] == 0 and out["get_after"][0] == 0, (kind, out)


CELL_CHILD = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {root!r})
    from fmpy.fmi1 import FMICallException
    from controller.cosim.fmu_instance import FMUInstance
    s = FMUInstance({fmu!r}, "cell")
    f = s.fmu
    s.initialize()
    out = {{}}
    def status(key, fn, *args):
        start = len(s.log)
        try:
            fn(*args)
            out[key] = [0, ""]
        except FMICallException as err:
            out[key] = [err.status, " | ".join(m for st, _, m in s.log[start:] if st >= 1)]
    u = s.vr(["u"])
    status("set_refused", f.setReal, u, [5e6])
    status("get_after", f.getReal, u)
    out["u"] = f.getReal(u)[0]
    status("set_ok", f.setReal, u, [2.0])
    status("step", f.doStep, 0.0, 1e-3)
    print("RESULT", json.dumps(out))
""")


def test_a_failure_only_the_python_slave_detects_is_fmi2error_for_that_call_only(lowpass_fmu):
    """The slave refuses an input value inside its setter (pythonfmu would report fmi2OK): the shim's error cell."""
    r = subprocess.run([sys.executable, "-c", CELL_CHILD.format(root=str(ROOT), fmu=str(lowpass_fmu))],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT"))[7:])
    assert out["set_refused"][0] == 3 and "outside the filter's range" in out["set_refused"][1], out
    assert out["get_after"][0] == 0 and out["u"] == 0.0  # the next call is fine; nothing was set
    assert out["set_ok"][0] == 0 and out["step"][0] == 0
