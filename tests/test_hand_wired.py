"""IPMC_MPC.fmu wired by hand to each plant FMU in fmpy, on both FMUs' defaults (issue #31 point 3).

The loop a new user writes: the sine scenario chosen on the controller, everything else as the FMUs ship, the
plant's y_tip and current straight into IPMC_MPC (no sensor, no driver).  It must track as the shipped closed-loop
SSP does, whose figure is `ipmc control --plant native` (tests/test_closed_loop_ssp.py): within 0.1 um of its RMS.
A Jacobi master delays the command by one communication step, which no FMU can see: declared (delay_u = 1 ms) the
loop tracks as the SSP; left at the default it still tracks, at the cost the delay has (docs/model.md C3).
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ipmc_fmu.controller.experiments.closed_loop import run, tracking_rms

LOOP = Path(__file__).resolve().parent / "fmpy_loop.py"
PLANTS = ["IPMC", "IPMC_native", "IPMC3"]


@pytest.fixture(scope="module")
def reference(fmu_dir):
    """`ipmc control --plant native` on the sine: the RMS the closed-loop SSPs track with, and its reference."""
    r = run(fmu_dir, scenario="sine", controller="mpc", plant="native")
    return r.columns["time"], r.columns["y_ref"], r.summary["rms_error_m"]


def _loop(fmu_dir: Path, plant: str, coupling: str, *changes: str) -> dict:
    r = subprocess.run([sys.executable, str(LOOP), str(fmu_dir), plant, coupling, *changes], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def _rms(out: dict, reference) -> float:
    t, ref, _ = reference
    y = np.asarray(out["y_tip"])
    assert len(y) == len(t)
    return tracking_rms(t, y, ref)


@pytest.mark.slow  # a 20 s loop of 20000 steps per coupling in a child process
@pytest.mark.parametrize("plant", PLANTS)
def test_a_plant_wired_by_hand_to_the_mpc_on_their_defaults_tracks_as_the_closed_loop_ssp(fmu_dir, reference, plant):
    target = reference[2]
    gs = _rms(_loop(fmu_dir, plant, "gauss-seidel"), reference)
    jacobi = _rms(_loop(fmu_dir, plant, "jacobi", "mpc.delay_u=1e-3"), reference)
    plain = _loop(fmu_dir, plant, "jacobi")
    print(f"{plant}: Gauss-Seidel {gs * 1e6:.3f} um, Jacobi with delay_u {jacobi * 1e6:.3f} um, Jacobi on defaults "
          f"{_rms(plain, reference) * 1e6:.3f} um; the SSP's {target * 1e6:.3f} um")
    assert abs(gs - target) < 0.1e-6 and abs(jacobi - target) < 0.1e-6
    assert _rms(plain, reference) < 10e-6 and np.max(np.abs(plain["y_tip"])) < 3.02e-3 and plain["failures"] == 0


@pytest.mark.slow
def test_the_mpc_predicts_through_the_series_resistance_it_is_given(fmu_dir, reference):
    """R_series = 40 Ohm on both FMUs, the current read from v_shunt: it tracks; told 0 Ohm instead it does not."""
    told = _rms(_loop(fmu_dir, "IPMC_native", "gauss-seidel", "plant.R_series=40", "mpc.R_series=40"), reference)
    assert abs(told - reference[2]) < 0.1e-6, told
    # the plant's 40 Ohm unknown to the controller, the current still read right (as i): the model's error shows
    wrong = _rms(_loop(fmu_dir, "IPMC_native", "gauss-seidel", "plant.R_series=40"), reference)
    assert wrong > 3 * told, (wrong, told)
