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
