"""Writing results: CSV and JSON written atomically (never a half-written file)."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Dict, Sequence

import numpy as np


def _atomic_write(path: Path, text: str) -> None:
    path = Path(path)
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
    rows = zip(*[list(columns[n]) for n in names]) if names else []
    lines = [",".join(names)] + [",".join(_cell(v) for v in row) for row in rows]
    _atomic_write(path, "\n".join(lines) + "\n")
    return Path(path)


def read_csv(path: Path) -> Dict[str, np.ndarray]:
    """Read the numeric columns of a CSV written by write_csv (or any CSV with a header); text is NaN."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {n: np.atleast_1d(data[n]) for n in data.dtype.names}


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
