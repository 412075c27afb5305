"""Writing results: CSV and JSON written atomically (never a half-written file)."""
from __future__ import annotations

import json
import math
import os
import warnings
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
    """Read the numeric columns of a CSV with a header row (text cells are NaN); ValueError if it holds no data."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path} is a folder, not a CSV file")
    with open(path, encoding="utf-8-sig", errors="replace") as fh:  # -sig: Excel's "CSV UTF-8" starts with a BOM
        header = fh.readline()
    names = [n.strip().strip('"') for n in header.strip().split(",")] if header.strip() else []
    if not names or not any(names):
        raise ValueError(f"{path} is empty: a header row (e.g. time,V,i) and data rows are needed")
    try:  # numeric files: numpy's fast parser (2 million rows in seconds)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": reported below
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=float)
    except ValueError:
        try:
            gen = np.genfromtxt(path, delimiter=",", names=True, encoding="utf-8-sig")
        except ValueError as err:  # numpy lists every bad line: the first one is the message
            lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
            first = next((ln for ln in lines if ln.startswith("Line #")), lines[-1] if lines else "unreadable")
            raise ValueError(f"{path}: malformed CSV: {first.replace('Line #', 'line ')}") from None
        data = np.column_stack([np.atleast_1d(gen[n]) for n in gen.dtype.names]) if gen.size else np.empty((0, 0))
    if data.size == 0 or data.shape[0] == 0:
        raise ValueError(f"{path} has a header but no data rows")
    if data.shape[1] != len(names):
        raise ValueError(f"{path}: {len(names)} column names but {data.shape[1]} columns of data")
    return {n: data[:, k] for k, n in enumerate(names)}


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
