"""Reference trajectories of the control scenarios (thesis section 5.5)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ipmc_fmu.models.experiments import CLOSED_LOOP, SINE_AMPLITUDE, SINE_FREQUENCY, STEP_HEIGHT  # noqa: F401 (re-exported)


@dataclass
class Scenario:
    """A reference y_ref(t) and its default duration."""

    name: str
    reference: Callable[[float], float]
    duration: float


def step() -> Scenario:
    """4.5 mm step at t = 0."""
    return Scenario("step", lambda t: STEP_HEIGHT if t >= 0.0 else 0.0, CLOSED_LOOP["step"]["stop_time"])


def sine() -> Scenario:
    """3 mm, 0.6 Hz sine for 20 s."""
    return Scenario("sine", lambda t: SINE_AMPLITUDE * math.sin(2 * math.pi * SINE_FREQUENCY * t),
                    CLOSED_LOOP["sine"]["stop_time"])


_FILES: dict = {}  # (path, size, mtime) -> Scenario: a large reference is read once per process


def from_file(path: Path) -> Scenario:
    """Reference from a CSV with columns time (s), y_ref (m); linear interpolation, held at the ends."""
    p = Path(path)
    key = (str(p.resolve()), *((p.stat().st_size, p.stat().st_mtime_ns) if p.is_file() else (None, None)))
    if key[1] is not None and key in _FILES:
        return _FILES[key]
    scen = _read_reference(p)
    if key[1] is not None:
        _FILES.clear()
        _FILES[key] = scen
    return scen


def _read_reference(path: Path) -> Scenario:
    from ipmc_fmu.controller.reporting.results import read_csv

    path = Path(path)
    if path.is_dir():
        raise ValueError(f"reference file {path} is a folder; give a CSV file with columns time, y_ref")
    if not path.is_file():
        raise FileNotFoundError(f"reference file {path} does not exist")
    try:
        cols = read_csv(path)
    except ValueError as err:
        raise ValueError(f"reference file {path}: {err}") from None
    for name in ("time", "y_ref"):
        if name not in cols:
            raise ValueError(f"reference file {path}: missing column {name!r} (found {', '.join(cols)})")
    t, y = cols["time"], cols["y_ref"]
    bad = np.nonzero(~np.isfinite(t) | ~np.isfinite(y))[0]
    if bad.size:
        raise ValueError(f"reference file {path}, data row {bad[0] + 1}: non-numeric or non-finite value")
    if t.size < 2 or np.any(np.diff(t) <= 0):
        row = int(np.argmax(np.diff(t) <= 0)) + 2 if t.size >= 2 else 1
        raise ValueError(f"reference file {path}, data row {row}: time must increase strictly (>= 2 rows)")
    return Scenario("file", _interpolator(t, y), float(t[-1]))


def _interpolator(t: np.ndarray, y: np.ndarray) -> Callable[[float], float]:
    """Linear interpolation held at the ends, O(log n) per call (np.interp scans the table: 4 ms at 2e6 rows)."""
    t0, t1, y0, y1 = float(t[0]), float(t[-1]), float(y[0]), float(y[-1])

    def reference(tt: float) -> float:
        if tt <= t0:
            return y0
        if tt >= t1:
            return y1
        k = int(np.searchsorted(t, tt, side="right"))  # t[k-1] <= tt < t[k]
        w = (tt - t[k - 1]) / (t[k] - t[k - 1])
        return float(y[k - 1] + w * (y[k] - y[k - 1]))

    return reference


def make(name: str, reference: Optional[Path] = None) -> Scenario:
    """Scenario by name: step, sine or file."""
    if name == "step":
        return step()
    if name == "sine":
        return sine()
    if name == "file":
        if reference is None:
            raise ValueError("--scenario file needs --reference ref.csv")
        return from_file(reference)
    raise ValueError(f"scenario {name!r} is unknown; choose step, sine or file")
