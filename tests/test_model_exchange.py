"""The Model Exchange interface of IPMC_native.fmu (FMI 2.0) and IPMC3.fmu (FMI 3.0; issue #31 points 2 and 5).

The host integrates the plant's six states with its own solver: fmpy's CVode here, against the co-simulation
interface of the same FMU at the same instants (the thesis's 171.4 mV step within 1e-6 of the peak, the 0.6 Hz
sine within 1e-5), and every Model Exchange call a host gets wrong is an error with a message, in a child process.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest


def _run(fmu, fmi_type: str, **kw) -> np.ndarray:
    from fmpy import simulate_fmu

    return simulate_fmu(str(fmu), fmi_type=fmi_type, output=["y_tip", "i"], relative_tolerance=1e-10, **kw)


PLANTS = ["IPMC_native", "IPMC3"]


@pytest.mark.parametrize("ident", PLANTS)
def test_the_model_description_declares_both_interfaces_the_states_and_their_derivatives(fmu_dir, ident):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    path = fmu_dir / f"{ident}.fmu"
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier == ident
    names = ("q", "m_r", "m_c", "w", "eta", "eta_dot")
    assert [d.variable.name for d in md.derivatives] == [f"der(x.{n})" for n in names]
    assert [d.variable.derivative.name for d in md.derivatives] == [f"x.{n}" for n in names]
    assert md.numberOfEventIndicators == 1
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    units = {u.get("name") for u in root.iter("Unit")}
    if ident == "IPMC3":  # FMI 3.0: the variable's own element, `derivative` is the state's value reference
        states = {v.get("name"): v for v in root.find("ModelVariables") if v.get("name").startswith(("x.", "der("))}
        vr = {v.get("valueReference"): k for k, v in states.items()}
        assert all(vr[v.get("derivative")] == k[4:-1] for k, v in states.items() if k.startswith("der("))
        assert [e.get("valueReference") for e in root.iter("EventIndicator")] == [states["x.m_r"].get(
            "valueReference")]
        assert root.find("ModelExchange").get("needsCompletedIntegratorStep") == "false"
    else:
        states = {sv.get("name"): sv.find("Real") for sv in root.iter("ScalarVariable") if sv.get("name").startswith(
            ("x.", "der(x."))}
    assert len(states) == 12 and {v.get("unit") for v in states.values()} <= units


@pytest.mark.parametrize("ident", PLANTS)
def test_the_step_integrated_by_the_host_is_the_co_simulation_step(fmu_dir, ident):
    """The 171.4 mV step for 40 s: CVode (rtol 1e-10) on the derivatives against the FMU's own 1 ms steps."""
    path = fmu_dir / f"{ident}.fmu"
    kw = {"start_values": {"V": 0.1714}, "stop_time": 40.0, "output_interval": 1e-3}
    me, cs = _run(path, "ModelExchange", **kw), _run(path, "CoSimulation", **kw)
    assert len(me) == len(cs) and np.allclose(me["time"], cs["time"], rtol=0, atol=1e-9)
    for name in ("y_tip", "i"):
        error = np.max(np.abs(me[name] - cs[name])) / np.max(np.abs(cs[name]))
        assert error < 1e-6, (name, error)
    assert cs["y_tip"][-1] == pytest.approx(4.4998e-3, rel=1e-4)  # the README's figure


