"""Bounded-time checks that a busy machine does not fail: the fastest of a few identical trials."""
from __future__ import annotations

import time
from typing import Any, Callable, Tuple


def timed(fn: Callable[[], Any]) -> Tuple[float, Any]:
    """(wall seconds, result) of one call."""
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def fastest(trial: Callable[[], Tuple[float, Any]], repeats: int = 3) -> Tuple[float, Any]:
    """The (seconds, result) of the fastest of `repeats` trials, each on fresh state: the cost of the work,
    without the scheduling pauses of a shared machine (two test suites on two cores stretched one 10 ms step to 56)."""
    return min((trial() for _ in range(repeats)), key=lambda r: r[0])
