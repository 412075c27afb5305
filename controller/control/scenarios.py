"""Reference trajectories of the control scenarios (thesis section 5.5)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Tuple

import numpy as np

from ipmc_fmu.models.experiments import CLOSED_LOOP, SINE_AMPLITUDE, SINE_FREQUENCY, STEP_HEIGHT  # noqa: F401 (re-exported)


@dataclass
class Scenario:
    """A reference y_ref(t), its default duration and what it is (kind, amplitude or height, frequency)."""

    name: str
    reference: Callable[[float], float]
    duration: float
    amplitude: Optional[float] = None  # m: the sine's amplitude, the step's height
    frequency: Optional[float] = None  # Hz: the sine's


def step(height: float = STEP_HEIGHT) -> Scenario:
    """A step of `height` (default the thesis's 4.5 mm) at t = 0."""
    return Scenario("step", lambda t: height if t >= 0.0 else 0.0, CLOSED_LOOP["step"]["stop_time"], height)


def sine(amplitude: float = SINE_AMPLITUDE, frequency: float = SINE_FREQUENCY) -> Scenario:
    """A sine of `amplitude` and `frequency` (default the thesis's 3 mm, 0.6 Hz) for 20 s."""
    w = 2 * math.pi * frequency
    return Scenario("sine", lambda t: amplitude * math.sin(w * t), CLOSED_LOOP["sine"]["stop_time"], amplitude,
                    frequency)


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


def make(name: str, reference=None, amplitude: Optional[float] = None,
         frequency: Optional[float] = None, step_height: Optional[float] = None) -> Scenario:
    """Scenario by name: step (of step_height), sine (of amplitude, frequency; None: the thesis's) or file
    (reference: a CSV's path, or its reference_table)."""
    given = {"--amplitude": amplitude, "--frequency": frequency, "--step-height": step_height}
    applies = {"step": ("--step-height",), "sine": ("--amplitude", "--frequency"), "file": ()}
    if name not in applies:
        raise ValueError(f"scenario {name!r} is unknown; choose step, sine or file")
    wrong = [k for k, v in given.items() if v is not None and k not in applies[name]]
    if wrong:
        raise ValueError(f"{', '.join(wrong)} {'does' if len(wrong) == 1 else 'do'} not apply to the {name} scenario "
                         f"(--amplitude and --frequency are the sine's, --step-height the step's)")
    for option, value, lo, hi, unit in (("--amplitude", amplitude, 0.0, 1.0, "m"),
                                        ("--frequency", frequency, 0.0, 1000.0, "Hz"),
                                        ("--step-height", step_height, -1.0, 1.0, "m")):
        if value is not None and not (math.isfinite(value) and lo < value <= hi and value != 0.0):
            raise ValueError(f"{option} = {value!r} {unit} is outside the allowed range ({lo:g}, {hi:g}] {unit}"
                             + (" and not 0" if lo < 0 else ""))
    if name == "step":
        return step(STEP_HEIGHT if step_height is None else step_height)
    if name == "sine":
        return sine(SINE_AMPLITUDE if amplitude is None else amplitude,
                    SINE_FREQUENCY if frequency is None else frequency)
    if reference is None:
        raise ValueError("--scenario file needs --reference ref.csv")
    if isinstance(reference, tuple):  # (times, values) as read from a file elsewhere (a sweep's workers)
        return Scenario("file", _interpolator(np.asarray(reference[0]), np.asarray(reference[1])),
                        float(reference[0][-1]))
    return from_file(reference)


def reference_table(path: Path) -> Tuple[Tuple[float, ...], Tuple[float, ...]]:
    """(times, y_ref) of a reference file, checked, as plain tuples (picklable, hashable: sent to workers)."""
    from ipmc_fmu.controller.reporting.results import read_csv

    from_file(path)  # every check of the file, with its messages
    cols = read_csv(path)
    return tuple(float(v) for v in cols["time"]), tuple(float(v) for v in cols["y_ref"])
