"""Build IPMC3.fmu: the native plant as an FMI 3.0 FMU, co-simulation and Model Exchange.

The library is IPMC_native's C (the same generated sources, `ipmc_native.generate_sources`) behind the FMI 3.0
front fmu_src/c/front/fmi3_front.c, which maps each FMI 3.0 call onto the FMI 2.0 call of that C: the two FMUs give
the same numbers by construction. The model description is IPMC_native's, written the FMI 3.0 way: Float64, Int32
and Boolean variables with the same value references, the deflection profile `y_profile` and its abscissae
`x_profile` as one array variable each (value reference: their first element's), and the independent variable
`time`; Model Exchange's continuous states x.* and their derivatives der(x.*) (the FMI 3.0 way: `derivative` is the
state's value reference) and the event indicator x.m_r. Binaries: `binaries/x86_64-linux` (and `x86_64-windows`
with MinGW-w64) by default; with platforms "all" the five FMI 3.0 platform tuples the Reference FMUs ship
(x86_64/aarch64-linux, x86_64-windows, x86_64/aarch64-darwin)."""
from __future__ import annotations

import re
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from . import ipmc_native
from . import plant_codegen as cg
from .front_tables import C, Char, Tables, render
from .function_prefix import prefixed_binaries
from .platforms import ZIG_TARGETS
from .sources import FRONT, NATIVE

IDENT = "IPMC3"
# IPMC3's own C: the FMI 3.0 front and the prefixed FMI 2.0 front in c/front/, IPMC_native's back end under the
# same prefix in c/native/
FRONT_SOURCES = (FRONT / "fmi3_front.c", FRONT / "fmi3_inner.c", FRONT / "fmi3_inner.h", NATIVE / "fmi3_backend.c")
FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
TYPES = {"Real": ("Float64", "R"), "Integer": ("Int32", "I"), "Boolean": ("Boolean", "B")}
# FMI 2.0 binaries/ folder (fmu_src.platforms) -> FMI 3.0 platform tuple; darwin64 is split into its two slices
FOLDERS = {"linux64": "x86_64-linux", "aarch64-linux": "aarch64-linux", "win64": "x86_64-windows"}
DARWIN = {"x86_64-macos": "x86_64-darwin", "aarch64-macos": "aarch64-darwin"}
IMPLEMENTED = {"GetVersion", "SetDebugLogging", "InstantiateCoSimulation", "FreeInstance", "EnterInitializationMode",
               "ExitInitializationMode", "Terminate", "Reset", "DoStep", "GetFloat64", "SetFloat64", "GetInt32",
               "SetInt32", "GetBoolean", "SetBoolean", "GetFMUState", "SetFMUState", "FreeFMUState",
               "SerializedFMUStateSize", "SerializeFMUState", "DeserializeFMUState",
               # Model Exchange, onto the FMI 2.0 side's
               "InstantiateModelExchange", "EnterEventMode", "UpdateDiscreteStates", "EnterContinuousTimeMode",
               "CompletedIntegratorStep", "SetTime", "SetContinuousStates", "GetContinuousStates",
               "GetContinuousStateDerivatives", "GetEventIndicators", "GetNominalsOfContinuousStates",
               "GetNumberOfContinuousStates", "GetNumberOfEventIndicators"}
ARRAY = re.compile(r"^(\w+)\[(\d+)\]$")


def _variables(md2: ET.Element) -> List[dict]:
    """IPMC_native's variables, arrays folded: name, type, vr (the first element's), count and attributes."""
    out: List[dict] = []
    for sv in md2.iter("ScalarVariable"):
        typ = sv[0]
        m = ARRAY.match(sv.get("name"))
        base = m.group(1) if m else sv.get("name")
        vr = int(sv.get("valueReference"))
        if m and out and out[-1]["name"] == base and out[-1]["vr"] + out[-1]["count"] == vr:
            out[-1]["count"] += 1
            continue
        if m and int(m.group(2)) != 1:
            raise ValueError(f"array element {sv.get('name')} does not follow {base}[1] with consecutive value "
                             f"references")
        desc = sv.get("description", "")
        out.append({"name": base, "type": typ.tag, "vr": vr, "count": 1, "array": bool(m),
                    "attrs": {k: sv.get(k) for k in ("causality", "variability", "initial") if sv.get(k)},
                    "type_attrs": dict(typ.attrib), "description": desc.replace("[1]", "[k]") if m else desc})
    return out


