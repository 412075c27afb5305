"""A parameter inside its declared range either works or is refused at initialisation by name, on every FMU, and
the Python and native twins agree on which and on the numbers (issue #31 point 4; tests/parameter_extremes.py in a
child process: 5e-324, +-1e-300, +-1e300, 0 and the bounds of every real parameter)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

DRIVER = Path(__file__).with_name("parameter_extremes.py")
FMUS = ["IPMC", "IPMC_native", "IPMC_MPC", "VoltageDriver", "VoltageDriver_native", "LaserSensor",
        "LaserSensor_native"]
TWINS = [("IPMC", "IPMC_native"), ("VoltageDriver", "VoltageDriver_native"), ("LaserSensor", "LaserSensor_native")]


@pytest.fixture(scope="module")
def extremes(fmu_dir):
    out = {}
    for ident in FMUS:
        r = subprocess.run([sys.executable, str(DRIVER), str(fmu_dir / f"{ident}.fmu")], capture_output=True,
                           text=True, timeout=600)
        assert r.returncode == 0, (ident, r.stderr[-3000:])  # no crash of the host
        out[ident] = json.loads(r.stdout.strip().splitlines()[-1])
    return out


@pytest.mark.parametrize("ident", FMUS)
def test_a_parameter_in_its_range_works_or_is_refused_by_name(extremes, ident):
    results = extremes[ident]
    assert len(results) >= 10, results  # the FMU has parameters and the extremes were tried
    wrong = {k: v[0] for k, v in results.items() if v[0] not in ("refused", "ran")}
    assert not wrong, wrong


@pytest.mark.parametrize("python,native", TWINS)
def test_the_twins_agree_on_every_extreme(extremes, python, native):
    a, b = extremes[python], extremes[native]
    # the one documented difference: the native sensor has no noise generator (noise_sigma must be 0)
    shared = sorted(k for k in set(a) & set(b) if not k.startswith("noise_sigma="))
    assert len(shared) >= 10
    for key in shared:
        assert a[key][0] == b[key][0], (key, a[key][0], b[key][0])
        if a[key][0] == "ran":
            assert np.allclose(a[key][1], b[key][1], rtol=1e-9, atol=1e-15), (key, a[key][1], b[key][1])
