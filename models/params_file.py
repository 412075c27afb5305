"""params.json: a parameter set by FMU parameter names, the one format `ipmc identify` writes and `ipmc build` reads.

Layout: {"parameters": {NAME: {"value": v, "ci95": [lo, hi]} or NAME: v, ...}, ...anything else}.
A plain object {NAME: v, ...} is read too.  Every value is checked against models.parameters.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

from .parameters import PARAMETERS, check_parameter


def read_params(path: Path) -> Dict[str, float]:
    """The validated parameter values of a params.json; ValueError names the file and the problem."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"cannot read parameters from {path}: {err}") from None
    values = data.get("parameters", data) if isinstance(data, dict) else None
    if not isinstance(values, dict):
        raise ValueError(f"{path} must hold a JSON object of FMU parameter names")
    out = {}
    for name, value in values.items():
        if isinstance(value, dict):  # {"value": ..., "ci95": [...]} as written by `ipmc identify`
            value = value.get("value")
        if name not in PARAMETERS:
            raise ValueError(f"{path}: unknown parameter {name!r}; known: {', '.join(PARAMETERS)}")
        try:
            check_parameter(name, value)
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None
        out[name] = float(value)
    return out


def params_document(values: Dict[str, float], ci95: Optional[Dict[str, Sequence[float]]] = None,
                    **info: Any) -> dict:
    """The params.json layout for these values (and 95 % intervals), plus any extra information."""
    ci95 = ci95 or {}
    params = {k: ({"value": float(v), "ci95": [float(c) for c in ci95[k]]} if k in ci95 else float(v))
              for k, v in values.items()}
    return {"parameters": params, **info}
