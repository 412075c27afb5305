"""Package one pythonfmu slave as an FMU: pythonfmu's build, with this project's C front and documentation.

pythonfmu packs the slave module and ipmc_fmu/{models, fmu_src/slaves/guarded_slave.py} into resources/ (renamed
`ipmc_fmu_<tag>`, `pythonfmu_<tag>`: fmu_src/build/isolation.py); the
slave's own `to_xml` writes units, limits and InitialUnknowns.  This module replaces pythonfmu's binary by the
one front (fmu_src/c/front/fmi2_front.c) with the Python back end (python_backend.c, python_slave.c,
python_loader.c: C only, glibc 2.17) as
binaries/linux64/<id>.so, and adds resources/python_paths.txt and documentation/index.html, generated from the
finished model description.
"""
from __future__ import annotations

import hashlib
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Callable, List, Optional

from .archive import Archive, guid_of, with_guid, without_guid
from .documentation import VarMeta, variables_of
from .isolation import isolate
from .model_description import value_references
from .python_binary import SOURCES, compile_python_binary, python_paths
from .sources import SLAVES


def models_dir() -> Path:
    """The `models` package that travels inside the FMUs (the installed one, or the checkout's)."""
    from ipmc_fmu import models
    return Path(models.__file__).resolve().parent


_BUILD_RAW = """
import json, sys
from pathlib import Path
from pythonfmu.builder import FmuBuilder
a = json.loads(sys.argv[1])
print(FmuBuilder.build_FMU(Path(a["script"]), dest=Path(a["dest"]), project_files=[Path(f) for f in a["files"]],
                           newargs=a["newargs"], needsExecutionTool=False, canGetAndSetFMUstate=True,
                           canSerializeFMUstate=True))
"""


def _build_raw(script: Path, dest: Path, project_files: List[Path], newargs: Optional[dict]) -> Path:
    """pythonfmu's FMU of the slave script, built in a fresh interpreter.

    A Python FMU run in this process puts its resources/ first on sys.path, and its own copies of pythonfmu and
    the slave's modules (without the builder's binaries) would stand in for the installed ones here.
    """
    import json
    import subprocess
    import sys

    args = json.dumps({"script": str(script), "dest": str(dest), "files": [str(f) for f in project_files],
                       "newargs": newargs})
    r = subprocess.run([sys.executable, "-c", _BUILD_RAW, args], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"pythonfmu could not build {script.name}: {r.stderr.strip().splitlines()[-1:]}")
    return Path(r.stdout.strip().splitlines()[-1])


def package_fmu(script: Path, model_identifier: str, documentation: Callable[[VarMeta], str], dest_dir: Path,
                defaults: Optional[dict] = None, profile_in_c: bool = False) -> Path:
    """Build dest_dir/<model_identifier>.fmu from a slave script; documentation(meta) gives its index.html.

    defaults: parameter values the slave starts from (its `defaults` argument; the model description's starts).
    profile_in_c: the Python back end answers y_profile[k] and slope_tip from y_tip and L with the casadi-generated
    `models.mechanical.fixed_point_profile` (a host recording every output then pays ~nothing for them).
    """
    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)
    newargs = {"defaults": defaults} if defaults else None
    with tempfile.TemporaryDirectory(prefix="ipmc_build_") as tmp:
        tmp = Path(tmp)
        paths_file = tmp / "python_paths.txt"
        paths_file.write_text("\n".join(python_paths()) + "\n", encoding="utf-8")
        # a provisional module name; isolate() renames it after what the resources hold
        tag = hashlib.sha1(script.read_bytes() + repr(sorted((newargs or {}).items())).encode()).hexdigest()[:10]
        src = tmp / "src"
        src.mkdir()
        unique = src / f"{script.stem}_{tag}.py"
        shutil.copy2(script, unique)
        # resources/ipmc_fmu/: the models package and the slaves' base class under the project's import name
        # (docs/architecture.md), renamed ipmc_fmu_<tag> by isolate() below
        package = tmp / "ipmc_fmu"
        shutil.copytree(models_dir(), package / "models", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        (package / "fmu_src" / "slaves").mkdir(parents=True)
        shutil.copy2(SLAVES / "guarded_slave.py", package / "fmu_src" / "slaves" / "guarded_slave.py")
        raw = _build_raw(unique, tmp / "raw", [package, paths_file], newargs)
        with zipfile.ZipFile(raw) as zin:
            members = {i.filename: zin.read(i.filename) for i in zin.infolist() if not i.is_dir()
                       and not i.filename.startswith(("binaries/", "documentation/"))}
        members = isolate(members)  # names of its own for the Python it carries (fmu_src/build/isolation.py)
        xml = members.pop("modelDescription.xml")
        guid = guid_of(without_guid(xml), *(name.encode() + b"\0" + members[name] for name in sorted(members)),
                       *(f.read_bytes() for f in SOURCES), f"profile={profile_in_c}")
        xml = with_guid(xml, guid).encode("utf-8")  # a hash of the FMU, not pythonfmu's clock-based uuid1
        binary = tmp / f"{model_identifier}.so"
        compile_python_binary(binary, value_references(xml).get("fmu_error", -1), xml, profile_in_c)
        out = dest_dir / f"{model_identifier}.fmu"
        with Archive(out) as fmu:
            fmu.add("modelDescription.xml", xml)
            for name in sorted(members):
                fmu.add(name, members[name])
            fmu.add("documentation/index.html", documentation(variables_of(xml)))
            fmu.add_file(f"binaries/linux64/{model_identifier}.so", binary)
    return out
