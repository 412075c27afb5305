"""A closed loop wired by hand in fmpy, as a user writes it: IPMC_MPC.fmu and one plant FMU, nothing else.

Run as a child process (tests/test_hand_wired.py): `python fmpy_loop.py DIST PLANT COUPLING [mpc.k=v|plant.k=v ...]`
prints one JSON line with the tip deflection at the end of every step and IPMC_MPC's solver failures.
tests/test_fmusim.py calls its run_loop in-process for what IPMC_MPC was given and commanded at each step.
COUPLING gauss-seidel: the controller steps, its command goes to the plant, the plant steps; jacobi: both step on
the values of the last communication point.  The plant's current reaches IPMC_MPC as `i` when the controller's R_series
is 0, as `v_shunt` otherwise (what the FMUs' modelDescription says to connect).
"""
from __future__ import annotations

import json
import sys

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave


def open_slave(path: str, start: dict):
    """An initialised co-simulation slave of an FMI 2.0 or 3.0 FMU, its value references and get/set of reals."""
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    ident = md.coSimulation.modelIdentifier
    fmi3 = md.fmiVersion.startswith("3")
    s = (FMU3Slave if fmi3 else FMU2Slave)(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=ident,
                                           instanceName=ident)
    s.instantiate(loggingOn=True)
    if fmi3:
        s.enterInitializationMode(startTime=0.0)
        set_int, get, set_ = s.setInt32, s.getFloat64, s.setFloat64
    else:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        set_int, get, set_ = s.setInteger, s.getReal, s.setReal
    for k, v in start.items():
        (set_int if isinstance(v, int) else set_)([vr[k]], [v])
    s.exitInitializationMode()
    return s, vr, get, set_


def run_loop(dist: str, plant_name: str, coupling: str, starts: dict, n: int, h: float = 1e-3) -> tuple:
    """n steps of h of the loop, from the start values starts["mpc"] and starts["plant"]: per step (t, the y_meas
    and the current IPMC_MPC is given, its V_cmd, the plant's y_tip after the step), and IPMC_MPC's solver
    failures."""
    mpc, mv, mget, mset = open_slave(f"{dist}/IPMC_MPC.fmu", starts["mpc"])
    plant, pv, pget, pset = open_slave(f"{dist}/{plant_name}.fmu", starts["plant"])
    current = "i" if starts["mpc"].get("R_series", 0.0) == 0.0 else "v_shunt"  # what IPMC_MPC reads
    y, i, V = 0.0, 0.0, 0.0
    rows = np.empty((n, 5))
    for k in range(n):
        t = k * h
        mset([mv["y_meas"], mv[current]], [y, i])
        rows[k, :3] = t, y, i
        if coupling == "jacobi":
            pset([pv["V"]], [V])  # the command of the last communication point
            mpc.doStep(t, h)
            plant.doStep(t, h)
            V = mget([mv["V_cmd"]])[0]
        else:
            mpc.doStep(t, h)
            V = mget([mv["V_cmd"]])[0]
            pset([pv["V"]], [V])
            plant.doStep(t, h)
        y, i = pget([pv["y_tip"], pv[current]])
        rows[k, 3:] = V, y
    failures = int(mpc.getInteger([mv["solver_failures"]])[0])
    for s in (mpc, plant):
        s.terminate()
        s.freeInstance()
    return rows, failures


def main(dist: str, plant_name: str, coupling: str, changes: list) -> dict:
    """Run the 20 s sine of the thesis through the hand-wired loop at 1 ms steps."""
    starts = {"mpc": {"scenario": 2}, "plant": {}}
    for c in changes:
        key, value = c.split("=")
        who, name = key.split(".")
        starts[who][name] = float(value)
    rows, failures = run_loop(dist, plant_name, coupling, starts, 20000)
    return {"y_tip": rows[:, 4].tolist(), "failures": failures}


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:])))
