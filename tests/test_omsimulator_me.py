"""IPMC_native.fmu's Model Exchange interface in OMSimulator 2.1.3 (issue #31 point 2): the FMU in a strongly
coupled system (oms_system_sc), integrated by OMSimulator's CVode, against the FMU's own co-simulation at the same
instants.

OMSimulator is built from its source (v2.1.3 and its 3rdParty submodule; `cmake -S . -B build && cmake --build
build && cmake --install build` into /opt/omsimulator); where it is absent the tests skip. OMSimulator 2.1.3 loads
FMI 2.0 FMUs only (IPMC3.fmu: "unsupported FMI version"), so IPMC3's Model Exchange is validated in fmpy and fmusim.
"""
from __future__ import annotations

import csv
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu
from hosts import omsimulator

HERE = Path(__file__).parent
STATES = ("x.q", "x.m_r", "x.m_c", "x.w", "x.eta", "x.eta_dot")
LUA = """oms_setCommandLineOption("--suppressPath=true")
oms_setTempDirectory("./tmp")
oms_newModel("model")
oms_addSystem("model.root", oms_system_sc)
oms_addSubModel("model.root.ipmc", "{fmu}")
{extra}
oms_setSolver("model.root", oms_solver_sc_cvode)
oms_setTolerance("model.root", 1e-10, 1e-10)
oms_setVariableStepSize("model.root", 1e-6, 1e-12, 1e-3)
oms_setStopTime("model", {stop})
oms_setResultFile("model", "r.csv")
oms_instantiate("model")
oms_initialize("model")
oms_simulate("model")
oms_terminate("model")
oms_delete("model")
"""
SINE_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="SineSource" guid="{{5e2d7a4c-0b1f-4e43-9a35-1c6e1a0f5e11}}"
    numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="SineSource"/>
  <UnitDefinitions><Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="Hz"><BaseUnit s="-1"/></Unit></UnitDefinitions>
  <ModelVariables>
    <ScalarVariable name="y" valueReference="0" causality="output" variability="continuous"><Real unit="V"/>
    </ScalarVariable>
    <ScalarVariable name="A" valueReference="1" causality="parameter" variability="fixed"><Real start="0.15"
      unit="V"/></ScalarVariable>
    <ScalarVariable name="f" valueReference="2" causality="parameter" variability="fixed"><Real start="0.6"
      unit="Hz"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="1" dependencies=""/></Outputs></ModelStructure>
