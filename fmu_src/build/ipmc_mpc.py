"""Build IPMC_MPC.fmu: the controller (EKF + MPC) as a native FMI 2.0 co-simulation FMU, with no Python on the target.

The controller's C sources (`controller.control.c_controller.generate_sources`, handed in by the composition
root), its back end fmu_src/c/native/ipmc_mpc_backend.c and the co-simulation front (fmu_src/build/array_fmu.py)
compile into one library needing libc and libm only; the front's tables and modelDescription.xml are written
from one description, `variables`.

Timing: the FMU samples at its own sample time Ts (a constant of the build): in the first fmi2DoStep that starts
at or after each sample instant it reads its inputs, computes the command and holds it as its output until the
next sample, whatever the host's communication step.  A step longer than Ts samples once (the inputs only change
at communication points) and says so in a warning.
Reference preview over the horizon: `scenario` 1 (step) and 2 (sine) generate it inside the FMU, exactly as the
Python master's scenarios; `scenario` 0 takes the input y_ref and holds it over the horizon.
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Optional

from .array_fmu import NativeFMU, Var, documentation
from .array_fmu import build as build_native_fmu
from .sources import NATIVE

BACKEND = NATIVE / "ipmc_mpc_backend.c"
IDENT = "IPMC_MPC"
SCENARIOS = {"input": 0, "step": 1, "sine": 2}
INF = float("inf")


def variables(config: Dict[str, float], start: Dict[str, float]) -> List[Var]:
    """The FMU's variables in value-reference order (config: the controller build's constants and limits)."""
    # defaults: the input reference, and the sine scenario's amplitude and frequency for scenario 2
    s = {"scenario": SCENARIOS["input"], "amplitude": config["sine_amplitude"], "frequency": config["sine_frequency"],
         **start}
    return [
        Var("y_meas", "Real", "input", "continuous", "m", 0.0,
            "sensor reading of the tip deflection: connect always (a sensor's y_meas, or the plant's y_tip)"),
        Var("v_shunt", "Real", "input", "continuous", "V", 0.0,
            "voltage over the series (shunt) resistor: connect when R_series > 0 (the plant's v_shunt); the "
            "current is v_shunt / R_series"),
        Var("i", "Real", "input", "continuous", "A", 0.0,
            "the strip's current: connect when R_series = 0 (the plant's i)"),
        Var("y_ref", "Real", "input", "continuous", "m", 0.0,
            "reference deflection: connect when scenario = 0 (held over the horizon at each sample)"),
        Var("V_cmd", "Real", "output", "discrete", "V", None, "voltage command, held for one sample time"),
        Var("scenario", "Integer", "parameter", "fixed", "", s["scenario"],
            "reference: 0 = input y_ref, 1 = step of height amplitude at t = 0, 2 = sine amplitude sin(2 pi f t)",
            0, 2),
        Var("amplitude", "Real", "parameter", "fixed", "m", s["amplitude"], "step height or sine amplitude", -INF, INF),
        Var("frequency", "Real", "parameter", "fixed", "Hz", s["frequency"],
            "sine frequency, up to the controller's Nyquist frequency 1 / (2 Ts)", 0.0, 0.5 / config["Ts"]),
        Var("V_max", "Real", "parameter", "fixed", "V", config["V_max"], "voltage limit |u| <= V_max", 0.0, INF, True),
        Var("du_max", "Real", "parameter", "fixed", "V", config["du_max"], "limit of the change per sample", 0.0, INF,
            True),
        Var("y_max", "Real", "parameter", "fixed", "m", config["y_max"], "output limit |y| <= y_max (sensor range)",
            0.0, INF, True),
        Var("R_series", "Real", "parameter", "fixed", "Ohm", s.get("R_series", config["R_series"]),
            "series resistance between the driver and the strip, as the plant's R_series (the default is the plant "
            "FMUs'): the model predicts through it; 0, the current is the input i; >= 1e-6, it is "
            "v_shunt / R_series", 0.0, INF),
        Var("Ts", "Real", "local", "constant", "s", config["Ts"], "sample time (fixed at build time)"),
        Var("N", "Integer", "local", "constant", "", config["N"],
            "prediction horizon in samples (fixed at build time)"),
        Var("t_sample", "Real", "output", "discrete", "s", None, "time of the last sample (0 before the first)"),
        Var("solves", "Integer", "output", "discrete", "", None, "samples computed so far"),
        Var("solver_failures", "Integer", "output", "discrete", "", None,
            "samples whose QP failed (the shifted previous plan was applied)"),
        Var("delay_y", "Real", "parameter", "fixed", "s", s.get("delay_y", 0.0),
            "loop delay: age of y_meas when the controller samples (0 with a Gauss-Seidel master; one "
            "communication step through the sensor with a Jacobi one)", 0.0, INF),
        Var("delay_i", "Real", "parameter", "fixed", "s", s.get("delay_i", 0.0),
            "loop delay: age of the current input when the controller samples", 0.0, INF),
        Var("delay_u", "Real", "parameter", "fixed", "s", s.get("delay_u", 0.0),
            "loop delay: time from the sample until the plant receives V_cmd (two communication steps through a "
            "driver with a Jacobi master); delay_u + delay_y and delay_u + delay_i must not exceed Ts", 0.0, INF),
        Var("learn", "Integer", "parameter", "fixed", "", s.get("learn", 0),
            "1: the learning layer for the periodic reference (scenario = 2 only): it learns, half period by half "
            "period, a correction of the reference in its odd harmonics from the error the loop leaves (ipmc control "
            "--learn on)",
            0, 1),
        Var("learning_norm", "Real", "output", "discrete", "m", None,
            "the learning layer's correction: the norm of its harmonics (0 with learn = 0)"),
        Var("sensor_lag", "Real", "parameter", "fixed", "s", s.get("sensor_lag", 0.0),
            "with learn = 1: the sensor reading's delay behind the tip, which the learning layer takes out of the "
            "error it learns (the tip's, not the reading's); at most a quarter of the sine's period", 0.0, INF),
    ]


def config_of(files: Dict[str, str]) -> Dict[str, float]:
    """The constants of a controller build, read back from its ipmcctl_config.h."""
    out = {}
    for line in files["ipmcctl_config.h"].splitlines():
        parts = line.split()
        if (len(parts) >= 3 and parts[0] == "#define" and parts[1].startswith("IPMCCTL_")
                and not parts[2].startswith("{")):
            try:
                out[parts[1][len("IPMCCTL_"):]] = float(parts[2])
            except ValueError:
                pass
    return {"N": int(out["N"]), "Ts": out["TS"], "V_max": out["V_MAX"], "du_max": out["DU_MAX"],
            "y_max": out["Y_MAX"], "R_series": out["R_SERIES"], "sine_amplitude": out["SINE_AMPLITUDE"],
            "sine_frequency": out["SINE_FREQUENCY"], "command_steps": int(out.get("COMMAND_STEPS", 1))}


# the generated filter and iteration are long straight-line code: -O1 compiles it in half the time
LEVELS = {"ipmc_mpc_backend": "-O2", "ipmc_controller": "-O2", "ipmcctl_qp": "-O2", "ipmcctl_generated": "-O1"}
EXAMPLE_NAME = "example_closed_loop.c"


def build(files: Dict[str, str], dest_dir: Path, start: Optional[Dict[str, float]] = None, log=print,
          name: str = "IPMC_MPC.fmu", platforms: str = "host") -> Path:
    """Write dest_dir/<name> from the controller's files (start: other start values of its parameters)."""
    config = config_of(files)
    desc = (f"EKF + real-time-iteration MPC of the IPMC tip deflection (ipmc-fmu), horizon {config['N']} samples "
            f"of Ts = {config['Ts']} s. It samples at Ts whatever the communication step: at the first step "
            f"starting at or after each sample instant it reads its inputs and "
            + ("holds V_cmd until the next one; " if config["command_steps"] == 1 else
               f"moves V_cmd from the last command to the new one in {config['command_steps']} equal steps of the "
               f"sample; ")
            + "a communication step longer than Ts is refused.")
    # the default experiment steps by Ts over 1000 samples: fmpy simulate then keeps that step (it doubles a
    # default step until the run has at most 1000 of them, and a step longer than Ts is refused)
    fmu = NativeFMU(IDENT, variables(config, start or {}), desc, 1000 * config["Ts"], config["Ts"])
    # the C of the library folder, without its example program and README
    sources = {k: v for k, v in files.items() if k.endswith((".c", ".h")) and k != EXAMPLE_NAME}
    sources[BACKEND.name] = BACKEND.read_text(encoding="utf-8")
    doc = documentation(fmu, f"<p>EKF + MPC of the IPMC tip deflection, horizon {config['N']}, Ts = {config['Ts']} "
                             f"s; plain C, no Python.</p>")
    return build_native_fmu(fmu, sources, LEVELS, dest_dir, doc, name, log, platforms)
