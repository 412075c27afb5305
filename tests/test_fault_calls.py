"""Calls out of FMI order, or of a kind the FMUs do not have, and arguments that crashed hosts before, on every FMU:
fmi2Error with a message, never fmi2OK or fmi2Fatal, and the instance stays usable.  Each FMU is driven in a child
process."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
INPUT = {"IPMC": "V", "IPMC_native": "V", "LaserSensor": "y", "VoltageDriver": "V_cmd", "VoltageDriver_native": "V_cmd",
         "LaserSensor_native": "y", "IPMC_MPC": "y_meas"}
KINDS = list(INPUT)  # every FMU of the build

# Every child starts with this: the instance `s` (fmpy handle `f`), and `status(key, fn, *args)` / `raw(key, name,
# *args)` recording [FMI status, the messages logged during the call] in `out` (raw: a C call by ctypes, for the
# calls fmpy has no wrapper for). `body` prints RESULT with `out` as JSON at the end.
PRELUDE = """
import ctypes, json, sys
sys.path.insert(0, {root!r})
from fmpy.fmi1 import FMICallException
from ipmc_fmu.controller.cosim.fmu_instance import FMUInstance
s = FMUInstance({fmu!r}, "faults")
f = s.fmu
out = {{}}
def _messages(start):
    return " | ".join(m for lv, _, m in s.log[start:] if lv >= 1)
def status(key, fn, *args):
    start = len(s.log)
    try:
        fn(*args)
        out[key] = [0, ""]
    except FMICallException as err:
        out[key] = [err.status, _messages(start)]
def raw(key, name, *args):
    fn = getattr(f.dll, name)
    fn.restype = ctypes.c_int
    start = len(s.log)
    out[key] = [fn(f.component, *args), _messages(start)]