def _model_structure(root: ET.Element, md2: ET.Element, variables: List[dict], by_index: Dict[int, int]) -> None:
    """IPMC_native's ModelStructure the FMI 3.0 way: value references, and x.m_r as the event indicator."""
    ms = ET.SubElement(root, "ModelStructure")
    for section, tag in (("Outputs", "Output"), ("Derivatives", "ContinuousStateDerivative"),
                         ("InitialUnknowns", "InitialUnknown")):
        seen = []
        for u in md2.findall(f"ModelStructure/{section}/Unknown"):
            vr3 = by_index[int(u.get("index"))]
            if vr3 not in seen:
                seen.append(vr3)
                ET.SubElement(ms, tag, valueReference=str(vr3))
    for name in ipmc_native.EVENT_INDICATORS:
        ET.SubElement(ms, "EventIndicator", valueReference=str(next(v["vr"] for v in variables if v["name"] == name)))


def model_description(md2_bytes: bytes) -> Tuple[bytes, List[dict], int]:
    """IPMC3's modelDescription.xml from IPMC_native's; its variables and the value reference of `time`."""
    md2 = ET.fromstring(md2_bytes)
    variables = _variables(md2)
    time_vr = max(v["vr"] + v["count"] for v in variables)
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": IDENT, "instantiationToken": md2.get("guid"),
        "description": md2.get("description", "").replace("(native C build", "(FMI 3.0, native C build"),
        "author": md2.get("author", ""), "version": md2.get("version", ""), "generationTool": "ipmc-fmu",
        "variableNamingConvention": "structured"})
    ET.SubElement(root, "ModelExchange", {
        "modelIdentifier": IDENT, "canGetAndSetFMUState": "true", "canSerializeFMUState": "true",
        "canBeInstantiatedOnlyOncePerProcess": "false", "needsExecutionTool": "false",
        "needsCompletedIntegratorStep": "false"})
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": IDENT, "canHandleVariableCommunicationStepSize": "true", "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true", "canBeInstantiatedOnlyOncePerProcess": "false", "needsExecutionTool": "false",
        "hasEventMode": "false", "providesIntermediateUpdate": "false",
        "canReturnEarlyAfterIntermediateUpdate": "false"})
    units = md2.find("UnitDefinitions")
    units = units if units is not None else ET.Element("UnitDefinitions")
    if not any(u.get("name") == "s" for u in units):
        ET.SubElement(ET.SubElement(units, "Unit", name="s"), "BaseUnit", s="1")
    root.append(units)
    cats = md2.find("LogCategories")
    if cats is not None:
        root.append(cats)
    exp = md2.find("DefaultExperiment")
    if exp is not None:
        root.append(exp)
    mv = ET.SubElement(root, "ModelVariables")
    ET.SubElement(mv, "Float64", {"name": "time", "valueReference": str(time_vr), "causality": "independent",
                                  "variability": "continuous", "description": "simulation time", "unit": "s"})
    by_index = {}  # FMI 2.0 index (1-based) -> FMI 3.0 value reference
    for k, sv in enumerate(md2.iter("ScalarVariable"), start=1):
        vr2 = int(sv.get("valueReference"))
        by_index[k] = next(v["vr"] for v in variables if v["vr"] <= vr2 < v["vr"] + v["count"])
    for v in variables:
        attrs = {"name": v["name"], "valueReference": str(v["vr"]), **v["attrs"]}
        if v["description"]:
            attrs["description"] = v["description"]
        for k in ("unit", "min", "max", "start", "nominal"):
            if k in v["type_attrs"]:
                attrs[k] = v["type_attrs"][k]
        if "derivative" in v["type_attrs"]:  # FMI 2.0: the state's index; FMI 3.0: its value reference
            attrs["derivative"] = str(by_index[int(v["type_attrs"]["derivative"])])
        el = ET.SubElement(mv, TYPES[v["type"]][0], attrs)
        if v["array"]:
            ET.SubElement(el, "Dimension", start=str(v["count"]))
    _model_structure(root, md2, variables, by_index)
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8"), variables, time_vr


