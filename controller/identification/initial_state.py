"""A record that does not start from rest (`ipmc identify --initial-state fit`, docs/model.md Decision I6).

Its initial state is taken as the state the strip reaches holding the record's first voltage from rest for a time
T (a record whose first seconds were cut off, the usual case, is exactly that), with T estimated per record: the
model is driven from rest through that pre-hold, its residuals start with the record (Record.prehold).  This module
chooses T's start, at the guess: on a grid (0, and 10 samples to MAX_PREHOLD_S in steps of 2^(1/2), refined to one
sample by golden section between the best point's neighbours), by the misfit of the current and of the deflection
(its scale free: k_y is not known yet), every point one counted model evaluation.  The fit (fit.py) then moves T
with the parameters, as a coordinate of its own.
"""
from __future__ import annotations

import dataclasses
from typing import List, Sequence, Tuple

import numpy as np

from ipmc_fmu.models.parameters import IPMCParams

MAX_PREHOLD_S = 120.0  # s: beyond it the migration laws and the charge have long settled at any Table 1-like strip
COARSE = 2.0 ** 0.5


def _misfit(r, p: IPMCParams, sigma_i: float, sigma_y: float) -> float:
    """The record's weighted squared misfit for p from its pre-hold, the deflection's scale fitted in closed form."""
    out = r.response(p.replace(beam=r.y is not None))
    w = r.mask()
    cost = float(np.sum(w * (out["i"] - r.i) ** 2)) / sigma_i**2
    if r.y is not None:
        f, y = out["y_tip"] * w, r.y * w
        k = float(f @ y) / max(float(f @ f), 1e-300)
        cost += float(np.sum((k * f - y) ** 2)) / sigma_y**2
    return cost


def choose_prehold(r, p: IPMCParams) -> Tuple[object, int]:
    """(the record with the pre-hold of least misfit for p, model evaluations)."""
    from ipmc_fmu.controller.identification.fit import noise_level

    sigma_i = noise_level(r.i)
    sigma_y = noise_level(r.y) if r.y is not None else 1.0
    top = int(MAX_PREHOLD_S / r.dt)
    costs = {}

    def cost(m: int) -> float:
        if m not in costs:
            costs[m] = _misfit(dataclasses.replace(r, prehold=m), p, sigma_i, sigma_y)
        return costs[m]

    grid = [0] + sorted({int(round(10 * COARSE ** k)) for k in range(64) if 10 * COARSE ** k <= top})
    j = min(range(len(grid)), key=lambda k: cost(grid[k]))
    lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, len(grid) - 1)]
    while hi - lo > 2:  # golden section to one sample between the best grid point's neighbours
        a, b = lo + int(round(0.382 * (hi - lo))), hi - int(round(0.382 * (hi - lo)))
        if cost(a) <= cost(b):
            hi = b
        else:
            lo = a
    best = min(range(lo, hi + 1), key=cost)
    return dataclasses.replace(r, prehold=best), len(costs)


def choose_preholds(records: Sequence, p: IPMCParams) -> Tuple[List, int]:
    """(every record with its pre-hold for p, model evaluations)."""
    chosen = [choose_prehold(r, p) for r in records]
    return [r for r, _ in chosen], sum(n for _, n in chosen)
