"""Build IPMC_MPC.fmu: the controller (EKF + MPC) as a native FMI 2.0 co-simulation FMU, with no Python on the target.

The controller's C sources (`controller.control.c_controller.generate_sources`, handed in by the composition
root) and the FMI wrapper fmu_src/native/ipmc_mpc.c compile into one library needing libc and libm only.  The
variable table of the wrapper and modelDescription.xml are written from one description, `VARIABLES`.

Timing: the FMU samples at its own sample time Ts (a constant of the build): in the first fmi2DoStep that starts
at or after each sample instant it reads its inputs, computes the command and holds it as its output until the
next sample, whatever the host's communication step.  A step longer than Ts samples once (the inputs only change
at communication points) and says so in a warning.
Reference preview over the horizon: `scenario` 1 (step) and 2 (sine) generate it inside the FMU, exactly as the
Python master's scenarios; `scenario` 0 takes the input y_ref and holds it over the horizon.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import uuid
import zipfile
from pathlib import Path
from typing import Dict, List, NamedTuple, Optional
from xml.sax.saxutils import quoteattr

from .native_build import FRONT, MINGW, compile_library, fmi_header_dir, have_mingw

HERE = Path(__file__).resolve().parent
WRAPPER = HERE / "native" / "ipmc_mpc.c"
IDENT = "IPMC_MPC"


class Var(NamedTuple):
    """One variable of the FMU: name, type (Real/Integer), causality, variability, unit, start, description."""

    name: str
    type: str
    causality: str
    variability: str
    unit: str
    start: Optional[float]
    description: str


SCENARIOS = {"input": 0, "step": 1, "sine": 2}


def variables(config: Dict[str, float], start: Dict[str, float]) -> List[Var]:
    """The FMU's variables in value-reference order (config: the controller build's constants and limits)."""
    # defaults: the input reference, and the sine scenario's amplitude and frequency for scenario 2
    s = {"scenario": SCENARIOS["input"], "amplitude": config["sine_amplitude"], "frequency": config["sine_frequency"],
         **start}
    return [
        Var("y_meas", "Real", "input", "continuous", "m", 0.0, "sensor reading of the tip deflection"),
        Var("v_shunt", "Real", "input", "continuous", "V", 0.0,
            "voltage over the series (shunt) resistor; the current is v_shunt / R_series when R_series > 0"),
        Var("i", "Real", "input", "continuous", "A", 0.0, "the strip's current, used when R_series = 0"),
        Var("y_ref", "Real", "input", "continuous", "m", 0.0,
            "reference deflection (scenario = 0: held over the horizon at each sample)"),
        Var("V_cmd", "Real", "output", "discrete", "V", None, "voltage command, held for one sample time"),
        Var("scenario", "Integer", "parameter", "fixed", "", s["scenario"],
            "reference: 0 = input y_ref, 1 = step of height amplitude at t = 0, 2 = sine amplitude sin(2 pi f t)"),
        Var("amplitude", "Real", "parameter", "fixed", "m", s["amplitude"], "step height or sine amplitude"),
        Var("frequency", "Real", "parameter", "fixed", "Hz", s["frequency"], "sine frequency"),
        Var("V_max", "Real", "parameter", "fixed", "V", config["V_max"], "voltage limit |u| <= V_max"),
        Var("du_max", "Real", "parameter", "fixed", "V", config["du_max"], "limit of the change per sample"),
        Var("y_max", "Real", "parameter", "fixed", "m", config["y_max"], "output limit |y| <= y_max (sensor range)"),
        Var("R_series", "Real", "parameter", "fixed", "Ohm", config["R_series"],
            "series resistor of the bench; > 0: the current is measured by v_shunt"),
        Var("Ts", "Real", "local", "constant", "s", config["Ts"], "sample time (fixed at build time)"),
        Var("N", "Integer", "local", "constant", "", config["N"], "prediction horizon in samples (fixed at build time)"),
        Var("t_sample", "Real", "output", "discrete", "s", None, "time of the last sample (0 before the first)"),
        Var("solves", "Integer", "output", "discrete", "", None, "samples computed so far"),
        Var("solver_failures", "Integer", "output", "discrete", "", None,
            "samples whose QP failed (the shifted previous plan was applied)"),
    ]


def _start_attr(v: Var) -> str:
    if v.start is None:
        return ""
    return f' start="{int(v.start)}"' if v.type == "Integer" else f' start="{float(v.start)!r}"'


def model_description(vars_: List[Var], guid: str, config: Dict[str, float]) -> str:
    """modelDescription.xml of IPMC_MPC.fmu."""
    units = sorted({v.unit for v in vars_ if v.unit})
    rows = []
    for vr, v in enumerate(vars_):
        initial = ' initial="exact"' if v.causality in ("parameter", "local") else (
            ' initial="calculated"' if v.causality == "output" else "")
        unit = f' unit="{v.unit}"' if v.unit else ""
        rows.append(f'    <ScalarVariable name="{v.name}" valueReference="{vr}" causality="{v.causality}" '
                    f'variability="{v.variability}"{initial} description={quoteattr(v.description)}>\n'
                    f'      <{v.type}{unit if v.type == "Real" else ""}{_start_attr(v)}/>\n    </ScalarVariable>')
    # no direct feedthrough: an output changes only in fmi2DoStep, so a loop through the FMU is never algebraic
    outputs = [vr for vr, v in enumerate(vars_) if v.causality == "output"]
    unit_defs = "\n".join(f'    <Unit name="{u}"/>' for u in units)
    desc = (f"EKF + real-time-iteration MPC of the IPMC tip deflection (ipmc-fmu), horizon {config['N']} samples "
            f"of Ts = {config['Ts']} s. It samples at Ts whatever the communication step: at the first step "
            f"starting at or after each sample instant it reads its inputs and holds V_cmd until the next one.")
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{IDENT}" guid="{guid}" description={quoteattr(desc)}
    generationTool="ipmc-fmu" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{IDENT}" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUstate="true" canSerializeFMUstate="false" canNotUseMemoryManagementFunctions="true"
      needsExecutionTool="false">
    <SourceFiles>
{chr(10).join(f'      <File name="{n}"/>' for n in C_FILES)}
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
{unit_defs}
  </UnitDefinitions>
  <DefaultExperiment startTime="0.0" stopTime="20.0" stepSize="{COMM_STEP}"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{chr(10).join(f'      <Unknown index="{vr + 1}" dependencies=""/>' for vr in outputs)}
    </Outputs>
    <InitialUnknowns>
{chr(10).join(f'      <Unknown index="{vr + 1}" dependencies=""/>' for vr in outputs)}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


COMM_STEP = 1e-3
C_FILES = ("ipmc_mpc.c", "ipmc_controller.c", "ipmcctl_qp.c", "ipmcctl_generated.c")


def variables_header(vars_: List[Var], guid: str) -> str:
    """ipmc_mpc_vars.h: GUID, value references and start values of the wrapper, from `variables`."""
    lines = ["/* generated by fmu_src/mpc_fmu.py: do not edit */", f'#define MPC_GUID "{guid}"',
             f"#define N_VARS {len(vars_)}"]
    for vr, v in enumerate(vars_):
        lines.append(f"#define VR_{v.name.upper()} {vr}")
    lines.append("static const char* const VAR_NAMES[N_VARS] = {" + ", ".join(f'"{v.name}"' for v in vars_) + "};")
    lines.append("static const char VAR_TYPES[N_VARS] = {" + ", ".join(f"'{v.type[0]}'" for v in vars_) + "};")
    lines.append("static const char VAR_CAUSALITY[N_VARS] = {" + ", ".join(f"'{v.causality[0]}'" for v in vars_) + "};")
    lines.append("static const double VAR_START[N_VARS] = {" +
                 ", ".join(repr(float(v.start)) if v.start is not None else "0.0" for v in vars_) + "};")
    return "\n".join(lines) + "\n"


def config_of(files: Dict[str, str]) -> Dict[str, float]:
    """The constants of a controller build, read back from its ipmcctl_config.h."""
    out = {}
    for line in files["ipmcctl_config.h"].splitlines():
        parts = line.split()
        if len(parts) >= 3 and parts[0] == "#define" and parts[1].startswith("IPMCCTL_") and not parts[2].startswith("{"):
            try:
                out[parts[1][len("IPMCCTL_"):]] = float(parts[2])
            except ValueError:
                pass
    return {"N": int(out["N"]), "Ts": out["TS"], "V_max": out["V_MAX"], "du_max": out["DU_MAX"],
            "y_max": out["Y_MAX"], "R_series": out["R_SERIES"], "sine_amplitude": out["SINE_AMPLITUDE"],
            "sine_frequency": out["SINE_FREQUENCY"]}


LEVELS = {Path(n).stem: ("-O1" if n == "ipmcctl_generated.c" else "-O2") for n in C_FILES}  # generated: -O1


def build(files: Dict[str, str], dest_dir: Path, start: Optional[Dict[str, float]] = None, log=print,
          name: str = "IPMC_MPC.fmu") -> Path:
    """Write dest_dir/<name> from the controller's sources (start: other start values of its parameters)."""
    config = config_of(files)
    vars_ = variables(config, start or {})
    with tempfile.TemporaryDirectory(prefix="ipmc_mpc_") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for fname, text in files.items():
            (src / fname).write_text(text, encoding="utf-8")
        for h in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
            shutil.copy2(fmi_header_dir() / h, src / h)
        shutil.copy2(WRAPPER, src / "ipmc_mpc.c")
        shutil.copy2(FRONT, src / FRONT.name)
        digest = hashlib.sha256()
        for fname in sorted(files) + ["ipmc_mpc.c", FRONT.name]:
            digest.update((src / fname).read_bytes())
        digest.update(repr(vars_).encode())
        guid = "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=4)) + "}"
        (src / "ipmc_mpc_vars.h").write_text(variables_header(vars_, guid), encoding="utf-8")
        so = Path(tmp) / f"{IDENT}.so"
        compile_library(src, so, os.environ.get("CC", "cc"), False, LEVELS)
        dll = None
        if have_mingw():
            dll = Path(tmp) / f"{IDENT}.dll"
            compile_library(src, dll, MINGW, True, LEVELS)
        else:
            log(f"note: {MINGW} not found: {name} has no win64 binary")
        out = Path(dest_dir) / name
        out.parent.mkdir(parents=True, exist_ok=True)
        partial = out.with_name(out.name + ".partial")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", model_description(vars_, guid, config))
            z.write(so, f"binaries/linux64/{IDENT}.so")
            if dll is not None:
                z.write(dll, f"binaries/win64/{IDENT}.dll")
            for f in sorted(src.iterdir()):
                if f.name != EXAMPLE_NAME:
                    z.write(f, f"sources/{f.name}")
            z.writestr("documentation/index.html", _documentation(vars_, config))
        os.replace(partial, out)
    return out


EXAMPLE_NAME = "example_closed_loop.c"


def _documentation(vars_: List[Var], config: Dict[str, float]) -> str:
    rows = "\n".join(f"<tr><td>{v.name}</td><td>{v.causality}</td><td>{v.unit}</td><td>{v.description}</td></tr>"
                     for v in vars_)
    return (f"<html><body><h1>IPMC_MPC.fmu</h1><p>EKF + MPC of the IPMC tip deflection, horizon {config['N']}, "
            f"Ts = {config['Ts']} s; plain C, no Python.</p><table>{rows}</table></body></html>")
