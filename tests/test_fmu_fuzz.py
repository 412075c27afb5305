"""Runs the property-based FMU drivers in a child process, on every FMU: tests/fmu_fuzz.py (FMI 2.0, every FMU through
the one front), fmu_fuzz3.py (IPMC3, FMI 3.0), fmu_fuzz_me.py (the Model Exchange interface of IPMC_native, FMI
2.0, and IPMC3, FMI 3.0)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["IPMC", "LaserSensor", "VoltageDriver", "IPMC_native", "LaserSensor_native",
                                  "VoltageDriver_native", "IPMC_MPC", "IPMC3", "IPMC_native ME", "IPMC3 ME"])
def test_random_call_sequences_never_crash_the_host(fmu_dir, tmp_path, kind):
    name = kind.split()[0]
    env = dict(os.environ, IPMC_FMU=str(fmu_dir / f"{name}.fmu"), IPMC_FUZZ_KIND=name,
               IPMC_FMI="3" if name == "IPMC3" else "2")
    driver = "fmu_fuzz_me.py" if kind.endswith(" ME") else "fmu_fuzz3.py" if name == "IPMC3" else "fmu_fuzz.py"
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "0",
                        str(Path(__file__).with_name(driver))],
                       capture_output=True, text=True, env=env, timeout=1200, cwd=tmp_path)
    assert r.returncode == 0, (r.returncode, r.stdout[-4000:], r.stderr[-2000:])  # < 0 would be a signal
    assert "1 passed" in r.stdout
