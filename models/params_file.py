"""params.json: a parameter set by FMU parameter names, the one format `ipmc identify` writes and every command reads.

Layout: {"parameters": {NAME: {"value": v, "ci95": [lo, hi]} or NAME: v, ...}, ...anything else}.
A plain object {NAME: v, ...} is read too.  Every value is checked against models.parameters.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

from .parameters import PARAMETERS, IPMCParams, check_parameter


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


TABLE_1_SOURCE = "Table 1 (specimen A)"


@dataclass(frozen=True)
class ParameterSet:
    """A strip's full parameter set (every FMU parameter), where it came from, and its SHA-256."""

    values: Dict[str, float]
    source: str = TABLE_1_SOURCE

    @property
    def sha256(self) -> str:
        """Hash of the values (names sorted, floats exact): the identity of the strip in manifests and summaries."""
        text = json.dumps({k: float(v).hex() for k, v in sorted(self.values.items())}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    def params(self) -> IPMCParams:
        """The values as model parameters."""
        return IPMCParams().replace(**self.values)

    def record(self) -> dict:
        """What a summary.json, campaign.json or manifest.json says of it."""
        return {"source": self.source, "sha256": self.sha256, "values": dict(sorted(self.values.items()))}

    def label(self) -> str:
        """One-line name for messages: source and the hash's first 12 digits."""
        return f"{self.source} (parameters {self.sha256[:12]})"


def as_parameter_set(strip: Any, source: str = "parameters given from Python") -> ParameterSet:
    """A ParameterSet from what a user has at hand: a ParameterSet, model parameters (e.g. `fit(...).params`), a
    dict of values over Table 1, or the path of a params.json."""
    if isinstance(strip, ParameterSet):
        return strip
    if isinstance(strip, (str, Path)):
        return parameter_set(Path(strip))
    if isinstance(strip, IPMCParams):
        values = {name: float(getattr(strip, name)) for name in PARAMETERS}
    elif isinstance(strip, dict):
        unknown = sorted(set(strip) - set(PARAMETERS))
        if unknown:
            raise ValueError(f"params: {', '.join(unknown)} are not parameters of the strip (known: "
                             f"{', '.join(PARAMETERS)})")
        defaults = IPMCParams()
        values = {name: float(strip.get(name, getattr(defaults, name))) for name in PARAMETERS}
    else:
        raise TypeError(f"params = {strip!r}: give a ParameterSet, IPMCParams (e.g. fit(...).params), a dict of "
                        f"values or the path of a params.json")
    IPMCParams().replace(**values)  # a set that the model accepts as a whole
    return ParameterSet(values, source)


def parameter_set(path: Optional[Path] = None) -> ParameterSet:
    """The strip of a params.json (the values it gives over Table 1), or Table 1 itself without a file."""
    defaults = IPMCParams()
    given = read_params(path) if path is not None else {}
    values = {name: float(given.get(name, getattr(defaults, name))) for name in PARAMETERS}
    IPMCParams().replace(**values)  # a set that the model accepts as a whole
    return ParameterSet(values, str(path) if path is not None else TABLE_1_SOURCE)