"""


def run_child(fmu: Path, body: str, **fmt) -> dict:
    """Run PRELUDE + body against fmu in a child process; the `out` it printed."""
    code = PRELUDE.format(root=str(ROOT), fmu=str(fmu)) + textwrap.dedent(body).format(**fmt) + \
        '\nprint("RESULT", json.dumps(out))\n'
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT"))[7:])


ORDER_CHILD = """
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
"""


@pytest.mark.parametrize("kind", KINDS)
def test_out_of_order_and_unknown_kind_calls_are_errors_and_the_instance_stays_usable(fmu_dir, kind):
    out = run_child(fmu_dir / f"{kind}.fmu", ORDER_CHILD, inp=INPUT[kind])
    for key in ("exit_without_enter", "enter_twice", "exit_twice", "get_string", "set_fmu_state_null", "time_gap",
                "step_after_terminate"):
        assert out[key][0] == 3 and out[key][1], (kind, key, out[key])  # fmi2Error, with a message
    for key in ("step", "step_continues", "step_more", "step_after_restore_any_time", "step_after_reset"):
        assert out[key][0] == 0, (kind, key, out[key])
    assert "does not continue" in out["time_gap"][1] and "String" in out["get_string"][1]


STATES_CHILD = """
    vin = s.vr([{inp!r}])
    out_vr = [v.valueReference for v in s.md.modelVariables if v.type == "Real" and v.causality == "output"]
    def run(t0):
        rows = []
        for k in range(20):
            f.setReal(vin, [0.1 * (k % 5)])
            f.doStep(t0 + k * 1e-3, 1e-3)
            rows.append(f.getReal(out_vr))
        return rows
    f.setupExperiment(None, 0.0)
    before_init = f.getFMUstate()
    serializable = s.md.coSimulation.canSerializeFMUstate
    blob = f.serializeFMUstate(before_init) if serializable else None
    f.enterInitializationMode()
    in_init = f.getFMUstate()
    f.exitInitializationMode()
    first = run(0.0)
    f.terminate()
    terminated = f.getFMUstate()
    f.reset()
    f.setupExperiment(None, 0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    run(0.0)
    f.setFMUstate(before_init)  # back before initialisation: the call order starts there again
    status("step_before_init", f.doStep, 0.0, 1e-3)
    status("enter", f.enterInitializationMode)
    status("exit", f.exitInitializationMode)
    out["again"] = run(0.0) == first
    if serializable:
        f.setFMUstate(f.deSerializeFMUstate(blob))
        status("enter_deserialized", f.enterInitializationMode)
        status("exit_deserialized", f.exitInitializationMode)
        out["deserialized"] = run(0.0) == first
    out["serializable"] = serializable
    f.setFMUstate(in_init)  # inside initialisation mode: exit, then step
    status("enter_in_init", f.enterInitializationMode)
    status("exit_in_init", f.exitInitializationMode)
    out["in_init"] = run(0.0) == first
    f.setFMUstate(terminated)
    status("step_terminated", f.doStep, 0.02, 1e-3)
    status("reset_terminated", f.reset)
"""


@pytest.mark.parametrize("kind", KINDS)
def test_a_state_restores_its_place_in_the_call_order_on_every_fmu(fmu_dir, kind):
    """A state taken before, inside or after initialisation, or after fmi2Terminate, brings the call order back
    there, on the Python FMUs as on the native ones (the one front): initialise again and step to the same numbers."""
    out = run_child(fmu_dir / f"{kind}.fmu", STATES_CHILD, inp=INPUT[kind])
    for key in ("step_before_init", "enter_in_init", "step_terminated"):
        assert out[key][0] == 3 and out[key][1], (kind, key, out[key])
    for key in ("enter", "exit", "exit_in_init", "reset_terminated") + \
            (("enter_deserialized", "exit_deserialized") if out["serializable"] else ()):
        assert out[key][0] == 0, (kind, key, out[key])
    assert out["again"] and out["in_init"] and out.get("deserialized", not out["serializable"]), (kind, out)
    assert out["serializable"] == (kind in ("IPMC", "IPMC_native", "LaserSensor", "VoltageDriver")), out


STOP_CHILD = """
    vin = s.vr([{inp!r}])
    status("stop_before_start", f.setupExperiment, None, 1.0, 0.5)
    f.setupExperiment(None, 0.0, 0.0105)
    f.enterInitializationMode()
    f.exitInitializationMode()
    for k in range(10):
        f.doStep(k * 1e-3, 1e-3)
    status("past_stop", f.doStep, 0.01, 1e-3)
    status("to_stop_by_rounding", f.doStep, 0.01, 0.0005 + 1e-13)
    status("past_again", f.doStep, 0.0105, 1e-3)
    f.reset()
    f.setupExperiment(None, 0.0)  # no stop time after fmi2Reset unless set again
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.doStep(0.0, 0.01)  # steps up to IPMC_MPC's sample time, which refuses longer ones
    status("no_stop", f.doStep, 0.01, 0.01)  # past the former stop time
"""


@pytest.mark.parametrize("kind", KINDS)
def test_a_step_past_the_stop_time_is_an_error_on_every_fmu(fmu_dir, kind):
    """FMI 2.0: with a stop time set by fmi2SetupExperiment, fmi2DoStep past it is fmi2Error (rounding accepted)."""
    out = run_child(fmu_dir / f"{kind}.fmu", STOP_CHILD, inp=INPUT[kind])
    for key in ("stop_before_start", "past_stop", "past_again"):
        assert out[key][0] == 3 and out[key][1], (kind, key, out[key])
    assert "stop time" in out["past_stop"][1] and "before the start time" in out["stop_before_start"][1], out
    assert out["to_stop_by_rounding"][0] == 0 and out["no_stop"][0] == 0, (kind, out)


REFS_CHILD = """
    by = lambda pred: next((v for v in s.md.modelVariables if pred(v)), None)
    out_real = by(lambda v: v.type == "Real" and v.causality == "output")
    calc = by(lambda v: v.type == "Real" and v.causality == "calculatedParameter")
    fixed = by(lambda v: v.type == "Real" and v.causality == "parameter" and v.variability == "fixed")
    local_int = by(lambda v: v.type == "Integer" and v.causality == "local")
    s.initialize()
    f.doStep(0.0, 1e-3)
    before = f.getReal([out_real.valueReference])
    status("get_unknown", f.getReal, [987654])
    status("set_unknown", f.setReal, [987654], [1.0])
    status("get_integer_of_real", f.getInteger, [out_real.valueReference])
    if local_int is not None:
        status("get_real_of_integer", f.getReal, [local_int.valueReference])
    status("get_boolean_of_real", f.getBoolean, [out_real.valueReference])
    status("set_output", f.setReal, [out_real.valueReference], [0.5])
    if local_int is not None:
        status("set_local_integer", f.setInteger, [local_int.valueReference], [7])
    status("set_fixed_after_init", f.setReal, [fixed.valueReference], [float(fixed.start or 1.0)])
    if calc is not None:
        status("set_calculated", f.setReal, [calc.valueReference], [1.0])
    one, d, k = (ctypes.c_uint * 1)(0), (ctypes.c_double * 1)(0.0), (ctypes.c_int * 1)(1)
    n1 = ctypes.c_size_t(1)
    raw("unsupported_fmi2CancelStep", "fmi2CancelStep")
    raw("unsupported_fmi2GetStatus", "fmi2GetStatus", 0, ctypes.byref(ctypes.c_int(0)))
    raw("unsupported_fmi2GetDirectionalDerivative", "fmi2GetDirectionalDerivative", one, n1, one, n1, d, d)
    raw("unsupported_fmi2SetRealInputDerivatives", "fmi2SetRealInputDerivatives", one, n1, k, d)
    raw("unsupported_fmi2GetRealOutputDerivatives", "fmi2GetRealOutputDerivatives", one, n1, k, d)
    state = ctypes.c_void_p(None)
    f.dll.fmi2GetFMUstate(f.component, ctypes.byref(state))
    short = ctypes.create_string_buffer(8)
    raw("unsupported_null_state_size", "fmi2SerializedFMUstateSize", None, ctypes.byref(ctypes.c_size_t(0)))
    raw("unsupported_null_state_serialize", "fmi2SerializeFMUstate", None, short, ctypes.c_size_t(8))
    raw("unsupported_short_buffer", "fmi2SerializeFMUstate", state, short, ctypes.c_size_t(8))
    raw("unsupported_null_state_get", "fmi2GetFMUstate", None)
    raw("unsupported_null_state_free", "fmi2FreeFMUstate", None)
    f.dll.fmi2FreeFMUstate(f.component, ctypes.byref(state))
    out["unchanged"] = f.getReal([out_real.valueReference]) == before
    status("step_after", f.doStep, 1e-3, 1e-3)
    status("get_after", f.getReal, [out_real.valueReference])
"""


@pytest.mark.parametrize("kind", KINDS)
def test_unknown_references_wrong_types_sets_of_outputs_and_unsupported_calls_are_errors(fmu_dir, kind):
    out = run_child(fmu_dir / f"{kind}.fmu", REFS_CHILD)
    bad = [k for k in out if k.startswith(("get_", "set_", "unsupported_")) and k != "get_after"]
    assert len(bad) >= 16
    for key in bad:
        assert out[key][0] == 3 and out[key][1], (kind, key, out[key])  # fmi2Error with a message
    assert "987654" in out["get_unknown"][1] and "fixed" in out["set_fixed_after_init"][1]
    assert out["unchanged"] and out["step_after"][0] == 0 and out["get_after"][0] == 0, (kind, out)


CELL_CHILD = """
    s.initialize()
    u = s.vr(["u"])
    status("set_refused", f.setReal, u, [5e6])
    status("get_after", f.getReal, u)
    out["u"] = f.getReal(u)[0]
    status("set_ok", f.setReal, u, [2.0])
    status("step", f.doStep, 0.0, 1e-3)
"""


def test_a_failure_only_the_python_slave_detects_is_fmi2error_for_that_call_only(lowpass_fmu):
    """The slave refuses an input value inside its setter (pythonfmu would report fmi2OK): the Python back end's error
    cell."""
    out = run_child(lowpass_fmu, CELL_CHILD)
    assert out["set_refused"][0] == 3 and "outside the filter's range" in out["set_refused"][1], out
    assert out["get_after"][0] == 0 and out["u"] == 0.0  # the next call is fine; nothing was set
    assert out["set_ok"][0] == 0 and out["step"][0] == 0


LOGGING_CHILD = """
    categories = (ctypes.c_char_p * 2)(b"logAll", None)
    raw("null_list", "fmi2SetDebugLogging", 1, ctypes.c_size_t(2), None)
    raw("null_entry", "fmi2SetDebugLogging", 1, ctypes.c_size_t(2), categories)
    raw("unknown_category", "fmi2SetDebugLogging", 1, ctypes.c_size_t(1), (ctypes.c_char_p * 1)(b"logNothing"))
    raw("all_on", "fmi2SetDebugLogging", 1, ctypes.c_size_t(0), None)
    s.initialize()
    status("step_after", f.doStep, 0.0, 1e-3)
"""


@pytest.mark.parametrize("kind", KINDS)
def test_debug_logging_with_a_null_category_list_or_entry_is_an_error_not_a_crash(fmu_dir, kind):
    out = run_child(fmu_dir / f"{kind}.fmu", LOGGING_CHILD)
    assert out["null_list"][0] == 3 and "NULL list" in out["null_list"][1], out
    assert out["null_entry"][0] == 3 and "category 1 is NULL" in out["null_entry"][1], out
    assert out["all_on"][0] == 0 and out["step_after"][0] == 0, out
    assert out["unknown_category"][0] == 3 and "logNothing" in out["unknown_category"][1], out


DAMAGED_CHILD = textwrap.dedent("""
    import sys
    from pathlib import Path
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    fmu, damage = sys.argv[1], sys.argv[2]
    md = read_model_description(fmu)
    where = Path(extract(fmu))
    module = where / "resources" / "slavemodule.txt"
    if damage == "missing":
        module.unlink()
    else:
        module.write_bytes(b"\\x00\\xff no module")
    s = FMU2Slave(guid=md.guid, unzipDirectory=str(where), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="x")
    try:
        s.instantiate()
        print("INSTANTIATED")
    except Exception:
        print("REFUSED")
    print("ALIVE")
""")


@pytest.mark.parametrize("kind", ["IPMC", "LaserSensor", "VoltageDriver"])
@pytest.mark.parametrize("damage", ["missing", "damaged"])
def test_a_python_fmu_with_a_missing_or_damaged_slave_module_is_refused_with_a_message(fmu_dir, kind, damage):
    r = subprocess.run([sys.executable, "-c", DAMAGED_CHILD, str(fmu_dir / f"{kind}.fmu"), damage],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.split()[-2:] == ["REFUSED", "ALIVE"], r.stdout
    assert "slavemodule.txt is missing or does not name the slave's module" in r.stdout, r.stdout[-2000:]


INTERRUPT_CHILD = """
    import os, signal, threading
    # an interactive host's Ctrl-C: a child of a shell's background job starts with SIGINT ignored
    signal.signal(signal.SIGINT, signal.default_int_handler)
    h, n = 1e-3, {steps}
    vin, vy = s.vr([{inp!r}]), s.vr([{out!r}])
    def setup():
        f.setupExperiment(None, 0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
    setup()
    sent, counted = [0], [-1]  # the first Ctrl-C waits until the stepping loop, inside its try, counts 0
    def landed():
        return any("interrupted" in m for _, _, m in list(s.log))
    # the sender says it is done through `done`, not Thread.is_alive: a KeyboardInterrupt inside is_alive marks a
    # live thread as stopped (CPython 3.11's _wait_for_tstate_lock releases the thread's own lock on the way out)
    done = [False]
    def sender():  # Ctrl-Cs to this process while it steps: 20, and more until one landed in the FMU's Python
        try:
            while sent[0] < 20 or (sent[0] < 400 and not landed()):
                # the next one only once the last is counted: two signals pending at once are one (POSIX does not
                # queue them), which a busy machine would otherwise make of two Ctrl-Cs sent 10 ms apart
                for _ in range(10000):  # a lost one fails the count below rather than hang the child
                    if counted[0] >= sent[0]:
                        break
                    threading.Event().wait(0.001)
                threading.Event().wait(0.01)
                os.kill(os.getpid(), signal.SIGINT)
                sent[0] += 1
        finally:
            done[0] = True
    th = threading.Thread(target=sender)
    th.start()
    interrupts, errors, k, running = 0, [], 0, True
    # Python raises a Ctrl-C at a loop's back-edge too, outside any try in its body: the stepping loop runs inside
    # a try, and the loop that restarts it counts its interrupt only once back inside (the sender waits for the
    # count), so that no Ctrl-C can arrive at the one back-edge left unguarded
    while True:
        try:
            counted[0] = interrupts
            k = int(round(f.getRealStatus(2) / h))  # where the FMU is (an interrupt may have come before k += 1)
            while running:
                try:
                    running = k < n or not done[0]
                    if running:
                        f.setReal(vin, [{value!r}])
                        f.doStep(k * h, h)
                        k += 1
                except KeyboardInterrupt:
                    interrupts += 1
                    counted[0] = interrupts
                    running = True
                except FMICallException as err:
                    errors.append(err.status)
                try:  # an interrupt may land between a step and the count: the FMU's own time says where it is
                    k = int(round(f.getRealStatus(2) / h))
                except KeyboardInterrupt:
                    interrupts += 1
                    counted[0] = interrupts
                    running = True
            break
        except KeyboardInterrupt:
            interrupts += 1
            running = True
    late = [0]  # a Ctrl-C still pending when the sender ends: counted by this handler, whenever it runs
    while True:
        try:
            signal.signal(signal.SIGINT, lambda *_: late.__setitem__(0, late[0] + 1))
            break
        except KeyboardInterrupt:
            interrupts += 1
    th.join()  # every os.kill returned before the sender ended: its signal is pending or handled by now
    messages = [m for lv, _, m in s.log if "interrupted" in m]
    out["errors"], out["messages"] = sorted(set(errors)), len(messages)
    out["sent"] = sent[0]
    out["y_after"] = f.getReal(vy)[0]
    out["k"] = k
    f.reset()
    setup()
    for j in range(k):
        f.setReal(vin, [{value!r}])
        f.doStep(j * h, h)
    out["y_reference"] = f.getReal(vy)[0]
    # the handler stays the counting one to the end: a Ctrl-C that arrives late, or one the FMU made up, is
    # counted (and then breaks interrupts == sent) instead of ending this host somewhere in the rerun
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a call: the pending handlers run before it returns
    out["interrupts"] = interrupts + late[0]
"""

OUTPUT = {"IPMC": "y_tip", "LaserSensor": "y_meas", "VoltageDriver": "V"}


@pytest.mark.parametrize("kind", list(OUTPUT))
def test_ctrl_c_while_a_python_fmu_steps_abandons_the_call_and_leaves_the_instance_usable(fmu_dir, kind):
    """SIGINTs to an fmpy host while a Python FMU steps (20, and more until one lands in the FMU's Python, however
    busy the machine): each one reaches the host as its KeyboardInterrupt,
    a call it lands in fails with fmi2Error (never fmi2Fatal), and the instance goes on to the numbers of a run
    without interrupts."""
    out = run_child(fmu_dir / f"{kind}.fmu", INTERRUPT_CHILD, steps=3000, inp=INPUT[kind], out=OUTPUT[kind],
                    value=0.1 if kind != "LaserSensor" else 1e-3)
    assert out["interrupts"] == out["sent"] >= 20, out  # every Ctrl-C is the host's, in the FMU or not
    assert set(out["errors"]) <= {3}, out  # fmi2Error only
    assert out["messages"] >= 1, out  # some landed inside the FMU's Python (it spends most of the time there)
    assert out["y_after"] == out["y_reference"], out


# A trace function raising KeyboardInterrupt at the at-th point where CPython checks for signals (function
# entry, loop back-edges, and after each call: the opcode after one), in the code objects `mine` accepts; seen[0]
# counts the points passed.  Spliced into the children below (as {interrupter}).
INTERRUPTER = """
import dis
CALLS = {n for n in dis.opmap if n.startswith("CALL")}
CHECKED = {"RESUME", "JUMP_BACKWARD", "JUMP_ABSOLUTE"}
def interrupter(at, mine=lambda code: True):
    seen, last = [0], {}
    def tracer(frame, event, arg):
        if not mine(frame.f_code):
            return None
        frame.f_trace_opcodes = True
        if event == "opcode":
            name = dis.opname[frame.f_code.co_code[frame.f_lasti]]
            checked = name in CHECKED or last.get(id(frame)) in CALLS
            last[id(frame)] = name
            if checked:
                seen[0] += 1
                if seen[0] == at:
                    raise KeyboardInterrupt
        return tracer
    return tracer, seen
"""


# Every point of a step of the Python slaves where CPython raises a Ctrl-C's KeyboardInterrupt (it checks for
# signals at function entry, loop back-edges and after each call: the opcode after one), tried one at a time: the
# step either succeeds with the state of a step without interrupt, or fails (False, or the interrupt raised on to
# the C, which reports fmi2Error) with the state as it was.  In-process slaves, in a child.
STEP_TRANSACTION_CHILD = """
import json, sys
{interrupter}
from ipmc_fmu.fmu_src.slaves.ipmc import IPMC
from ipmc_fmu.fmu_src.slaves.laser_sensor import LaserSensor
from ipmc_fmu.fmu_src.slaves.voltage_driver import VoltageDriver
KIND = {{"IPMC": (IPMC, "V", 0.1, {{}}), "IPMC_variant": (IPMC, "V", 0.1, {{"variant": 1}}),
         "LaserSensor": (LaserSensor, "y", 1e-3, {{}}),
         "LaserSensor_noise_dead_time": (LaserSensor, "y", 1e-3, {{"noise_sigma": 5e-6, "response_model": 2}}),
         "VoltageDriver": (VoltageDriver, "V_cmd", 0.1, {{}})}}[{kind!r}]
def fresh():
    cls, inp, value, params = KIND
    s = cls(instance_name="a", resources="", visible=False, logging_callback=None)
    for name, v in params.items():
        next(var for var in s.vars.values() if var.name == name).setter(v)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    setattr(s, inp, value)
    for k in range(5):
        assert s.do_step(k * 1e-3, 1e-3)
    return s
def state(s):
    return json.dumps(s._snapshot(), sort_keys=True) + repr(s.get_real(sorted(s._real_getter_table())))
def step(s, at):
    tracer, seen = interrupter(at)
    sys.settrace(tracer)
    try:
        r = s.do_step(5e-3, 1e-3)
    except KeyboardInterrupt:
        r = None
    finally:
        sys.settrace(None)
    return r, seen[0] >= at
ref = fresh()
ref.do_step(5e-3, 1e-3)
full = state(ref)
out = {{"points": 0, "failed": 0, "wrong": []}}
while True:
    s = fresh()
    before = state(s)
    r, hit = step(s, out["points"] + 1)
    if not hit:
        break
    out["points"] += 1
    after = state(s)
    out["failed"] += r is not True
    if not (after == full if r is True else after == before):
        out["wrong"].append([out["points"], r, after == before, after == full])
print("RESULT", json.dumps(out))
"""


@pytest.mark.parametrize("kind", ["IPMC", "IPMC_variant", "LaserSensor", "LaserSensor_noise_dead_time",
                                  "VoltageDriver"])
def test_a_ctrl_c_anywhere_in_a_python_step_fails_it_unchanged_or_lets_it_finish(kind):
    """A Ctrl-C at each point of a step where Python can raise it: the step is all or nothing."""
    r = subprocess.run([sys.executable, "-c", STEP_TRANSACTION_CHILD.format(kind=kind, interrupter=INTERRUPTER)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT"))[7:])
    assert out["points"] >= 20 and out["failed"] >= 20, out  # it reached the step's code, and interrupts failed it
    assert out["wrong"] == [], out


# The same points, through the FMU in an fmpy host (its Python is the FMU's: the C front, the Python back end and
# the slave's code unpacked under resources/): each Ctrl-C reaches the host exactly once, the call fails, the
# instance keeps the state of before it and goes on to the numbers of a step without interrupt.
CHAIN_CHILD = """
    {interrupter}
    vin, vy, h = s.vr([{inp!r}]), s.vr([{out!r}]), 1e-3
    def to_the_sixth_step():
        f.reset()
        f.setupExperiment(None, 0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        for k in range(5):
            f.setReal(vin, [{value!r}])
            f.doStep(k * h, h)
    def step(at):
        tracer, seen = interrupter(at, lambda code: "/resources/" in code.co_filename)  # the FMU's own Python
        hosts, errors = 0, 0
        sys.settrace(tracer)
        try:
            try:
                f.setReal(vin, [{value!r}])
                f.doStep(5 * h, h)
            except FMICallException:
                errors += 1
        except KeyboardInterrupt:
            hosts += 1
        finally:
            sys.settrace(None)
        for _ in range(3):  # an interrupt passed on late would land in one of these calls
            try:
                f.getReal(vy)
            except KeyboardInterrupt:
                hosts += 1
        return seen[0] >= at, hosts, errors
    to_the_sixth_step()
    before = f.getReal(vy)[0]
    f.setReal(vin, [{value!r}])
    f.doStep(5 * h, h)
    full = f.getReal(vy)[0]
    out["points"], out["wrong"] = 0, []
    while True:
        to_the_sixth_step()
        hit, hosts, errors = step(out["points"] + 1)
        if not hit:
            break
        out["points"] += 1
        t, y = f.getRealStatus(2), f.getReal(vy)[0]
        f.setReal(vin, [{value!r}])
        f.doStep(5 * h, h)  # then the step without interrupt
        if not (hosts == 1 and t == 5 * h and y == before and f.getReal(vy)[0] == full):
            out["wrong"].append([out["points"], hosts, errors, t, y == before])
"""


@pytest.mark.parametrize("kind", ["IPMC", "LaserSensor", "VoltageDriver"])
def test_a_ctrl_c_anywhere_in_a_python_fmus_step_reaches_the_host_once_and_changes_nothing(fmu_dir, kind):
    """A Ctrl-C at each point of the FMU's Python where one can land, in fmpy: once to the host, the step undone."""
    out = run_child(fmu_dir / f"{kind}.fmu", CHAIN_CHILD, inp=INPUT[kind], out=OUTPUT[kind],
                    value=0.1 if kind != "LaserSensor" else 1e-3, interrupter=INTERRUPTER)
    assert out["points"] >= 20 and out["wrong"] == [], out