def variables_tables(variables: List[dict], time_vr: int) -> Tables:
    """fmi3_vars.h: the front's table of FMI 3.0 value references onto IPMC_native's (written by front_tables)."""
    rows = [(C(f"{v['vr']}u"), Char(TYPES[v["type"]][1]), C(f"{v['vr']}u"), v["count"]) for v in variables]
    rows.append((C(f"{time_vr}u"), Char("R"), C("0u"), 1))  # time
    return Tables("fmi3_vars.h", "fmu_src/build/ipmc3.py from IPMC_native's model description",
                  defines=[("F3_NAME", IDENT), ("F3_TIME_VR", C(f"{time_vr}u")),
                           ("F3_N_STATES", len(ipmc_native.STATES)),
                           ("F3_N_EVENT_INDICATORS", len(ipmc_native.EVENT_INDICATORS)),
                           ("F3_MAX_COUNT", max(v["count"] for v in variables))],
                  preamble=["typedef struct { fmi3ValueReference vr; char type; fmi2ValueReference vr2; size_t count; }"
                            " F3Var;"],
                  arrays=[("F3Var", "F3_VARS[]", rows)])


def _why(name: str) -> str:
    if name.startswith(("Get", "Set")) and any(name.endswith(t) for t in (
            "Float32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64", "String", "Binary",
            "Clock")):
        kind = name[3:]
        return f"{IDENT} has no {kind} variables"
    if name == "EnterStepMode":
        return f"{IDENT} has no event mode in co-simulation (hasEventMode = false)"
    if name == "EvaluateDiscreteStates":
        return f"{IDENT} has no clocked partitions to evaluate"
    if name in ("GetDirectionalDerivative", "GetAdjointDerivative", "GetOutputDerivatives"):
        return f"{IDENT} provides no derivatives"
    if name in ("GetNumberOfVariableDependencies", "GetVariableDependencies"):
        return f"{IDENT} declares no dependencies (each output may depend on every input)"
    if name in ("EnterConfigurationMode", "ExitConfigurationMode") or "Interval" in name or "Shift" in name:
        return f"{IDENT} has no structural parameters and no clocks"
    if name in ("ActivateModelPartition", "InstantiateScheduledExecution"):
        return f"{IDENT} is not a scheduled-execution FMU"
    raise ValueError(f"fmi3{name}: no reason written for refusing it (fmu_src/build/ipmc3.py _why)")


def unsupported_source(function_types_h: str) -> str:
    """fmi3_unsupported.c: every FMI 3.0 function the front does not serve, with the standard's signature,
    returning fmi3Error (NULL for the other instantiate functions) with a message."""
    text = re.sub(r"/\*.*?\*/", "", function_types_h, flags=re.S)
    lines = ["/* generated by fmu_src/build/ipmc3.py from fmi3FunctionTypes.h: do not edit */",
             '#include "fmi3Functions.h"', "",
             "void fmi3_front_refuse(fmi3Instance instance, const char* fn, const char* why);", ""]
    for ret, name, params in re.findall(r"typedef\s+([\w\s\*]+?)\s*fmi3(\w+)TYPE\s*\((.*?)\);", text, flags=re.S):
        if name in IMPLEMENTED:
            continue
        params = " ".join(params.split())
        why = _why(name)
        if ret.strip() == "fmi3Instance":
            body = (f'    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", '
                    f'"fmi3{name}: {why}");\n    return NULL;')
        elif ret.strip() == "fmi3Status":
            body = f'    fmi3_front_refuse(instance, "fmi3{name}", "{why}");\n    return fmi3Error;'
        else:
            raise ValueError(f"fmi3{name} returns {ret!r}: no stub for it")
        lines += [f"{ret.strip()} fmi3{name}({params})", "{", body, "}", ""]
    return "\n".join(lines)


