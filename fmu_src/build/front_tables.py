"""The one generator of every FMU's C tables, from its modelDescription.xml and its back end's description.

The front's table, fmi2_vars.h (fmu_src/c/front/fmi2_front.c checks every host's argument against it): name, type,
causality and variability by value reference, with the model identifier and GUID.  A back end describes what it
adds as `Tables`: defines, per-variable columns keyed by the variable's *name* (placed by the model description's
value references, so that no builder numbers variables itself) and other arrays, all as Python values.  This
module writes them all as C, in one way:

* IPMC_native's parameters, variants and what each variable is (fmu_src/build/ipmc_native.py, ipmcn_vars.h);
* the bench FMUs' start values and ranges (fmu_src/build/array_fmu.py, fmi2_cs_vars.h);
* the Python back end's exchange and profile slots (fmu_src/build/python_binary.py, python_vars.h);
* IPMC3's FMI 3.0 variables onto IPMC_native's (fmu_src/build/ipmc3.py, fmi3_vars.h);
* the bench FMUs' model constants (fmu_src/build/instruments_native.py, ipmc?_model_config.h);
* the renames of FMI2_FUNCTION_PREFIX (fmu_src/build/function_prefix.py, fmi2_names.h).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Mapping, NamedTuple, Sequence, Tuple

from .model_description import scalar_variables

HEADER = "fmi2_vars.h"
# causality -> the front's letter (fmi2_front.c): p c i o l x
CAUSALITY_LETTERS = {"parameter": "p", "calculatedParameter": "c", "input": "i", "output": "o", "local": "l",
                     "independent": "x"}


class C(str):
    """C source text written as it is: an enumerator, a function's name, a macro, an expression."""


class Char(str):
    """A C character constant ('R')."""


class Column(NamedTuple):
    """One value per value reference: `static const <ctype> <name>[N_VARS]`, from values by variable name."""

    ctype: str
    name: str
    values: Mapping[str, object]
    default: object = 0


class Tables(NamedTuple):
    """A back end's header: its defines, its per-variable columns, its other arrays (ctype, name[dims], items)."""

    file: str
    generator: str
    defines: Sequence[Tuple[str, object]] = ()
    columns: Sequence[Column] = ()
    arrays: Sequence[Tuple[str, str, Sequence[object]]] = ()
    preamble: Sequence[str] = ()  # C lines before the tables: includes, typedefs
    condition: str = ""  # a macro: everything but the guard only where it is defined (#ifdef)


def literal(value: object) -> str:
    """The C literal of a Python value (numbers, strings, C text, nested sequences as braces)."""
    if isinstance(value, C):
        return str(value)
    if isinstance(value, Char):
        return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return ("HUGE_VAL" if value > 0 else "(-HUGE_VAL)") if math.isinf(value) else repr(value)
    if value is None:
        return "0"
    return "{" + ", ".join(literal(v) for v in value) + "}"


def _array(ctype: str, name: str, items: Sequence[object]) -> list:
    nested = any(isinstance(v, (list, tuple)) for v in items)
    if not nested:
        return [f"static const {ctype} {name} = {{" + ", ".join(literal(v) for v in items) + "};"]
    return [f"static const {ctype} {name} = {{", *[f"    {literal(v)}," for v in items], "};"]


def _variables(model_description: bytes) -> dict:
    return {int(sv.get("valueReference")): (sv, typ) for sv, typ in scalar_variables(model_description)}


def front_header(model_description: bytes, resources: bool) -> str:
    """fmi2_vars.h for a model description; resources: the FMU needs its resources/ folder (Python FMUs)."""
    root = ET.fromstring(model_description)
    by_vr = _variables(model_description)
    n = max(by_vr) + 1
    cell = [("\0", "l", False, "")] * n
    for vr, (sv, typ) in by_vr.items():
        cell[vr] = (typ.tag[0], CAUSALITY_LETTERS[sv.get("causality", "local")],
                    sv.get("variability", "continuous") in ("fixed", "constant"), sv.get("name"))
    me = []  # an FMU with the Model Exchange interface: its sizes (fmi2_front.c compiles its ME calls)
    if root.find("ModelExchange") is not None:
        n_states = len(root.findall("ModelStructure/Derivatives/Unknown"))
        me = [("FRONT_MODEL_EXCHANGE", 1), ("FRONT_N_STATES", n_states),
              ("FRONT_N_EVENT_INDICATORS", int(root.get("numberOfEventIndicators", "0")))]
    return render(Tables(HEADER, "fmu_src/build/front_tables.py from the model description", defines=[
        ("FRONT_NAME", root.find("CoSimulation").get("modelIdentifier")), ("FRONT_GUID", root.get("guid")),
        ("FRONT_RESOURCES", int(resources)), ("N_VARS", n), *me], arrays=[
        ("char", "VAR_TYPE[N_VARS]", [Char(c[0]) if c[0] != "\0" else C("'\\0'") for c in cell]),
        ("char", "VAR_CAUSALITY[N_VARS]", [Char(c[1]) for c in cell]),
        ("char", "VAR_FIXED[N_VARS]", [c[2] for c in cell]),
        ("char* const", "VAR_NAME[N_VARS]", [c[3] for c in cell])]))


def render(tables: Tables, model_description: bytes = b"") -> str:
    """The C text of a header: its defines, then its columns in value-reference order, then its arrays."""
    guard = "IPMC_" + tables.file.upper().replace(".", "_").replace("-", "_")
    lines = [f"/* generated by {tables.generator}: do not edit */", f"#ifndef {guard}", f"#define {guard}"]
    if tables.condition:
        lines.append(f"#ifdef {tables.condition}")
    if tables.columns:
        lines.append(f'#include "{HEADER}" /* N_VARS, the value references */')
    lines += list(tables.preamble)
    lines += [f"#define {name} {literal(value)}" for name, value in tables.defines]
    if tables.columns:
        by_vr = _variables(model_description)
        names = [by_vr[vr][0].get("name") if vr in by_vr else None for vr in range(max(by_vr) + 1)]
        for col in tables.columns:
            unknown = sorted(set(col.values) - set(names))
            if unknown:
                raise ValueError(f"{tables.file}: column {col.name} names variables the model description does "
                                 f"not have: {', '.join(unknown)}")
            lines += _array(col.ctype, f"{col.name}[N_VARS]", [col.values.get(n, col.default) for n in names])
    for ctype, name, items in tables.arrays:
        lines += _array(ctype, name, items)
    return "\n".join(lines + ["#endif"] * (1 + bool(tables.condition)) + [""])


def write_tables(dest: Path, model_description: bytes, resources: bool, backend: Sequence[Tables] = ()) -> None:
    """Write fmi2_vars.h and every back-end header of `backend` into dest."""
    dest = Path(dest)
    (dest / HEADER).write_text(front_header(model_description, resources), encoding="utf-8")
    for tables in backend:
        (dest / tables.file).write_text(render(tables, model_description), encoding="utf-8")
