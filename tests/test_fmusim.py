"""IPMC_native.fmu (FMI 2.0) and IPMC3.fmu (FMI 3.0) in fmusim, the simulator of modelica/Reference-FMUs.

fmusim is built from the Reference FMUs' source (tag v0.0.39, the last with it; libxml2, zlib/minizip and
sundials from the distribution); where it is absent ($IPMC_FMUSIM, PATH, /opt/fmusim) the tests skip.
"""
from __future__ import annotations

import csv
import subprocess

import numpy as np
import pytest
from fmpy import simulate_fmu
from hosts import fmusim


def _fmusim(fmu, out, stop=2.0, variables=("y_tip", "i")) -> dict:
    exe = fmusim()
    if not exe:
        pytest.skip("fmusim is not installed (build it from modelica/Reference-FMUs v0.0.39, or set IPMC_FMUSIM)")
    args = [exe, "--interface-type", "cs", "--stop-time", str(stop), "--output-interval", "1e-3",
            "--start-value", "V", "0.1714", "--start-value", "R_series", "10", "--output-file", str(out)]
    for v in variables:
        args += ["--output-variable", v]
    r = subprocess.run(args + [str(fmu)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-2000:])
    with open(out, newline="") as fh:
        rows = list(csv.reader(fh))
    return {name: np.array([float(row[k]) for row in rows[1:]]) for k, name in enumerate(rows[0])}


@pytest.mark.parametrize("ident", ["IPMC_native", "IPMC3"])
def test_fmusim_runs_the_native_plant_with_fmpys_numbers(fmu_dir, tmp_path, ident):
    got = _fmusim(fmu_dir / f"{ident}.fmu", tmp_path / "out.csv")
    ref = simulate_fmu(str(fmu_dir / "IPMC_native.fmu"), stop_time=2.0, output_interval=1e-3, step_size=1e-3,
                       start_values={"V": 0.1714, "R_series": 10.0}, output=["y_tip", "i"])
    n = min(len(got["time"]), len(ref))
    assert n >= 2000 and np.allclose(got["time"][:n], ref["time"][:n], rtol=0, atol=1e-9)
    # fmusim takes h = t_(k+1) - t_k from accumulated times: within the last bits of the exact step (N6)
    assert np.allclose(got["y_tip"][:n], ref["y_tip"][:n], rtol=1e-11, atol=1e-18)
    assert np.allclose(got["i"][:n], ref["i"][:n], rtol=1e-11, atol=1e-18)
    assert got["y_tip"][n - 1] > 1e-4


def test_fmusim_gives_ipmc3_and_ipmc_native_the_same_bits(fmu_dir, tmp_path):
    a = _fmusim(fmu_dir / "IPMC3.fmu", tmp_path / "a.csv")
    b = _fmusim(fmu_dir / "IPMC_native.fmu", tmp_path / "b.csv")
    assert np.array_equal(a["y_tip"], b["y_tip"]) and np.array_equal(a["i"], b["i"])