@pytest.mark.slow  # 2000 input events through CVode: ~6 s
@pytest.mark.parametrize("ident", PLANTS)
def test_the_sine_integrated_by_the_host_is_the_co_simulation_sine(fmu_dir, ident):
    """The thesis's 150 mV, 0.6 Hz sine, held every 10 ms (input events), 20 s: within 1e-5 of the peak."""
    h, hold, T = 1e-3, 1e-2, 20.0
    tk = np.arange(0.0, T, hold)
    times = np.repeat(np.r_[tk, T], 2)[1:-1]  # each value from tk to tk + hold: a step at every tk
    volts = np.repeat(0.15 * np.sin(2 * np.pi * 0.6 * tk), 2)
    signal = np.array(list(zip(times, volts, strict=True)), dtype=[("time", float), ("V", float)])
    path = fmu_dir / f"{ident}.fmu"
    me = _run(path, "ModelExchange", input=signal, stop_time=T, output_interval=h)
    cs = _run(path, "CoSimulation", input=signal, stop_time=T, output_interval=h)
    at = np.searchsorted(me["time"], cs["time"] - 1e-9)  # ME's first row at each instant (before the event there)
    assert np.all(np.abs(me["time"][at] - cs["time"]) < 1e-9)
    for name in ("y_tip", "i"):
        error = np.max(np.abs(me[name][at] - cs[name])) / np.max(np.abs(cs[name]))
        assert error < 1e-5, (name, error)


# the lines both fault children begin with: the FMU, its messages, a call's outcome, a call from the library
CHILD_PRELUDE = textwrap.dedent(r"""
    import ctypes, json, math, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    path = sys.argv[1]
    md = read_model_description(path)
    where = extract(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    messages, results = [], {}

    def attempt(label, call):
        before = len(messages)
        try:
            call()
            results[label] = ("ok", "")
        except FMICallException as e:
            results[label] = (int(e.status), messages[before] if len(messages) > before else "")

    def raw(fmu, name, argtypes, *args):  # a call fmpy does not offer, or with NULL pointers: from the library
        fn = getattr(fmu.dll, name)
        fn.argtypes, fn.restype = [ctypes.c_void_p, *argtypes], ctypes.c_int
        status = fn(fmu.component, *args)
        if status:
            raise FMICallException(name, status)
""")

FAULTS = CHILD_PRELUDE + textwrap.dedent(r"""
    from fmpy.fmi2 import FMU2Model, FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    def logger(component, name, status, category, message):
        messages.append(message.decode())

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory, callbacks.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory

    def make(kind=FMU2Model, **start):
        f = kind(guid=md.guid, unzipDirectory=where, modelIdentifier="IPMC_native", instanceName="me")
        f.instantiate(loggingOn=False, callbacks=callbacks)
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        for k, v in start.items():
            (f.setInteger if isinstance(v, int) else f.setReal)([vr[k]], [v])
        return f

    D6 = ctypes.c_double * 6
    x, z = D6(), (ctypes.c_double * 1)()
    fresh = FMU2Model(guid=md.guid, unzipDirectory=where, modelIdentifier="IPMC_native", instanceName="fresh")
    fresh.instantiate(loggingOn=False, callbacks=callbacks)
    attempt("setTime before initialisation", lambda: fresh.setTime(0.1))
    attempt("enterContinuousTimeMode before initialisation", fresh.enterContinuousTimeMode)
    attempt("getDerivatives before initialisation", lambda: fresh.getDerivatives(x, 6))
    f = make()
    attempt("setContinuousStates in initialisation mode", lambda: f.setContinuousStates(x, 6))
    f.exitInitializationMode()
    attempt("doStep on a Model Exchange instance",
            lambda: raw(f, "fmi2DoStep", [ctypes.c_double, ctypes.c_double, ctypes.c_int], 0.0, 1e-3, 1))
    attempt("completedIntegratorStep in event mode",
            lambda: f.fmi2CompletedIntegratorStep(f.component, 1, ctypes.byref(ctypes.c_int()),
                                                  ctypes.byref(ctypes.c_int())))
    attempt("newDiscreteStates with NULL", lambda: f.fmi2NewDiscreteStates(f.component, None))
    f.newDiscreteStates()
    f.enterContinuousTimeMode()
    attempt("newDiscreteStates in continuous-time mode", f.newDiscreteStates)
    attempt("getDerivatives, 5 of 6", lambda: f.getDerivatives(x, 5))
    attempt("getDerivatives, NULL", lambda: f.fmi2GetDerivatives(f.component, None, 6))
    attempt("getContinuousStates, 7 of 6", lambda: f.getContinuousStates((ctypes.c_double * 7)(), 7))
    attempt("getEventIndicators, 2 of 1", lambda: f.getEventIndicators((ctypes.c_double * 2)(), 2))
    attempt("getNominalsOfContinuousStates, NULL", lambda: f.fmi2GetNominalsOfContinuousStates(f.component, None, 6))
    attempt("setContinuousStates, NULL", lambda: f.fmi2SetContinuousStates(f.component, None, 6))
    attempt("setContinuousStates, NaN", lambda: f.setContinuousStates(D6(0, float("nan"), 0, 0, 0, 0), 6))
    attempt("setContinuousStates, inf", lambda: f.setContinuousStates(D6(float("inf"), 0, 0, 0, 0, 0), 6))
    attempt("setContinuousStates, 1e300", lambda: f.setContinuousStates(D6(0, 0, 0, 1e300, 0, 0), 6))
    attempt("setTime NaN", lambda: f.setTime(float("nan")))
    f.setTime(0.5)
    f.completedIntegratorStep()
    f.enterEventMode()
    f.newDiscreteStates()
    f.enterContinuousTimeMode()
    attempt("setTime back before the last event", lambda: f.setTime(0.25))
    f.setContinuousStates(D6(1e-3, 0.5, 0.5, 1e-4, 1e-3, 0.0), 6)
    f.getDerivatives(x, 6)
    f.setContinuousStates(D6(1e-3, 11.0, 11.0, 0, 0, 0), 6)  # finite, but no strip's: R_s and C divide by 0
    attempt("getDerivatives at a state no strip has", lambda: f.getDerivatives(x, 6))
    attempt("getReal at a state no strip has", lambda: f.getReal([vr["y_tip"]]))
    f.setContinuousStates(D6(1e-3, 0.5, 0.5, 1e-4, 1e-3, 0.0), 6)
    results["recovers"] = ("ok", [list(f.getReal([vr["y_tip"], vr["i"]]))])
    cs = make(FMU2Slave)
    cs.exitInitializationMode()
    attempt("setTime on a co-simulation instance", lambda: raw(cs, "fmi2SetTime", [ctypes.c_double], 0.1))
    attempt("getDerivatives on a co-simulation instance",
            lambda: raw(cs, "fmi2GetDerivatives", [ctypes.c_void_p, ctypes.c_size_t], ctypes.addressof(x), 6))
    v = make(variant=1)
    attempt("a tip-model variant in Model Exchange", v.exitInitializationMode)
    print(json.dumps(results))
""")