BUILD_DESCRIPTION = ipmc_native.build_description(
    IDENT, ["fmi3_front.c", "fmi3_inner.c", "fmi3_backend.c", "fmi3_unsupported.c"],
    "cc -shared -fPIC -O2 -fvisibility=hidden -DCASADI_SYMBOL_EXPORT= -I. fmi3_front.c fmi3_inner.c fmi3_backend.c "
    "fmi3_unsupported.c ipmcn_model.c ipmcn_setup.c -lm (fmi3_inner.c and fmi3_backend.c are the one FMI 2.0 front, "
    "fmi2_front.c, and ipmc_backend.c with FMI2_FUNCTION_PREFIX ipmc2_)")


def generate_sources(src: Path, md2: bytes, build_defaults: Dict[str, float]) -> bytes:
    """Every source of IPMC3 in src; its modelDescription.xml."""
    guid = ipmc_native.generate_sources(src, md2, build_defaults)
    md3, variables, time_vr = model_description(ipmc_native.native_model_description(md2, guid))
    headers = ipmc_native.fmi_header_dir()
    for h in FMI3_HEADERS:
        shutil.copy2(headers / h, src / h)
    for path in FRONT_SOURCES:
        shutil.copy2(path, src / path.name)
    (src / "fmi3_vars.h").write_text(render(variables_tables(variables, time_vr)), encoding="utf-8")
    (src / "fmi3_unsupported.c").write_text(
        unsupported_source((headers / "fmi3FunctionTypes.h").read_text(encoding="utf-8")), encoding="utf-8")
    (src / "buildDescription.xml").write_text(BUILD_DESCRIPTION, encoding="utf-8")
    return md3


def fmi3_binaries(libs: Dict[str, Path], work: Path) -> Dict[str, Path]:
    """The FMI 2.0 folders of `platforms.binaries` as FMI 3.0 platform tuples (the Mac slices apart)."""
    out = {FOLDERS[k]: v for k, v in libs.items() if k in FOLDERS}
    if "darwin64" in libs:
        targets, suffix = ZIG_TARGETS["darwin64"]
        out.update({DARWIN[t]: work / "darwin64" / f"{IDENT}-{t}{suffix}" for t in targets})
    return out


def build(ipmc_fmu: Path, dest_dir: Path, doc_html: str, build_defaults: Optional[Dict[str, float]] = None,
          log=print, platforms: str = "host") -> Path:
    """Write dest_dir/IPMC3.fmu from IPMC.fmu's interface (the same start values as IPMC_native.fmu)."""
    with zipfile.ZipFile(ipmc_fmu) as z:
        md2 = z.read("modelDescription.xml")
    with tempfile.TemporaryDirectory(prefix="ipmc3_") as tmp:
        tmp = Path(tmp)
        src = tmp / "sources"
        md3 = generate_sources(src, md2, dict(build_defaults or {}))
        levels = {"fmi3_front": "-O2", "fmi3_inner": "-O2", "fmi3_backend": "-O2", "fmi3_unsupported": "-O1",
                  **cg.GENERATED}
        libs = fmi3_binaries(prefixed_binaries(src, tmp, IDENT, levels, platforms, log, fmi="3"), tmp)
        return ipmc_native.pack(Path(dest_dir) / f"{IDENT}.fmu", md3, IDENT, libs, src, doc_html)
