"""The Python FMUs' binary: the one front (front/fmi2_front.c) with the Python back end (python_backend.c,
python_slave.c, python_loader.c), where the embedded interpreter is, and their compilation into one library."""
from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

from .front_tables import C, Column, Tables, write_tables
from .model_description import scalar_variables, value_references
from .object_cache import compile_object
from .platforms import side_by_side
from .sources import FRONT, PYTHON

# the one front, and the Python FMUs' back end: the slave's calls, the slave object, the libpython loader
SOURCES = [FRONT / "fmi2_front.c", PYTHON / "python_backend.c", PYTHON / "python_slave.c", PYTHON / "python_loader.c"]


def python_paths() -> list:
    """Directories where the embedded interpreter may find numpy (recorded at build time)."""
    import numpy

    paths = [str(Path(numpy.__file__).resolve().parent.parent)]
    paths += list(site.getsitepackages()) + [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    return list(dict.fromkeys(paths))


def libpython_candidates() -> str:
    """Colon-separated libpython candidates for the Python FMUs' loader: this interpreter's, then by soname."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    names = [sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")]
    ver = f"{sys.version_info.major}.{sys.version_info.minor}"
    names += [f"libpython{ver}.so.1.0", f"libpython{ver}.so"]
    out = []
    for n in names:
        if n and (n.endswith((".so", ".so.1.0")) or ".so." in n):
            full = os.path.join(libdir, n)
            if os.path.exists(full) and full not in out:
                out.append(full)
    out += [f"libpython{ver}.so.1.0", f"libpython{ver}.so"]
    return ":".join(out)


PROFILE_PREFIX = "ipmcs_"  # the casadi-generated profile of IPMC.fmu's back end


def slots_tables(model_description: bytes, profile: bool) -> Tables:
    """python_vars.h: the Python back end's slots of every variable (the exchange's, the profile's).

    The variables themselves (type, causality, variability, name) are the front's table, fmi2_vars.h; this adds
    what only the Python back end needs, written by fmu_src/build/front_tables.py.
    """
    by_name = value_references(model_description)
    kinds = {sv.get("name"): (typ.tag, sv.get("causality", "local")) for sv, typ in scalar_variables(model_description)}
    names = sorted(by_name, key=by_name.get)
    slots = {n: [0, 0, 0] for n in names}  # profile_slot, in_slot, out_slot
    defines, preamble = [("PY_PROFILE", int(profile))], []
    if profile:  # y_profile[1..N] and slope_tip come from the generated C, from y_tip and L
        from ipmc_fmu.models.mechanical import N_PROFILE

        from ..slaves.guarded_slave import PRIVATE_VR_BASE
        from .plant_codegen import profile_function

        computed = [f"y_profile[{k}]" for k in range(1, N_PROFILE + 1)] + ["slope_tip"]
        for k, name in enumerate(computed):
            slots[name][0] = k + 1
        defines += [("PY_N_PROFILE", len(computed)), ("PY_PROFILE_SZ_W", profile_function(PROFILE_PREFIX).sz_w()),
                    ("PY_VR_Y_TIP", by_name["y_tip"]), ("PY_VR_L", C(f"{PRIVATE_VR_BASE}u")),
                    ("PY_PROFILE_FN", C(f"{PROFILE_PREFIX}profile"))]
        preamble.append(f'#include "{PROFILE_PREFIX}profile.h"')
    # the exchange: every Real input, and every Real output but the profile's (+ L for the profile)
    inputs = [n for n in names if kinds[n] == ("Real", "input")]
    outputs = [n for n in names if kinds[n] == ("Real", "output") and not slots[n][0]]
    for k, n in enumerate(inputs):
        slots[n][1] = k + 1
    for k, n in enumerate(outputs):
        slots[n][2] = k + 1
    out_vrs = [by_name[n] for n in outputs]
    if profile:
        defines.append(("PY_OUT_SLOT_Y_TIP", outputs.index("y_tip")))
        out_vrs.append(PRIVATE_VR_BASE)
        defines.append(("PY_OUT_SLOT_L", len(out_vrs) - 1))
    defines += [("PY_N_IN", len(inputs)), ("PY_N_OUT", len(out_vrs))]
    return Tables("python_vars.h", "fmu_src/build/python_binary.py", defines=defines, preamble=preamble,
                  columns=[Column("Slots", "PY_SLOTS", {n: tuple(v) for n, v in slots.items()}, (0, 0, 0))],
                  arrays=[("uint32_t", "PY_IN_VRS[PY_N_IN + 1]", [by_name[n] for n in inputs] + [0]),
                          ("uint32_t", "PY_OUT_VRS[PY_N_OUT + 1]", out_vrs + [0])])


def compile_python_binary(dest: Path, error_vr: int, model_description: bytes, profile: bool = False) -> None:
    """Compile the front and the Python back end into dest with the system C compiler (RuntimeError if it fails)."""
    from .ipmc_native import fmi_header_dir

    cc = os.environ.get("CC", "cc")
    gen = Path(tempfile.mkdtemp(prefix="ipmc_python_fmu_"))
    write_tables(gen, model_description, True, [slots_tables(model_description, profile)])
    sources = [str(f) for f in SOURCES]
    if profile:
        from .plant_codegen import generate_profile

        sources.append(str(generate_profile(gen, PROFILE_PREFIX)))
    flags = [
        "-fPIC", "-O2", "-fvisibility=hidden", f"-I{gen}", f"-I{PYTHON}", f"-I{FRONT}", f"-I{fmi_header_dir()}",
        f'-DIPMC_LIBPYTHON="{libpython_candidates()}"', f"-DIPMC_ERROR_VR={error_vr}",
        f'-DIPMC_PYTHONHOME="{sys.base_prefix}"',
        f'-DIPMC_PY_VERSION="{sys.version_info.major}.{sys.version_info.minor}"',
        '-DCASADI_SYMBOL_EXPORT=__attribute__((visibility("hidden")))',
    ]
    objects = [gen / f"{Path(f).stem}.o" for f in sources]
    try:
        side_by_side([lambda f=f, o=o: compile_object([cc], flags, Path(f), o)
                      for f, o in zip(sources, objects, strict=True)])
        subprocess.run([cc, "-shared", "-o", str(dest), *map(str, objects), "-ldl", "-lm"], check=True,
                       capture_output=True, text=True)
    except FileNotFoundError:
        raise RuntimeError(f"no C compiler '{cc}' found; install gcc (apt-get install gcc) or set CC") from None
    except subprocess.CalledProcessError as err:
        raise RuntimeError(f"compiling the Python FMU's front and back end failed:\n{err.stderr}") from None
    finally:
        shutil.rmtree(gen, ignore_errors=True)