@pytest.mark.parametrize("label,message", [
    ("setTime before initialisation", "fmi2SetTime is allowed only after initialisation"),
    ("enterContinuousTimeMode before initialisation", "is allowed only in event mode"),
    ("getDerivatives before initialisation", "is allowed only from initialisation on"),
    ("setContinuousStates in initialisation mode", "is allowed only after initialisation"),
    ("doStep on a Model Exchange instance", "the instance was made for Model Exchange"),
    ("completedIntegratorStep in event mode", "is allowed only in continuous-time mode"),
    ("newDiscreteStates with NULL", "NULL fmi2EventInfo pointer"),
    ("newDiscreteStates in continuous-time mode", "is allowed only in event mode"),
    ("getDerivatives, 5 of 6", "5 derivatives, but this FMU has 6"),
    ("getDerivatives, NULL", "NULL array for 6 derivatives"),
    ("getContinuousStates, 7 of 6", "7 states, but this FMU has 6"),
    ("getEventIndicators, 2 of 1", "2 event indicators, but this FMU has 1"),
    ("getNominalsOfContinuousStates, NULL", "NULL array for 6 nominals"),
    ("setContinuousStates, NULL", "NULL array for 6 states"),
    ("setContinuousStates, NaN", "state 1 = nan is not finite"),
    ("setContinuousStates, inf", "state 0 = inf is not finite"),
    ("setContinuousStates, 1e300", "is not a state of this plant"),
    ("setTime NaN", "time nan s is not finite"),
    ("setTime back before the last event", "goes back before the last event"),
    ("getDerivatives at a state no strip has", "not finite at"),
    ("getReal at a state no strip has", "the outputs are not finite at the states"),
    ("setTime on a co-simulation instance", "the instance was made for co-simulation"),
    ("getDerivatives on a co-simulation instance", "the instance was made for co-simulation"),
    ("a tip-model variant in Model Exchange", "variant = 1 (chapter4): Model Exchange has the physics tip model"),
])
def test_a_model_exchange_call_a_host_gets_wrong_is_an_error_with_a_message(me_faults, label, message):
    status, logged = me_faults[label]
    assert status == 3 and message in logged, (label, status, logged)


