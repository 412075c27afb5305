"""Bounded-cost checks that a busy machine does not fail: CPU seconds of this process, not the wall clock."""
from __future__ import annotations

import time
from typing import Any, Callable, Tuple


def timed(fn: Callable[[], Any]) -> Tuple[float, Any]:
    """(CPU seconds of this process, result) of one call: another process on the core does not count."""
    t0 = time.process_time()
    out = fn()
    return time.process_time() - t0, out


def fastest(trial: Callable[[], Tuple[float, Any]], repeats: int = 3) -> Tuple[float, Any]:
    """The (seconds, result) of the cheapest of `repeats` trials, each on fresh state (cache and page-fault noise)."""
    return min((trial() for _ in range(repeats)), key=lambda r: r[0])
