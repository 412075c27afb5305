"""The closed-loop SSPs (driver, IPMC_native, sensor, IPMC_MPC) as shipped, in fmpy.ssp, libcosim, Ecos and OMSimulator.

Every one of these hosts steps Jacobi-style: each connection delays its signal by one communication step, and
IPMC_MPC.fmu in the SSPs predicts over those delays (its delay_y, delay_u).  Two references: step for step,
`ipmc control --plant native --coupling jacobi` (the same loop, delays and compensation, in the Python master);
for the tracking, issue #22's: the RMS of the default, Gauss-Seidel `ipmc control --plant native` within 0.1 um.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from io import BytesIO

import numpy as np
import pytest
from hosts import SSP_HOST_MODULES, omsimulator, omsimulator_run, ssp_host_missing, ssp_trajectory

from ipmc_fmu.controller.experiments.closed_loop import run, tracking_rms
from ipmc_fmu.fmu_src.build.ssp import CLOSED_LOOP_FILES, closed_loop_bench, start_values
from ipmc_fmu.models.experiments import CLOSED_LOOP

SSD = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"


def _starts(fmu_bytes: bytes) -> dict:
    with zipfile.ZipFile(BytesIO(fmu_bytes)) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return {sv.get("name"): sv[0].get("start") for sv in root.iter("ScalarVariable")}


@pytest.mark.parametrize("scenario", list(CLOSED_LOOP_FILES))
def test_the_closed_loop_ssp_holds_the_four_fmus_wired_in_a_loop_with_the_bench_values(fmu_dir, scenario):
    """Components, connections, bindings; each FMU copy starts with the bench's values (for fmpy.ssp)."""
    from fmpy.ssp.ssd import read_ssd

    path = fmu_dir / CLOSED_LOOP_FILES[scenario]
    ssd = read_ssd(str(path), validate=True)  # against the SSP 1.0 schema
    assert sorted(c.name for c in ssd.system.elements) == ["driver", "ipmc", "mpc", "sensor"]
    links = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    assert links == {("mpc", "V_cmd", "driver", "V_cmd"), ("driver", "V", "ipmc", "V"),
                     ("ipmc", "y_tip", "sensor", "y"), ("sensor", "y_meas", "mpc", "y_meas"),
                     ("ipmc", "v_shunt", "mpc", "v_shunt")}
    bench = closed_loop_bench(scenario)
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
        assert float(root.find(f"{SSD}DefaultExperiment").get("stopTime")) == CLOSED_LOOP[scenario]["stop_time"]
        for comp in root.iter(f"{SSD}Component"):
            name = comp.get("name")
            starts = _starts(z.read(comp.get("source")))
            for var, value in start_values(bench, name).items():
                assert float(starts[var]) == value, (name, var, starts[var])
            binding = comp.find(f"{SSD}ParameterBindings/{SSD}ParameterBinding")
            assert binding is not None and binding.get("source") in z.namelist(), name
    assert start_values(bench, "mpc")["scenario"] == {"step": 1, "sine": 2}[scenario]


@pytest.fixture(scope="module")
def python_runs(fmu_dir):
    """`ipmc control --plant native` of each scenario, coupled as the SSP hosts couple, and as it does by default."""
    return {(s, c): run(fmu_dir, scenario=s, controller="mpc", plant="native", coupling=c)
            for s in CLOSED_LOOP_FILES for c in ("jacobi", "gauss-seidel")}


def _check_host(host: str, y: np.ndarray, scenario: str, python_runs) -> None:
    ref_run, gs_run = python_runs[(scenario, "jacobi")], python_runs[(scenario, "gauss-seidel")]
    t, ref = ref_run.columns["time"], ref_run.columns["y_ref"]
    assert len(y) == len(t), (host, len(y), len(t))
    rms = tracking_rms(t, y, ref)
    print(f"{host} {scenario}: RMS {rms * 1e6:.4f} um; ipmc control --coupling jacobi "
          f"{ref_run.summary['rms_error_m'] * 1e6:.4f} um, gauss-seidel {gs_run.summary['rms_error_m'] * 1e6:.4f} um")
    assert np.max(np.abs(y - ref_run.columns["y_tip"])) < 1e-9, host  # the same loop, step for step
    assert abs(rms - gs_run.summary["rms_error_m"]) < 0.1e-6, (host, rms)  # tracks as `ipmc control` does


@pytest.mark.slow
@pytest.mark.parametrize("scenario", list(CLOSED_LOOP_FILES))
@pytest.mark.parametrize("host", list(SSP_HOST_MODULES))
def test_the_closed_loop_ssp_runs_as_shipped_and_tracks_as_ipmc_control(fmu_dir, python_runs, host, scenario):
    reason = ssp_host_missing(host)
    if reason:
        pytest.skip(f"host {host}: {reason}")
    stop = CLOSED_LOOP[scenario]["stop_time"]
    y = ssp_trajectory(fmu_dir / CLOSED_LOOP_FILES[scenario], host, stop, "ipmc", "y_tip")
    _check_host(host, y, scenario, python_runs)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", list(CLOSED_LOOP_FILES))
def test_the_closed_loop_ssp_runs_as_shipped_in_omsimulator(fmu_dir, python_runs, scenario, tmp_path):
    exe = omsimulator()
    if not exe:
        pytest.skip("OMSimulator is not installed (build v2.1.3 from source, or set IPMC_OMSIMULATOR)")
    head, table = omsimulator_run(exe, fmu_dir / CLOSED_LOOP_FILES[scenario], tmp_path)
    assert table[-1, 0] == pytest.approx(CLOSED_LOOP[scenario]["stop_time"], abs=1e-9)  # the SSD's stop time
    # one row per communication point (the last of any repeated time: OMSimulator also writes event rows)
    t = np.round(table[:, 0], 9)
    last = np.r_[t[1:] != t[:-1], True]
    times, y = t[last][1:], table[last, head.index("ipmc.y_tip")][1:]  # without t = 0
    assert np.allclose(times, python_runs[(scenario, "jacobi")].columns["time"], rtol=0, atol=1e-9)
    _check_host("OMSimulator", y, scenario, python_runs)


@pytest.mark.slow
def test_fmpy_ssp_labels_each_step_with_its_start_time_as_the_readme_says(fmu_dir):
    """The README's note for scoring a closed-loop SSP run in fmpy.ssp: rows at the step's start, 1 s by default."""
    from fmpy.ssp.simulation import simulate_ssp

    path = str(fmu_dir / CLOSED_LOOP_FILES["sine"])
    assert len(simulate_ssp(path, step_size=1e-3)["time"]) == 1000  # its own default stop time, not the SSP's
    r = simulate_ssp(path, stop_time=CLOSED_LOOP["sine"]["stop_time"], step_size=1e-3)
    t, y = r["time"], r["ipmc.y_tip"]
    from ipmc_fmu.controller.control.scenarios import sine as sine_scenario

    sine = sine_scenario().reference
    naive = tracking_rms(t, y, np.array([sine(v) for v in t]))
    aligned = tracking_rms(t + 1e-3, y, np.array([sine(v + 1e-3) for v in t]))
    assert naive == pytest.approx(7.9e-6, abs=0.1e-6) and aligned == pytest.approx(0.230e-6, abs=0.005e-6)
