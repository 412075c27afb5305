"""Every FMI 2.0 FMU of the project in the FMU Compliance Checker (modelica-tools/FMUComplianceChecker, the last
release before it was discontinued, on FMI Library 2.0.3; FMI 1.0 and 2.0 only, so not IPMC3.fmu): its checks of
the model description and its simulation of each interface report no warning and no error, and its Model Exchange
run of the 171.4 mV step (forward Euler at 1e-4 s) follows the co-simulation FMU.

The checker is built from source (`cmake -DFMUCHK_INSTALL_PREFIX=/opt/fmuchecker <checker>`, with FMI Library
2.0.3 unpacked in its FMIL folder); where it is absent the tests skip.
"""
from __future__ import annotations

import csv
import subprocess

import numpy as np
import pytest
from fmpy import simulate_fmu
from hosts import fmu_checker

CASES = [("IPMC_native", "me"), ("IPMC_native", "cs"), ("IPMC", "cs"), ("IPMC_MPC", "cs"), ("LaserSensor", "cs"),
         ("VoltageDriver", "cs"), ("LaserSensor_native", "cs"), ("VoltageDriver_native", "cs")]


def _check(fmu, kind, tmp_path, stop=0.5, h=1e-3, inputs=None) -> tuple:
    exe = fmu_checker()
    if not exe:
        pytest.skip("the FMU Compliance Checker is not installed (build it from source, or set IPMC_FMUCHECK)")
    args = [exe, "-k", kind, "-s", str(stop), "-h", str(h), "-n", str(round(stop / 1e-3)), "-o",
            str(tmp_path / "out.csv"), "-f", "-l", "3"]  # output every 1 ms
    if inputs:
        (tmp_path / "in.csv").write_text(inputs, encoding="utf-8")
        args += ["-i", str(tmp_path / "in.csv")]
    r = subprocess.run([*args, str(fmu)], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    report = r.stdout + r.stderr
    return r.returncode, report, list(csv.reader((tmp_path / "out.csv").open()))


@pytest.mark.parametrize("ident,kind", CASES)
def test_the_compliance_checker_reports_no_warning_and_no_error(fmu_dir, tmp_path, ident, kind):
    code, report, rows = _check(fmu_dir / f"{ident}.fmu", kind, tmp_path)
    assert code == 0, report[-3000:]
    summary = report[report.index("Checker reported"):]
    assert "0 Warning(s)" in summary and "0 Error(s)" in summary, report[-3000:]
    assert len(rows) >= 500  # it simulated to the stop time


def test_the_checkers_model_exchange_run_of_the_step_follows_co_simulation(fmu_dir, tmp_path):
    fmu = fmu_dir / "IPMC_native.fmu"
    code, report, rows = _check(fmu, "me", tmp_path, stop=2.0, h=1e-4,
                                inputs='"time","V"\n0,0.1714\n40,0.1714\n')
    assert code == 0, report[-3000:]
    head, data = rows[0], np.array([[float(v) for v in row] for row in rows[1:]])
    cs = simulate_fmu(str(fmu), stop_time=2.0, output_interval=1e-3, start_values={"V": 0.1714},
                      output=["y_tip", "i"])
    t = data[:, 0]  # its output instants drift by up to a step (it adds up its 1e-4 s steps): interpolated
    assert len(t) > 1900 and t[-1] == pytest.approx(2.0, abs=2e-4) and np.all(np.diff(t) >= 0)
    for name in ("y_tip", "i"):
        error = np.max(np.abs(np.interp(cs["time"], t, data[:, head.index(name)]) - cs[name])) / np.max(
            np.abs(cs[name]))
        assert error < 1e-3, (name, error)  # forward Euler at 1e-4 s: measured 1.3e-4 and 3.6e-6
