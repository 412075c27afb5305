"""Tune the PID baseline on the nominal model: the rule behind `controller.control.controllers.PIDGains`.

usage: python benchmarks/tune_pid.py [--evaluations 400]

Rule: minimise the RMS tracking error (um) of the 20 s, 3 mm / 0.6 Hz sine plus that of the 4.5 mm step (both
after the 1 s start-up window the metrics leave out), plus 10 um per percent of step overshoot above 2 %, over
(kp, ki, kd, tf) in log coordinates, by Nelder-Mead from kp = 600 V/m, ki = 3e4 V/(m s), kd = 1 V s/m,
tf = 10 ms. The loop as the bench runs it: the PID at 10 ms on the ideal sensor reading, the plant (Table 1,
the 10 Ohm shunt) stepped at 1 ms by models.stepper, the voltage clamped to V_max. Deterministic: the limit
is a count of evaluations. Prints the gains and both errors.
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from ipmc_fmu.controller.control import scenarios
from ipmc_fmu.controller.control.controllers import PIDController, PIDGains
from ipmc_fmu.models.parameters import IPMCParams
from ipmc_fmu.models.stepper import PlantStepper

TS, H = 0.01, 1e-3
CASES = ((scenarios.sine(), 20.0), (scenarios.step(), 5.0))


def closed_loop(gains: PIDGains, scen: scenarios.Scenario, duration: float) -> np.ndarray:
    """Rows (t, y_tip, y_ref) of the PID loop on the nominal plant."""
    p = IPMCParams(R_series=10.0)
    plant = PlantStepper(p)
    pid = PIDController(scen.reference, TS, p.V_max, gains)
    y, rows, per = 0.0, [], int(round(TS / H))
    for k in range(int(round(duration / TS))):
        u = pid(k * TS, {"y_meas": y})
        for j in range(per):
            y = plant.advance(u, H).y_tip
            t = k * TS + (j + 1) * H
            rows.append((t, y, scen.reference(t)))
    return np.array(rows)


def errors(g: PIDGains) -> dict:
    """Per case: RMS error after 1 s (um) and peak (m)."""
    out = {}
    for scen, duration in CASES:
        r = closed_loop(g, scen, duration)
        after = r[:, 0] >= 1.0
        out[scen.name] = (1e6 * math.sqrt(float(np.mean((r[after, 1] - r[after, 2]) ** 2))), float(np.max(r[:, 1])))
    return out


def cost(theta: np.ndarray) -> float:
    """The rule's objective."""
    kp, ki, kd, tf = np.exp(theta)
    try:
        e = errors(PIDGains(kp=kp, ki=ki, kd=kd, tf=tf))
    except ValueError:  # the plant refused a non-finite state: an unstable loop
        return 1e9
    if not all(math.isfinite(v) for pair in e.values() for v in pair):
        return 1e9
    overshoot = 100 * (e["step"][1] / scenarios.STEP_HEIGHT - 1)
    return e["sine"][0] + e["step"][0] + 10.0 * max(0.0, overshoot - 2.0)


def main() -> int:
    from scipy.optimize import minimize

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--evaluations", type=int, default=400)
    args = ap.parse_args()
    start = np.log([600.0, 3.0e4, 1.0, 0.01])
    res = minimize(cost, start, method="Nelder-Mead", options={"maxfev": args.evaluations, "xatol": 1e-3,
                                                                "fatol": 1e-2})
    kp, ki, kd, tf = np.exp(res.x)
    print(f"gains: kp = {kp:.4g} V/m, ki = {ki:.4g} V/(m s), kd = {kd:.4g} V s/m, tf = {tf:.4g} s "
          f"({res.nfev} evaluations, cost {res.fun:.2f}; start {cost(start):.2f})")
    for name, (rms, peak) in errors(PIDGains(kp=kp, ki=ki, kd=kd, tf=tf)).items():
        print(f"{name}: RMS {rms:.1f} um, peak {1e3 * peak:.3f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
