"""Runs the property-based FMU drivers in a child process, on every FMU: tests/fmu_fuzz.py (FMI 2.0, every FMU
through the one front), fmu_fuzz3.py (IPMC3, FMI 3.0)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["IPMC", "LaserSensor", "VoltageDriver", "IPMC_native", "LaserSensor_native",
                                  "VoltageDriver_native", "IPMC_MPC", "IPMC3"])
def test_random_call_sequences_never_crash_the_host(fmu_dir, tmp_path, kind):
    env = dict(os.environ, IPMC_FMU=str(fmu_dir / f"{kind}.fmu"), IPMC_FUZZ_KIND=kind)
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        str(Path(__file__).with_name("fmu_fuzz3.py" if kind == "IPMC3" else "fmu_fuzz.py"))],
                       capture_output=True, text=True, env=env, timeout=1200, cwd=tmp_path)
    assert r.returncode == 0, (r.returncode, r.stdout[-4000:], r.stderr[-2000:])  # < 0 would be a signal
    assert "1 passed" in r.stdout
