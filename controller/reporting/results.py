"""Writing results: CSV and JSON written atomically (never a half-written file)."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Dict, Sequence

import numpy as np


def project_version() -> str:
    """The installed ipmc-fmu version (pyproject.toml is its one place), recorded with results."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ipmc-fmu")
    except PackageNotFoundError:  # a checkout that was never installed
        return "0+checkout"


def check_output_file(path: Path) -> Path:
    """Refuse an output path that exists and is not a regular file (a device, a folder), or cannot be written."""
    path = Path(path)
    if path.exists() and not path.is_file():
        raise ValueError(f"output {path} exists and is not a regular file; refusing to replace it")
    check_output_dir(path.parent)
    return path


def check_output_dir(path: Path, files: Sequence[str] = ()) -> Path:
    """Refuse an output folder that is not a folder or cannot be written, and a file of `files` in it that is not a
    regular file (ValueError naming it); creates nothing, so that a refused command leaves nothing behind."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"output folder {path} exists and is not a folder")
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"output folder {path} cannot be written ({existing} is not a writable folder)")
    for name in files:
        check_output_file(path / name)
    return path


def _atomic_write(path: Path, text: str) -> None:
    path = check_output_file(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _cell(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace('"', "'").replace("\n", " ") + '"'
    return repr(float(v))


def write_csv(path: Path, columns: Dict[str, Sequence]) -> Path:
    """Write equal-length columns as CSV with a header row (numbers, or quoted text)."""
    names = list(columns)
    rows = zip(*[list(columns[n]) for n in names], strict=True) if names else []
    lines = [",".join(names)] + [",".join(_cell(v) for v in row) for row in rows]
    _atomic_write(path, "\n".join(lines) + "\n")
    return Path(path)


def read_csv(path: Path) -> Dict[str, np.ndarray]:
    """Read the numeric columns of a CSV with a header row (text cells are NaN; the separator and a decimal comma
    are detected, controller.reporting.lab_csv); ValueError if it holds no data."""
    from ipmc_fmu.controller.reporting.lab_csv import read_table

    return read_table(path).columns


def write_json(path: Path, obj: dict) -> Path:
    """Write JSON (non-finite floats become null)."""
    def clean(o):
        if isinstance(o, float) and not math.isfinite(o):
            return None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        if isinstance(o, np.generic):
            return clean(o.item())
        return o
    _atomic_write(path, json.dumps(clean(obj), indent=2) + "\n")
    return Path(path)
