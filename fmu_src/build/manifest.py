"""dist/manifest.json: which parameters and which source built each FMU of a folder, and what is stale there.

    {"parameters": {"source": ..., "sha256": ..., "values": {...}}, "source_sha256": ...,
     "files": {"IPMC.fmu": {"sha256": ..., "guid": ..., "source_sha256": ..., "platforms": "host"}, ...}}

`source_sha256` hashes the files that go into the FMUs (models/, fmu_src/, controller/control/) and the versions
of the packages that build them; each file records the source and the platforms it was built from, and a file
built from other source, changed since, or missing is stale (built again: the same bytes where the source is the
same).  A folder built for other parameters is never replaced by a command that merely needs FMUs: it builds
beside it (`beside`).
"""
from __future__ import annotations

import hashlib
import json
import re
import zipfile
from functools import lru_cache
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from ipmc_fmu.models.params_file import ParameterSet

from .sources import FMU_SRC

MANIFEST = "manifest.json"


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def fmu_guid(path: Path) -> Optional[str]:
    """The guid (FMI 2.0) or instantiationToken (FMI 3.0) of an FMU's modelDescription.xml; None for an SSP."""
    try:
        with zipfile.ZipFile(path) as z:
            text = z.read("modelDescription.xml").decode("utf-8", "replace")
    except (KeyError, OSError, zipfile.BadZipFile):
        return None
    m = re.search(r'\b(?:guid|instantiationToken)\s*=\s*"([^"]*)"', text)
    return m.group(1) if m else None


def file_record(path: Path, platforms: str = "host") -> dict:
    """{"sha256", "guid", "source_sha256", "platforms"} of one built file."""
    return {"sha256": file_sha256(path), "guid": fmu_guid(path), "source_sha256": source_sha256(),
            "platforms": platforms}


@lru_cache(maxsize=1)
def source_sha256() -> str:
    """Hash of the source that builds the FMUs: models/ and fmu_src/ files, and the builders' versions."""
    from importlib import metadata

    digest = hashlib.sha256()
    roots = [FMU_SRC.parent / "models", FMU_SRC, FMU_SRC.parent / "controller" / "control"]  # the last: IPMC_MPC.fmu
    for root in roots:
        for f in sorted(root.rglob("*")):
            if f.is_file() and f.suffix in (".py", ".c", ".h", ".json") and "__pycache__" not in f.parts:
                digest.update(f"{root.name}/{f.relative_to(root).as_posix()}\0".encode() + f.read_bytes())
    for package in ("pythonfmu", "casadi"):
        try:
            digest.update(f"{package}={metadata.version(package)}\0".encode())
        except metadata.PackageNotFoundError:
            pass
    return digest.hexdigest()


def read_manifest(folder: Path) -> Optional[dict]:
    """The folder's manifest, or None (none, or unreadable: then nothing in the folder is trusted)."""
    try:
        data = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("files"), dict) else None


def write_manifest(folder: Path, params: ParameterSet, files: List[Path], platforms: str = "host") -> Path:
    """Record the parameters, the source and every file built into folder (written atomically)."""
    folder = Path(folder)
    old = read_manifest(folder)
    same = old and old.get("parameters", {}).get("sha256") == params.sha256
    entries = {n: e for n, e in old["files"].items() if (folder / n).exists()} if same else {}
    entries.update({Path(f).name: file_record(Path(f), platforms) for f in files})
    doc = {"parameters": params.record(), "source_sha256": source_sha256(), "files": dict(sorted(entries.items()))}
    part = folder / (MANIFEST + ".partial")
    part.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    part.replace(folder / MANIFEST)
    return folder / MANIFEST


def _fresh(folder: Path, name: str, entry: Optional[dict], default_source: Optional[str], platforms: str,
           native: Sequence[str]) -> bool:
    """True if the recorded file is there unchanged, from this source, for these platforms."""
    if entry is None or not (folder / name).is_file() or file_sha256(folder / name) != entry.get("sha256"):
        return False
    if entry.get("source_sha256", default_source) != source_sha256():
        return False
    return not (platforms == "all" and name in native and entry.get("platforms") != "all")


def stale_files(folder: Path, params: ParameterSet, names: List[str], platforms: str = "host",
                native: Sequence[str] = ()) -> Optional[List[str]]:
    """Which of names must be (re)built in folder for params; None if the folder holds another parameter set.

    native: the names whose binaries depend on the platforms (built for "host", they are stale for "all")."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    present = [n for n in names if (folder / n).exists()]
    if manifest is None:
        return list(names) if not present else None  # FMUs of unknown parameters: not ours to replace
    if manifest.get("parameters", {}).get("sha256") != params.sha256:
        return None
    files: Dict[str, dict] = manifest["files"]
    return [n for n in names
            if not _fresh(folder, n, files.get(n), manifest.get("source_sha256"), platforms, native)]


def manifest_parameters(folder: Path) -> str:
    """How a folder's parameters are named in messages."""
    m = read_manifest(folder)
    if m is None:
        return "unknown parameters (no manifest.json)"
    p = m.get("parameters", {})
    return f"{p.get('source', '?')} (parameters {str(p.get('sha256', '?'))[:12]})"


def beside(folder: Path, params: ParameterSet) -> Path:
    """Where the FMUs of params go when folder holds another parameter set."""
    return Path(folder) / f"params-{params.sha256[:12]}"