@pytest.fixture(scope="module")
def me_faults(fmu_dir):
    r = subprocess.run([sys.executable, "-c", FAULTS, str(fmu_dir / "IPMC_native.fmu")], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]  # no crash of the host
    results = json.loads(r.stdout.strip().splitlines()[-1])
    y, i = results["recovers"][1][0]  # after the bad states, good ones give finite outputs again
    assert np.isfinite(y) and np.isfinite(i)
    return results


FAULTS3 = CHILD_PRELUDE + textwrap.dedent(r"""
    from fmpy.fmi3 import FMU3Model, FMU3Slave

    def log(env, status, category, message):
        messages.append(message.decode())

    def make(kind=FMU3Model, **start):
        f = kind(guid=md.guid, unzipDirectory=where, modelIdentifier="IPMC3", instanceName="me3")
        f.instantiate(loggingOn=False, logMessage=log)
        f.enterInitializationMode(startTime=0.0)
        for k, v in start.items():
            (f.setInt32 if isinstance(v, int) else f.setFloat64)([vr[k]], [v])
        return f

    D6 = ctypes.c_double * 6
    x = D6()
    P, B = ctypes.c_void_p, ctypes.c_bool
    fresh = FMU3Model(guid=md.guid, unzipDirectory=where, modelIdentifier="IPMC3", instanceName="fresh")
    fresh.instantiate(loggingOn=False, logMessage=log)
    attempt("setTime before initialisation", lambda: fresh.setTime(0.1))
    attempt("derivatives before initialisation", lambda: fresh.getContinuousStateDerivatives(x, 6))
    f = make()
    attempt("setContinuousStates in initialisation mode", lambda: f.setContinuousStates(x, 6))
    f.exitInitializationMode()
    attempt("doStep on a Model Exchange instance", lambda: raw(
        f, "fmi3DoStep", [ctypes.c_double, ctypes.c_double, B, P, P, P, P], 0.0, 1e-3, True,
        *(ctypes.addressof(b) for b in (B(), B(), B(), ctypes.c_double()))))
    attempt("completedIntegratorStep in event mode", f.completedIntegratorStep)
    attempt("updateDiscreteStates with NULL", lambda: raw(f, "fmi3UpdateDiscreteStates", [P] * 6, *[None] * 6))
    attempt("getNumberOfContinuousStates with NULL", lambda: raw(f, "fmi3GetNumberOfContinuousStates", [P], None))
    results["numbers"] = ("ok", [f.getNumberOfContinuousStates(), f.getNumberOfEventIndicators()])
    f.updateDiscreteStates()
    f.enterContinuousTimeMode()
    attempt("updateDiscreteStates in continuous-time mode", f.updateDiscreteStates)
    attempt("derivatives, 5 of 6", lambda: f.getContinuousStateDerivatives(x, 5))
    attempt("derivatives, NULL", lambda: raw(f, "fmi3GetContinuousStateDerivatives", [P, ctypes.c_size_t], None, 6))
    attempt("getEventIndicators, 2 of 1", lambda: f.getEventIndicators((ctypes.c_double * 2)(), 2))
    attempt("setContinuousStates, NaN", lambda: f.setContinuousStates(D6(0, float("nan"), 0, 0, 0, 0), 6))
    attempt("setContinuousStates, 1e300", lambda: f.setContinuousStates(D6(0, 0, 0, 1e300, 0, 0), 6))
    attempt("setTime NaN", lambda: f.setTime(float("nan")))
    f.setTime(0.5)
    f.completedIntegratorStep()
    f.enterEventMode()
    f.updateDiscreteStates()
    f.enterContinuousTimeMode()
    attempt("setTime back before the last event", lambda: f.setTime(0.25))
    results["time"] = ("ok", f.getFloat64([vr["time"]]))
    f.setContinuousStates(D6(1e-3, 11.0, 11.0, 0, 0, 0), 6)
    attempt("derivatives at a state no strip has", lambda: f.getContinuousStateDerivatives(x, 6))
    f.setContinuousStates(D6(1e-3, 0.5, 0.5, 1e-4, 1e-3, 0.0), 6)
    results["recovers"] = ("ok", f.getFloat64([vr["y_tip"], vr["i"]]))
    cs = make(FMU3Slave)
    cs.exitInitializationMode()
    attempt("setTime on a co-simulation instance", lambda: raw(cs, "fmi3SetTime", [ctypes.c_double], 0.1))
    attempt("enterEventMode on a co-simulation instance", lambda: raw(cs, "fmi3EnterEventMode", []))
    attempt("getNumberOfContinuousStates on a co-simulation instance",
            lambda: raw(cs, "fmi3GetNumberOfContinuousStates", [P], ctypes.addressof(ctypes.c_size_t())))
    v = make(variant=1)
    attempt("a tip-model variant in Model Exchange", v.exitInitializationMode)
    print(json.dumps(results))
""")


