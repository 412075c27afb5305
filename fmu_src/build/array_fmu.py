"""Native FMI 2.0 co-simulation FMUs on the one front (fmu_src/c/front/fmi2_front.c) with the value-array back end.

An FMU of this kind is a list of variables (`Var`, in value-reference order) and a model: C that implements
fmu_src/c/native/fmi2_cs_backend.h (size of its state, initialisation, one communication step) on an array of every
variable (fmu_src/c/native/array_backend.c keeps it).  From the one list this module writes modelDescription.xml and
describes the model's start values and parameter ranges, from which fmu_src/build/front_tables.py writes the front's
table (fmi2_vars.h) and `fmi2_cs_vars.h`.  Front, array back end and model compile into one library for linux64 (and
win64
with MinGW-w64) that needs libc and libm only.
IPMC_MPC.fmu (the controller), VoltageDriver_native.fmu and LaserSensor_native.fmu are built this way.
"""
from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path
from typing import Dict, List, NamedTuple, Optional, Sequence
from xml.sax.saxutils import quoteattr

from .archive import guid_of
from .front_tables import Column, Tables, write_tables
from .function_prefix import prefixed_binaries
from .ipmc_native import FMI_HEADERS, fmi_header_dir, pack
from .sources import FRONT, NATIVE

FRONT_FILES = [FRONT / n for n in ("fmi2_front.c", "fmi2_backend.h", "fmi2_prefix.h")] + [NATIVE / "array_backend.c"]
CS_BACKEND_H = NATIVE / "fmi2_cs_backend.h"
VARS_HEADER = "fmi2_cs_vars.h"


class Var(NamedTuple):
    """One variable: name, type (Real/Integer/Boolean), causality, variability, unit, start, description, range.

    lo / hi bound a parameter (None: unbounded); lo_open: the value must be > lo rather than >= lo.
    """

    name: str
    type: str
    causality: str
    variability: str
    unit: str
    start: Optional[float]
    description: str
    lo: Optional[float] = None
    hi: Optional[float] = None
    lo_open: bool = False


class NativeFMU(NamedTuple):
    """What the front needs besides the back end: identifier, variables, description, default experiment."""

    ident: str
    variables: List[Var]
    description: str
    stop_time: float
    step_size: float


def _number(x: float) -> str:
    return repr(float(x))


def _start_attr(v: Var) -> str:
    if v.start is None:
        return ""
    if v.type == "Boolean":
        return f' start="{"true" if v.start else "false"}"'
    return f' start="{int(v.start)}"' if v.type == "Integer" else f' start="{_number(v.start)}"'


def _range_attrs(v: Var) -> str:
    out = ""  # FMI's min is inclusive: an open bound (> lo) is declared in the description and checked in C
    if v.lo is not None and math.isfinite(v.lo) and not v.lo_open and v.type in ("Real", "Integer"):
        out += f' min="{int(v.lo)}"' if v.type == "Integer" else f' min="{_number(v.lo)}"'
    if v.hi is not None and math.isfinite(v.hi) and v.type in ("Real", "Integer"):
        out += f' max="{int(v.hi)}"' if v.type == "Integer" else f' max="{_number(v.hi)}"'
    return out


def _described(v: Var) -> str:
    return f"{v.description} (> {v.lo:g})" if v.lo_open and v.lo is not None else v.description