</fmiModelDescription>
"""


def _oms(work: Path, fmu: Path, stop: float, extra: str) -> dict:
    exe = omsimulator()
    if not exe:
        pytest.skip("OMSimulator is not installed (build OMSimulator v2.1.3 from source, or set IPMC_OMSIMULATOR)")
    (work / "run.lua").write_text(LUA.format(fmu=fmu, stop=stop, extra=extra), encoding="utf-8")
    r = subprocess.run([exe, "run.lua"], cwd=work, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "error:" not in r.stdout, r.stdout[-3000:] + r.stderr[-2000:]
    rows = list(csv.reader((work / "r.csv").open()))
    head = [h.strip().replace("model.root.ipmc.", "") for h in rows[0]]
    data = np.array([[float(v) for v in row] for row in rows[1:]])
    return {name: data[:, k] for k, name in enumerate(head)}


def _errors(me: dict, cs: np.ndarray, names) -> dict:
    """Error relative to each variable's peak in co-simulation, at every co-simulation instant (OMSimulator's first
    row there: the left limit of an event at that instant)."""
    at = np.minimum(np.searchsorted(me["time"], cs["time"] - 1e-9), len(me["time"]) - 1)
    assert np.all(np.abs(me["time"][at] - cs["time"]) < 1e-9)  # OMSimulator keeps its 1 ms grid through events
    return {n: float(np.max(np.abs(me[n][at] - cs[n])) / np.max(np.abs(cs[n]))) for n in names}


def test_omsimulator_integrates_the_step_as_the_co_simulation_steps_it(fmu_dir, tmp_path):
    """The 171.4 mV step, 40 s, the FMU alone in a strongly coupled system: within 1e-6 of the peak."""
    me = _oms(tmp_path, fmu_dir / "IPMC_native.fmu", 40.0, 'oms_setReal("model.root.ipmc.V", 0.1714)')
    cs = simulate_fmu(str(fmu_dir / "IPMC_native.fmu"), stop_time=40.0, output_interval=1e-3,
                      start_values={"V": 0.1714}, output=["y_tip", "i", *STATES])
    errors = _errors(me, cs, ("y_tip", "i", *STATES))
    assert max(errors["y_tip"], errors["i"]) < 1e-6, errors  # measured: 3.8e-8 and 5e-10
    assert max(errors.values()) < 1e-5, errors  # the states: x.eta_dot 1.3e-6, the others below 1e-9
    assert me["y_tip"][-1] == pytest.approx(4.4998e-3, rel=1e-4)


def _sine_source(work: Path) -> Path:
    """SineSource.fmu (tests/fmus/sine_source.c): y = 0.15 V sin(2 pi 0.6 Hz t), a Model Exchange FMU."""
    import fmpy

    lib = work / "SineSource.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-O2", "-I", str(Path(fmpy.__file__).parent / "c-code"),
                    str(HERE / "fmus" / "sine_source.c"), "-o", str(lib), "-lm"], check=True)
    fmu = work / "SineSource.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", SINE_MD)
        z.write(lib, "binaries/linux64/SineSource.so")
    return fmu


@pytest.mark.slow  # ~2 s in OMSimulator, a few in fmpy
def test_omsimulator_runs_the_sine_within_the_error_of_its_own_input_scheme(fmu_dir, tmp_path):
    """The thesis's 150 mV, 0.6 Hz sine from a Model Exchange source (tests/fmus/sine_source.c) connected to V in
    the same strongly coupled system, 20 s, against co-simulation at 1 ms with each step's mean input held (the
    midpoint rule: within 1.2e-5 of scipy's Radau on models.plant.rhs with the exact sine, rtol 1e-11).

    OMSimulator 2.1.3 does not reach the 1e-5 that fmpy and fmusim reach (issue #31 keeps that point open): its
    SystemSC::updateInputs sets every FMU's time back to the start of the communication step inside each
    right-hand side, so a connected input is held at its value there, and it calls CVode in CV_NORMAL mode without
    a stop time or a re-initialisation, so CVode's internal steps run past the communication point with the old
    input. Measured: 2.2e-3 on y_tip against the exact solution, 7.7e-4 against co-simulation with the input
    held at each step's start, whatever OMSimulator's step (1e-3 or 1e-4 s); the same with a table or
    oms_setReal between steps. The bound here is that scheme's error, so that a broken FMU still fails."""
    source = _sine_source(tmp_path)
    me = _oms(tmp_path, fmu_dir / "IPMC_native.fmu", 20.0,
              f'oms_addSubModel("model.root.sine", "{source}")\n'
              'oms_addConnection("model.root.sine.y", "model.root.ipmc.V")')
    h, T = 1e-3, 20.0
    tk = np.arange(0.0, T + h / 2, h)
    mean = 0.15 * (np.cos(2 * np.pi * 0.6 * tk[:-1]) - np.cos(2 * np.pi * 0.6 * tk[1:])) / (2 * np.pi * 0.6 * h)
    signal = np.array(list(zip(np.repeat(tk, 2)[1:-1], np.repeat(mean, 2), strict=True)),
                      dtype=[("time", float), ("V", float)])
    cs = simulate_fmu(str(fmu_dir / "IPMC_native.fmu"), stop_time=T, output_interval=h, input=signal,
                      output=["y_tip", *STATES])
    errors = _errors(me, cs, ("y_tip", *STATES))
    assert max(errors.values()) < 1e-2 and errors["y_tip"] < 3e-3, errors  # measured 2.2e-3 (y_tip), 8e-3