@pytest.fixture(scope="module")
def me3_faults(fmu_dir):
    r = subprocess.run([sys.executable, "-c", FAULTS3, str(fmu_dir / "IPMC3.fmu")], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]  # no crash of the host
    results = json.loads(r.stdout.strip().splitlines()[-1])
    assert results["numbers"][1] == [6, 1] and results["time"][1] == [0.5]
    assert np.all(np.isfinite(results["recovers"][1]))
    return results


@pytest.mark.parametrize("label,message", [
    ("setTime before initialisation", "fmi3SetTime is allowed only after initialisation"),
    ("derivatives before initialisation", "fmi3GetContinuousStateDerivatives is allowed only from initialisation"),
    ("setContinuousStates in initialisation mode", "fmi3SetContinuousStates is allowed only after initialisation"),
    ("doStep on a Model Exchange instance", "fmi3DoStep: the instance was made for Model Exchange"),
    ("completedIntegratorStep in event mode", "is allowed only in continuous-time mode"),
    ("updateDiscreteStates with NULL", "fmi3UpdateDiscreteStates: a NULL output pointer"),
    ("getNumberOfContinuousStates with NULL", "fmi3GetNumberOfContinuousStates: NULL output pointer"),
    ("updateDiscreteStates in continuous-time mode", "fmi3UpdateDiscreteStates is allowed only in event mode"),
    ("derivatives, 5 of 6", "fmi3GetContinuousStateDerivatives: 5 derivatives, but this FMU has 6"),
    ("derivatives, NULL", "NULL array for 6 derivatives"),
    ("getEventIndicators, 2 of 1", "2 event indicators, but this FMU has 1"),
    ("setContinuousStates, NaN", "state 1 = nan is not finite"),
    ("setContinuousStates, 1e300", "is not a state of this plant"),
    ("setTime NaN", "time nan s is not finite"),
    ("setTime back before the last event", "goes back before the last event"),
    ("derivatives at a state no strip has", "not finite at"),
    ("setTime on a co-simulation instance", "made by fmi3InstantiateCoSimulation"),
    ("enterEventMode on a co-simulation instance", "has no event mode in co-simulation"),
    ("getNumberOfContinuousStates on a co-simulation instance", "need fmi3InstantiateModelExchange"),
    ("a tip-model variant in Model Exchange", "Model Exchange has the physics tip model"),
])
def test_an_fmi3_model_exchange_call_a_host_gets_wrong_is_an_error_with_a_message(me3_faults, label, message):
    status, logged = me3_faults[label]
    assert status == 3 and message in logged, (label, status, logged)
