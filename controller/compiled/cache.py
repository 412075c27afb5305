"""C sources compiled once into shared libraries in the user's cache, found again by content hash.

The controller's hot paths (the co-simulation loop, the estimator's and the MPC's casadi functions) run
as C when a compiler is at hand and as Python otherwise, with the same numbers.  Nothing here is part of
an FMU: it is this process's own speed-up, so a library lives in the cache, never in dist/.

IPMC_COMPILE=0 turns every compiled path off (the Python paths run instead).
Where: $IPMC_CACHE_DIR, else $XDG_CACHE_HOME/ipmc-fmu, else ~/.cache/ipmc-fmu.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Dict, Optional, Set

FLAGS = ("-fPIC", "-shared", "-std=c99")  # -std=c99: no contraction into FMA, the same numbers as Python
_NOTES: Set[str] = set()  # why a library could not be had, each said once


def enabled() -> bool:
    """False when IPMC_COMPILE=0 asks for the Python paths."""
    return os.environ.get("IPMC_COMPILE", "1").strip() not in ("0", "no", "false", "off")


def cache_dir() -> Path:
    """The folder of the compiled libraries."""
    if os.environ.get("IPMC_CACHE_DIR"):
        return Path(os.environ["IPMC_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "ipmc-fmu"


def compiler() -> Optional[str]:
    """The C compiler: $CC, else cc or gcc on PATH, else None."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return name
    return None


def shared_library(source: str, tag: str, level: str = "-O2", files: Optional[Dict[str, str]] = None) -> Optional[Path]:
    """The library compiled from this C source (compiled on first use); None, with a note once, if it cannot be.

    files: further sources and headers by name, written beside the source (it may #include them).
    """
    if not enabled():
        return None
    cc = compiler()
    if cc is None:
        return _note("no C compiler (cc, gcc or $CC) found: the Python paths run instead, with the same numbers")
    flags = (level, *FLAGS)
    extra = [f"{name}\0{text}" for name, text in sorted((files or {}).items())]
    key = hashlib.sha256("\0".join([source, *extra, cc, *flags, sys.platform]).encode()).hexdigest()[:20]
    out = cache_dir() / f"{tag}-{key}.so"
    if out.is_file():
        return out
    print(f"ipmc: compiling {tag} (first use; kept in {out.parent})", file=sys.stderr, flush=True)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=out.parent, prefix=f".{tag}-") as tmp:
            src = Path(tmp) / f"{tag}.c"
            src.write_text(source, encoding="utf-8")
            for name, text in (files or {}).items():
                (Path(tmp) / name).write_text(text, encoding="utf-8")
            lib = Path(tmp) / out.name
            subprocess.run([cc, *flags, "-o", str(lib), str(src), "-lm"], check=True, capture_output=True,
                           text=True, timeout=300)
            os.replace(lib, out)  # atomic: a concurrent process sees no half-written library
    except (OSError, subprocess.SubprocessError) as err:
        detail = getattr(err, "stderr", "") or str(err)
        return _note(f"compiling {tag} with {cc} failed ({detail.strip()[-300:]}): the Python path runs instead")
    return out


def load_library(source: str, tag: str, level: str = "-O2", files: Optional[Dict[str, str]] = None
                 ) -> Optional[ctypes.CDLL]:
    """The compiled library of this source, loaded; a cached file that does not load is compiled afresh once."""
    for attempt in range(2):
        path = shared_library(source, tag, level, files)
        if path is None:
            return None
        try:
            return ctypes.CDLL(str(path))
        except OSError as err:  # e.g. a file cut short when its disk filled: drop it and compile again
            path.unlink(missing_ok=True)
            if attempt:
                return _note(f"the compiled {tag} does not load ({err}): the Python path runs instead")
    return None


def _note(message: str) -> None:
    if message not in _NOTES:
        _NOTES.add(message)
        print(f"ipmc: note: {message}", file=sys.stderr)
    return None
