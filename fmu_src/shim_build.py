"""The loader shim of the Python FMUs (fmu_src/shim.c): where the embedded interpreter is, and its compilation."""
from __future__ import annotations

import os
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

SHIM_SOURCE = Path(__file__).resolve().parent / "shim.c"


def python_paths() -> list:
    """Directories where the embedded interpreter may find numpy (recorded at build time)."""
    import numpy

    paths = [str(Path(numpy.__file__).resolve().parent.parent)]
    paths += list(site.getsitepackages()) + [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    return list(dict.fromkeys(paths))


def libpython_candidates() -> str:
    """Colon-separated libpython candidates for the shim: this interpreter's, then by soname."""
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


def compile_shim(dest: Path, impl_name: str, error_vr: int) -> None:
    """Compile shim.c into dest with the system C compiler (RuntimeError with the compiler's message)."""
    cc = os.environ.get("CC", "cc")
    cmd = [
        cc, "-shared", "-fPIC", "-O2", "-o", str(dest), str(SHIM_SOURCE), "-ldl", "-lm",
        f'-DSHIM_IMPL="{impl_name}"', f'-DSHIM_LIBPYTHON="{libpython_candidates()}"', f"-DSHIM_ERROR_VR={error_vr}",
        f'-DSHIM_PYTHONHOME="{sys.base_prefix}"',
    ]
    try:
        subprocess.run(cmd, check=True, capture_output=True, text=True)
    except FileNotFoundError:
        raise RuntimeError(f"no C compiler '{cc}' found; install gcc (apt-get install gcc) or set CC") from None
    except subprocess.CalledProcessError as err:
        raise RuntimeError(f"compiling the loader shim failed:\n{err.stderr}") from None
