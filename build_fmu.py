"""Build the FMUs of this project into dist/ (python build_fmu.py, or `ipmc build`).

pythonfmu packs the slave class and the `models` package into resources/.  This
script then completes what pythonfmu leaves out:
* units, min/max and ModelStructure/InitialUnknowns in modelDescription.xml;
* a loader shim (fmu_src/shim.c) as binaries/linux64/<id>.so, so that C hosts load
  the FMU without LD_PRELOAD and errors are reported as fmi2Error, not fmi2Fatal;
* resources/python_paths.txt, where the embedded interpreter finds numpy;
* documentation/index.html generated from the same tables as the interface.
"""
from __future__ import annotations

import argparse
import hashlib
import html
import json
import os
import shutil
import site
import subprocess
import sys
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Dict, Iterable, Optional, Tuple

ROOT = Path(__file__).resolve().parent
DIST = ROOT / "dist"
FMU_SRC = ROOT / "fmu_src"
if str(FMU_SRC) not in sys.path:  # the slave modules import robust_slave as FMU resources do
    sys.path.insert(0, str(FMU_SRC))
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# SI base-unit exponents (kg, m, s, A) of every unit used in an FMU interface.
BASE_UNITS: Dict[str, Dict[str, int]] = {
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "A": {"A": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "F": {"kg": -1, "m": -2, "s": 4, "A": 2},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "kg/m3": {"kg": 1, "m": -3},
    "1/s": {"s": -1},
    "Hz": {"s": -1},
    "m/A": {"m": 1, "A": -1},
    "m/s": {"m": 1, "s": -1},
    "V/Ohm": {"A": 1},
    "V/s": {"kg": 1, "m": 2, "s": -4, "A": -1},
}

VarMeta = Dict[str, Tuple[str, Optional[float], Optional[float], str]]  # name -> (unit, min, max, description)


def python_paths() -> list:
    """Directories where the embedded interpreter may find numpy (recorded at build time)."""
    import numpy

    paths = [str(Path(numpy.__file__).resolve().parent.parent)]
    paths += list(site.getsitepackages()) + [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    seen, out = set(), []
    for p in paths:
        if p not in seen:
            seen.add(p)
            out.append(p)
    return out


def libpython_candidates() -> str:
    """Colon-separated libpython candidates for the shim: this interpreter's, then by soname."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    names = [sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")]
    ver = f"{sys.version_info.major}.{sys.version_info.minor}"
    names += [f"libpython{ver}.so.1.0", f"libpython{ver}.so"]
    out = []
    for n in names:
        if n and n.endswith((".so", ".so.1.0")) or (n and ".so." in n):
            full = os.path.join(libdir, n)
            if os.path.exists(full) and full not in out:
                out.append(full)
    out += [f"libpython{ver}.so.1.0", f"libpython{ver}.so"]
    return ":".join(out)


def compile_shim(dest: Path, impl_name: str, error_vr: int) -> None:
    """Compile fmu_src/shim.c with the system C compiler."""
    cc = os.environ.get("CC", "cc")
    cmd = [
        cc, "-shared", "-fPIC", "-O2", "-o", str(dest), str(ROOT / "fmu_src" / "shim.c"), "-ldl", "-lm",
        f'-DSHIM_IMPL="{impl_name}"', f'-DSHIM_LIBPYTHON="{libpython_candidates()}"', f"-DSHIM_ERROR_VR={error_vr}",
        f'-DSHIM_PYTHONHOME="{sys.base_prefix}"',
    ]
    try:
        subprocess.run(cmd, check=True, capture_output=True, text=True)
    except FileNotFoundError:
        raise SystemExit(f"build_fmu: no C compiler '{cc}' found; install gcc (apt-get install gcc) or set CC") from None
    except subprocess.CalledProcessError as err:
        raise SystemExit(f"build_fmu: compiling the loader shim failed:\n{err.stderr}") from None


def _fmt(v: float) -> str:
    return repr(float(v))


def complete_model_description(xml_bytes: bytes, meta: VarMeta) -> Tuple[bytes, Dict[str, int]]:
    """Add units, min/max and InitialUnknowns; return the new XML and the value references by name."""
    root = ET.fromstring(xml_bytes)
    mv = root.find("ModelVariables")
    units_used = set()
    vrs: Dict[str, int] = {}
    index_of: Dict[str, int] = {}
    for idx, sv in enumerate(mv.findall("ScalarVariable"), start=1):
        name = sv.get("name")
        vrs[name] = int(sv.get("valueReference"))
        index_of[name] = idx
        if name in meta:
            unit, lo, hi, desc = meta[name]
            if desc:
                sv.set("description", desc)
            real = sv.find("Real")
            if real is not None:
                if unit and unit != "1":
                    real.set("unit", unit)
                    units_used.add(unit)
                if lo is not None and lo != -float("inf"):
                    real.set("min", _fmt(lo))
                if hi is not None and hi != float("inf"):
                    real.set("max", _fmt(hi))
            integer = sv.find("Integer")
            if integer is not None:
                if lo is not None:
                    integer.set("min", str(int(lo)))
                if hi is not None:
                    integer.set("max", str(int(hi)))
    # UnitDefinitions go right after LogCategories/before DefaultExperiment (schema order)
    if units_used:
        ud = ET.Element("UnitDefinitions")
        for u in sorted(units_used):
            ue = ET.SubElement(ud, "Unit", name=u)
            ET.SubElement(ue, "BaseUnit", {k: str(v) for k, v in BASE_UNITS[u].items()})
        children = list(root)
        pos = next(i for i, c in enumerate(children) if c.tag in ("TypeDefinitions", "LogCategories",
                                                                  "DefaultExperiment", "ModelVariables"))
        root.insert(pos, ud)
    ms = root.find("ModelStructure")
    for child in list(ms):
        if child.tag == "InitialUnknowns":
            ms.remove(child)
    unknowns = []
    for sv in mv.findall("ScalarVariable"):
        c, ini = sv.get("causality"), sv.get("initial")
        if c == "output" and ini in (None, "approx", "calculated") or c == "calculatedParameter":
            unknowns.append(index_of[sv.get("name")])
    if unknowns:
        iu = ET.SubElement(ms, "InitialUnknowns")
        for idx in sorted(unknowns):
            ET.SubElement(iu, "Unknown", index=str(idx))
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8"), vrs


def documentation_html(title: str, summary: str, meta: VarMeta, sections: Iterable[Tuple[str, str]]) -> str:
    """A self-contained documentation/index.html for an FMU."""
    rows = "\n".join(
        f"<tr><td><code>{html.escape(n)}</code></td><td>{html.escape(u)}</td>"
        f"<td>{'' if lo is None else html.escape(f'{lo:g}')}</td><td>{'' if hi is None else html.escape(f'{hi:g}')}</td>"
        f"<td>{html.escape(d)}</td></tr>"
        for n, (u, lo, hi, d) in meta.items()
    )
    body = "\n".join(f"<h2>{html.escape(h)}</h2>\n{text}" for h, text in sections)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}td,th{{border:1px solid #ccc;padding:2px 6px}}
table{{border-collapse:collapse}}</style></head><body>
<h1>{html.escape(title)}</h1>
<p>{summary}</p>
{body}
<h2>Variables</h2>
<table><tr><th>name</th><th>unit</th><th>min</th><th>max</th><th>description</th></tr>
{rows}
</table></body></html>
"""


def package_fmu(script: Path, model_identifier: str, meta: VarMeta, doc_html: str, dest_dir: Path = DIST,
                newargs: Optional[dict] = None) -> Path:
    """Build one pythonfmu FMU with the shim, the models package and completed XML."""
    from pythonfmu.builder import FmuBuilder

    dest_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ipmc_build_") as tmp:
        tmp = Path(tmp)
        paths_file = tmp / "python_paths.txt"
        paths_file.write_text("\n".join(python_paths()) + "\n", encoding="utf-8")
        docdir = tmp / "documentation"
        docdir.mkdir()
        (docdir / "index.html").write_text(doc_html, encoding="utf-8")
        # A unique module name per build: pythonfmu imports the slave by module name, and two FMUs
        # in one process (two specimens, a fitted and a default IPMC.fmu) must not share one module.
        tag = hashlib.sha1(script.read_bytes() + repr(sorted((newargs or {}).items())).encode()).hexdigest()[:10]
        src = tmp / "src"
        src.mkdir()
        unique = src / f"{script.stem}_{tag}.py"
        shutil.copy2(script, unique)
        raw = FmuBuilder.build_FMU(
            unique, dest=tmp / "raw", project_files=[ROOT / "models", FMU_SRC / "robust_slave.py", paths_file],
            documentation_folder=docdir,
            newargs=newargs, needsExecutionTool=False, canGetAndSetFMUstate=True, canSerializeFMUstate=True,
        )
        with zipfile.ZipFile(raw) as zin:
            xml_new, vrs = complete_model_description(zin.read("modelDescription.xml"), meta)
            impl_name = f"{model_identifier}_pythonfmu.so"
            shim = tmp / f"{model_identifier}.so"
            compile_shim(shim, impl_name, vrs.get("fmu_error", -1))
            out = dest_dir / f"{model_identifier}.fmu"
            partial = out.with_suffix(".fmu.partial")
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zout:
                for item in zin.infolist():
                    name = item.filename
                    if name == "modelDescription.xml" or name.startswith("binaries/"):
                        continue
                    zout.writestr(item, zin.read(name))
                zout.writestr("modelDescription.xml", xml_new)
                zout.writestr(f"binaries/linux64/{impl_name}", zin.read(f"binaries/linux64/{model_identifier}.so"))
                zout.write(shim, f"binaries/linux64/{model_identifier}.so")
            os.replace(partial, out)  # never leave a half-written FMU behind
    return out


# ---- the IPMC plant ----


def slave_meta(output_units: dict, specs: dict, extras: Optional[dict] = None) -> VarMeta:
    """Units, limits and descriptions of a slave's variables (from its tables)."""
    meta: VarMeta = {}
    for name, (unit, desc) in output_units.items():
        meta[name] = (unit, None, None, desc)
    for name, spec in specs.items():
        lo = spec.lo if not spec.lo_open else None  # FMI min is inclusive; open bounds are checked at init
        desc = spec.description + ("" if not spec.lo_open else f" (> {spec.lo:g})")
        meta[name] = (spec.unit, lo, spec.hi, desc)
    meta.update(extras or {})
    meta["fmu_error"] = ("", None, None, "nonzero after a failed call; the message is logged")
    return meta


def ipmc_meta() -> VarMeta:
    """Units, limits and descriptions of the IPMC FMU's variables (from models.parameters)."""
    from ipmc_fmu import OUTPUT_UNITS
    from models.parameters import PARAMETERS

    from ipmc_fmu import VARIANT_DOC, VARIANT_NAMES

    return slave_meta(OUTPUT_UNITS, PARAMETERS,
                      {"specimen": ("", 1, 3, "specimen of Table 2: 1 = A (4 cm), 2 = B (2 cm), 3 = C (1 cm)"),
                       "variant": ("", 0, max(VARIANT_NAMES), VARIANT_DOC)})


def ipmc_documentation(meta: VarMeta, source: str, title: str = "IPMC.fmu: ionic polymer metal composite actuator",
                       target: Optional[str] = None) -> str:
    """Documentation of IPMC.fmu (or, with title and target, of IPMC_native.fmu)."""
    eqs = """<ul>
<li>Electrical (3.1)-(3.13): R_p parallel to R_s(m_r) + C(m_c); dq/dt = (V_s - q/C)/R_s; i = (V_s - v_C)/R_s + V_s/R_p.</li>
<li>R_s = r_0/(1 + r_1(1 - |m_r|)), C = C_0/(1 + c_1(1 - |m_c|)), dm/dt = beta (tanh(V_s/V_sign) - m):
exactly (3.8), (3.9) after a step from rest; reversing polarity drives R_s and C back to their initial values first.</li>
<li>Tip law (3.19): y_qs = k_y (v_C/R_s + w), dw/dt = -V_s d(1/R_s)/dt, which is y = k_y (i(0+) - i(t)) for a step.</li>
<li>First bending mode: eta'' + 2 zeta w1 eta' + w1^2 eta = w1^2 y_qs, w1 = 1.8751^2/L^2 sqrt(E h^2/(12 rho)).</li>
<li>Profile y_profile[k]: uniform load with exact curvature (3.21)-(3.27), scaled so that its tip equals y_tip.</li>
</ul>"""
    limits = """<ul>
<li>|V| &gt; V_max: V_max (with the sign of V) is applied, a warning is logged and <code>overvoltage</code> is true.</li>
<li>A non-finite real input is refused with fmi2Error; the state is unchanged.</li>
<li>Invalid parameters make fmi2ExitInitializationMode return fmi2Error naming the parameter and its range.</li>
<li>Any communication step from 1e-5 s to 1 s gives the same trajectory (internal sub-steps of at most 20 ms). Any finite step ends in bounded time: beyond 50 s the sub-steps double in length (a 1e7 s step is 2529 sub-steps).</li>
<li>The profile assumes the thesis's large-slope formulation (3.26) and is meaningful for |y_tip| &lt; L/2.</li>
</ul>"""
    target_python = """<p>Linux x86-64. The FMU runs Python in-process: the target machine needs a CPython shared library
(libpython3.X.so, the same minor version the FMU was built with) and numpy for it. Python hosts (fmpy) use
their own interpreter; other hosts get libpython loaded by the shim in binaries/linux64. The interpreter looks
for numpy on its own path, then in the directories of resources/python_paths.txt.</p>"""
    return documentation_html(
        title,
        "Co-simulation FMU (FMI 2.0) of a cantilevered IPMC strip: input the clamp voltage, output current, tip"
        " deflection and deflection profile. Model: thesis chapter 3 (see docs/model.md of ipmc-fmu)."
        f" Parameter defaults: {html.escape(source)}.",
        meta, [("Equations", eqs), ("Limits and error handling", limits),
               ("What the target machine needs", target_python if target is None else target)],
    )


def load_params_file(path: Path) -> dict:
    """Read a params.json (FMU parameter names) and validate every value."""
    from models.parameters import PARAMETERS, check_parameter

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as err:
        raise SystemExit(f"build_fmu: cannot read parameters from {path}: {err}") from None
    values = data.get("parameters", data) if isinstance(data, dict) else None
    if not isinstance(values, dict):
        raise SystemExit(f"build_fmu: {path} must hold a JSON object of FMU parameter names")
    out = {}
    for name, value in values.items():
        if isinstance(value, dict):  # {"value": ..., "ci95": [...]} as written by `ipmc identify`
            value = value.get("value")
        if name not in PARAMETERS:
            raise SystemExit(f"build_fmu: {path}: unknown parameter {name!r}; known: {', '.join(PARAMETERS)}")
        try:
            check_parameter(name, value)
        except ValueError as err:
            raise SystemExit(f"build_fmu: {path}: {err}") from None
        out[name] = float(value)
    return out


def build_ipmc(dest_dir: Path = DIST, params_file: Optional[Path] = None) -> Path:
    """Build dist/IPMC.fmu (defaults: specimen A, Table 1, or the values of params_file)."""
    meta = ipmc_meta()
    newargs = None
    source = "specimen A, Table 1 of the thesis, R_p = 351 Ohm"
    if params_file is not None:
        values = load_params_file(params_file)
        newargs = {"defaults": values}
        source = f"fitted values from {Path(params_file).name}: " + ", ".join(f"{k} = {v:.6g}" for k, v in values.items())
    return package_fmu(ROOT / "fmu_src" / "ipmc_fmu.py", "IPMC", meta, ipmc_documentation(meta, source), dest_dir,
                       newargs=newargs)


NATIVE_TARGET = """<p>No Python: the plant is plain C (generated by casadi from the same <code>models</code> functions as
IPMC.fmu) in binaries/linux64/IPMC_native.so (needs only libc and libm) and binaries/win64/IPMC_native.dll (needs only
Windows system DLLs). sources/ holds the C sources and a buildDescription.xml for other platforms:
<code>cc -shared -fPIC -O2 -DCASADI_SYMBOL_EXPORT= -I. ipmc_native.c ipmcn_model.c ipmcn_setup.c -lm</code>.</p>
<p>Same interface and numbers as IPMC.fmu. Calls on a freed instance are undefined (a second fmi2FreeInstance is
detected while the memory is not reused). A communication step must start where the previous one ended, unless an
FMU state was restored. Any finite step finishes in bounded time (steps beyond 50 s: doubling sub-steps).</p>"""


def build_native(dest_dir: Path, ipmc_fmu: Path, params_file: Optional[Path] = None) -> Path:
    """Build dist/IPMC_native.fmu: the same plant and interface as ipmc_fmu, in C generated from models/."""
    import native_build

    meta = ipmc_meta()
    values = load_params_file(params_file) if params_file is not None else {}
    source = "specimen A, Table 1 of the thesis, R_p = 351 Ohm" if not values else (
        f"fitted values from {Path(params_file).name}: " + ", ".join(f"{k} = {v:.6g}" for k, v in values.items()))
    doc = ipmc_documentation(meta, source, title="IPMC_native.fmu: ionic polymer metal composite actuator (native C)",
                             target=NATIVE_TARGET)
    return native_build.build(ipmc_fmu, dest_dir, doc, values)


def build_sensor(dest_dir: Path = DIST) -> Path:
    """Build dist/LaserSensor.fmu."""
    from laser_sensor_fmu import OUTPUT_UNITS
    from models.laser_sensor import SENSOR_PARAMETERS

    meta = slave_meta(OUTPUT_UNITS, SENSOR_PARAMETERS, {
        "response_model": ("", 1, 2, "1 = first-order lag (90 % of a step after response_time), 2 = dead time"),
        "seed": ("", 0, 2**31 - 1, "seed of the noise generator")})
    doc = documentation_html(
        "LaserSensor.fmu: OMRON Z4M-W40 laser displacement sensor",
        "Input: the true deflection y. Output: the reading y_meas, the analog voltage v_out and in_range.",
        meta, [("Model", "<p>" + html.escape(__import__("models.laser_sensor", fromlist=["x"]).__doc__) + "</p>")])
    return package_fmu(FMU_SRC / "laser_sensor_fmu.py", "LaserSensor", meta, doc, dest_dir)


def build_driver(dest_dir: Path = DIST) -> Path:
    """Build dist/VoltageDriver.fmu."""
    from voltage_driver_fmu import OUTPUT_UNITS
    from models.voltage_driver import DRIVER_PARAMETERS

    meta = slave_meta(OUTPUT_UNITS, DRIVER_PARAMETERS, {
        "bits": ("", 1, 32, "DAC resolution in bits"),
        "mode": ("", 0, 3, "0 = external V_cmd, 1 = step, 2 = sine, 3 = square")})
    doc = documentation_html(
        "VoltageDriver.fmu: DAQ analog output / function generator",
        "Input: the commanded voltage V_cmd (external mode). Output: the voltage V applied to the strip.",
        meta, [("Model", "<p>" + html.escape(__import__("models.voltage_driver", fromlist=["x"]).__doc__) + "</p>")])
    return package_fmu(FMU_SRC / "voltage_driver_fmu.py", "VoltageDriver", meta, doc, dest_dir)


def build_all(dest_dir: Path = DIST, params_file: Optional[Path] = None) -> list:
    """Build every FMU of the project and the open-loop bench SSP; return their paths."""
    from controller.bench import build_ssp

    ipmc = build_ipmc(dest_dir, params_file)
    fmus = [ipmc, build_native(dest_dir, ipmc, params_file), build_driver(dest_dir), build_sensor(dest_dir)]
    return fmus + [build_ssp(dest_dir)]


def main(argv: Optional[list] = None) -> int:
    """Command line: python build_fmu.py [--params params.json] [--dest DIR]."""
    ap = argparse.ArgumentParser(description="Build the ipmc-fmu FMUs into dist/")
    ap.add_argument("--params", type=Path, help="params.json whose values become IPMC.fmu's defaults")
    ap.add_argument("--dest", type=Path, default=DIST, help="output directory (default dist/)")
    args = ap.parse_args(argv)
    for path in build_all(args.dest, args.params):
        print(f"built {path}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
