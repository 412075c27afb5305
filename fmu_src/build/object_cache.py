"""Compiled objects kept by what they are compiled from: a build compiles each distinct C file once per compiler.

Every native FMU carries casadi's C of the plant or the controller (ipmcn_setup.c alone is 0.7 MB), and a full
build compiles the same generated files for IPMC_native, IPMC3 and the closed-loop copies, on Linux and win64.
An object is found again by the hash of the compiler (its path and `--version`), the code generation flags and
the preprocessed source, so any change of a header, a flag or the compiler compiles afresh; warning flags do not
change the code and are not part of the key, and a strict build (IPMC_STRICT_C=1) compiles every hand-written file
afresh, so that its warnings are seen, and leaves the objects for the builds after it.

Where: $IPMC_CACHE_DIR/objects, else $XDG_CACHE_HOME/ipmc-fmu/objects, else ~/.cache/ipmc-fmu/objects.
IPMC_BUILD_CACHE=0 compiles every object afresh.  The hand-written C gets -Wall -Wextra (and -Werror with
IPMC_STRICT_C=1, what .ci/run's lint builds with); the generated C, whose first lines say so, gets none.
"""
from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Sequence, Tuple

WARNINGS = ("-Wall", "-Wextra")


def cache_dir() -> Path:
    """The folder of the cached objects."""
    if os.environ.get("IPMC_CACHE_DIR"):
        return Path(os.environ["IPMC_CACHE_DIR"]) / "objects"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "ipmc-fmu" / "objects"


def _on(name: str, default: str) -> bool:
    return os.environ.get(name, default).strip().lower() not in ("0", "no", "false", "off", "")


def strict() -> bool:
    """True when IPMC_STRICT_C=1 makes every warning of the hand-written C an error."""
    return _on("IPMC_STRICT_C", "0")


@functools.lru_cache(maxsize=None)
def compiler_identity(cc: Tuple[str, ...]) -> str:
    """The compiler's resolved path and version text: another compiler, another key."""
    path = shutil.which(cc[0]) or cc[0]
    try:
        version = subprocess.run([*cc, "--version"], capture_output=True, text=True, timeout=120).stdout
    except (OSError, subprocess.SubprocessError):
        version = ""
    return f"{os.path.realpath(path)}\0{' '.join(cc[1:])}\0{version}"


def warning_flags(source: Path) -> Tuple[str, ...]:
    """-Wall -Wextra (-Werror when strict) for hand-written C; nothing for generated C."""
    with open(source, encoding="utf-8", errors="replace") as f:
        head = f.read(300).lower()
    if "generated" in head:
        return ()
    return WARNINGS + (("-Werror",) if strict() else ())


def _key(cc: Sequence[str], flags: Sequence[str], source: Path) -> str:
    """The hash of what the object is made of: compiler, flags (not the -I folders), the preprocessed text."""
    pre = subprocess.run([*cc, "-E", "-P", *flags, str(source)], check=True, capture_output=True).stdout
    digest = hashlib.sha256()
    for part in (compiler_identity(tuple(cc)), *[f for f in flags if not f.startswith("-I")], source.name):
        digest.update(part.encode() + b"\0")
    digest.update(pre)
    return digest.hexdigest()


def compile_object(cc: Sequence[str], flags: Sequence[str], source: Path, obj: Path) -> None:
    """cc -c flags source -o obj, or the object compiled before from the same (subprocess errors as they are)."""
    warnings = warning_flags(source)
    use_cache = _on("IPMC_BUILD_CACHE", "1")
    cached = cache_dir() / f"{_key(cc, flags, source)}.o" if use_cache else None
    if cached is not None and cached.is_file() and not (warnings and strict()):
        shutil.copyfile(cached, obj)
        return
    subprocess.run([*cc, "-c", *flags, *warnings, "-o", str(obj), str(source)], check=True, capture_output=True,
                   text=True)
    if cached is not None:
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            fd, part = tempfile.mkstemp(dir=cached.parent, suffix=".part")
            os.close(fd)
            shutil.copyfile(obj, part)
            os.replace(part, cached)  # whole or not at all, whoever else builds at the same time
        except OSError:
            pass  # a cache that cannot be written only costs time