def model_description(fmu: NativeFMU, guid: str, c_files: Sequence[str]) -> str:
    """modelDescription.xml: the variables, their units, and outputs that change only in fmi2DoStep."""
    vars_ = fmu.variables
    units = sorted({v.unit for v in vars_ if v.unit})
    rows = []
    for vr, v in enumerate(vars_):
        initial = ' initial="exact"' if v.causality in ("parameter", "local") and v.start is not None else (
            ' initial="calculated"' if v.causality == "output" else "")
        unit = f' unit="{v.unit}"' if v.unit and v.type == "Real" else ""
        rows.append(f'    <ScalarVariable name="{v.name}" valueReference="{vr}" causality="{v.causality}" '
                    f'variability="{v.variability}"{initial} description={quoteattr(_described(v))}>\n'
                    f'      <{v.type}{unit}{_start_attr(v)}{_range_attrs(v)}/>\n    </ScalarVariable>')
    # no direct feedthrough: an output changes only in fmi2DoStep, so a loop through the FMU is never algebraic
    outputs = [vr for vr, v in enumerate(vars_) if v.causality == "output"]
    unknowns = "\n".join(f'      <Unknown index="{vr + 1}" dependencies=""/>' for vr in outputs)
    unit_defs = "\n".join(f'    <Unit name="{u}"/>' for u in units)
    files = "\n".join(f'      <File name="{n}"/>' for n in c_files)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{fmu.ident}" guid="{guid}" description={quoteattr(fmu.description)}
    generationTool="ipmc-fmu" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{fmu.ident}" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUstate="true" canSerializeFMUstate="false" canNotUseMemoryManagementFunctions="true"
      needsExecutionTool="false">
    <SourceFiles>
{files}
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
{unit_defs}
  </UnitDefinitions>
  <DefaultExperiment startTime="0.0" stopTime="{fmu.stop_time}" stepSize="{fmu.step_size}"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknowns}
    </Outputs>
    <InitialUnknowns>
{unknowns}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def backend_tables(fmu: NativeFMU) -> Tables:
    """fmi2_cs_vars.h: the model's value references by name, units, start values and parameter ranges."""
    vs = fmu.variables
    return Tables(VARS_HEADER, "fmu_src/build/array_fmu.py",
                  defines=[(f"VR_{v.name.upper()}", vr) for vr, v in enumerate(vs)],
                  columns=[Column("char* const", "VAR_UNITS", {v.name: v.unit for v in vs}, ""),
                           Column("double", "VAR_START", {v.name: float(v.start or 0.0) for v in vs}, 0.0),
                           Column("double", "VAR_LO", {v.name: -math.inf if v.lo is None else float(v.lo) for v in vs}),
                           Column("double", "VAR_HI", {v.name: math.inf if v.hi is None else float(v.hi) for v in vs}),
                           Column("char", "VAR_LO_OPEN", {v.name: v.lo_open for v in vs})])


def build(fmu: NativeFMU, sources: Dict[str, str], levels: Dict[str, str], dest_dir: Path, doc_html: str,
          name: Optional[str] = None, log=print, platforms: str = "host") -> Path:
    """Write dest_dir/<name or ident.fmu>: the front and the back end's sources (name -> text), compiled.

    levels: the stem of every C file to compile -> its optimisation level (the front is added at -O2);
    platforms: fmu_src.platforms ("host" or "all").
    """
    name = name or f"{fmu.ident}.fmu"
    levels = {"fmi2_front": "-O2", "array_backend": "-O2", **levels}
    with tempfile.TemporaryDirectory(prefix=f"{fmu.ident}_") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for fname, text in sources.items():
            (src / fname).write_text(text, encoding="utf-8")
        for h in FMI_HEADERS:
            shutil.copy2(fmi_header_dir() / h, src / h)
        for f in (*FRONT_FILES, CS_BACKEND_H):
            shutil.copy2(f, src / f.name)
        guid = guid_of(*(f.name.encode() + b"\0" + f.read_bytes() for f in sorted(src.iterdir())), repr(fmu))
        md = model_description(fmu, guid, [f"{stem}.c" for stem in levels])
        write_tables(src, md.encode("utf-8"), False, [backend_tables(fmu)])
        libs = prefixed_binaries(src, Path(tmp), fmu.ident, levels, platforms, log)
        return pack(Path(dest_dir) / name, md, fmu.ident, libs, src, doc_html)


def documentation(fmu: NativeFMU, summary_html: str) -> str:
    """documentation/index.html: the summary and the table of variables."""
    import html

    rows = "\n".join(f"<tr><td>{v.name}</td><td>{v.causality}</td><td>{html.escape(v.unit)}</td>"
                     f"<td>{html.escape(v.description)}</td></tr>" for v in fmu.variables)
    return (f"<html><body><h1>{fmu.ident}.fmu</h1>{summary_html}<table><tr><th>name</th><th>causality</th>"
            f"<th>unit</th><th>description</th></tr>{rows}</table></body></html>")
