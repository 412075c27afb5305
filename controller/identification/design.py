"""Experiments designed for the strip: `ipmc design`.

A voltage record for the lab chosen to pin the parameters down: D-optimal, i.e. maximising log det of the Fisher
information F = Ji Ji' / s_i^2 + Jy Jy' / s_y^2 of the fit's own coordinates, with the exact sensitivities the fit
uses (models.trajectory.simulate_record_jacobian), for the current guess of the strip.  The record is a sequence of
held voltages within +-V_max, each change ramped at the slew limit, and its predicted tip deflection stays within the
sensor's range.  The search is deterministic and counts model evaluations (docs/model.md, Decision I5): families of
hold times scaled to the strip's time constants (the bending mode's period, the migration laws' 1/beta), the best
of them refined by changing one held level or hold time at a time.

The predicted 95 % half-width of each parameter is 1.96 sqrt((F^-1)_jj), relative to the parameter (the fit's
coordinates are logarithms; k_y is relative to itself; E = rho 12/h^2 (omega L^2/beta_1^2)^2 has twice omega's).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np

from ipmc_fmu.models.mechanical import mode_frequency
from ipmc_fmu.models.parameters import IPMCParams
from ipmc_fmu.models.trajectory import JACOBIAN_COORDINATES, simulate_record_jacobian

Z95 = 1.959963984540054
PARAMETERS = ("R_p", "r_0", "r_1", "beta_r", "C_0", "c_1", "beta_c", "k_y", "E", "zeta")
SEARCH_EVALUATIONS = 24  # candidates from the families of hold times
REFINE_EVALUATIONS = 36  # one change of one segment each


@dataclass(frozen=True)
class DesignLimits:
    """What the record must respect: its length and rate, the strip's voltage and slew, the sensor's range."""

    duration: float = 60.0  # s
    rate: float = 1000.0  # Hz
    V_max: float = 0.3  # V
    slew: float = 50.0  # V/s: the MPC's 0.5 V per 10 ms sample
    y_max: float = 10e-3  # m: the laser sensor's half range
    noise_i: float = 1e-5  # A: the current's white noise assumed for the information
    noise_y: float = 5e-6  # m: the deflection's (the bench's sensor)

    def samples(self) -> int:
        """Samples of the record."""
        return int(round(self.duration * self.rate))

    def check(self, p: IPMCParams) -> None:
        """ValueError naming the value and its limit."""
        for name, value, lo, hi in (("duration", self.duration, 1.0, 3600.0), ("rate", self.rate, 10.0, 1e5),
                                    ("V_max", self.V_max, 1e-6, p.V_max), ("slew", self.slew, 1e-6, 1e9),
                                    ("y_max", self.y_max, 1e-9, 1.0), ("noise_i", self.noise_i, 1e-15, 1.0),
                                    ("noise_y", self.noise_y, 1e-15, 1.0)):
            if not (math.isfinite(value) and lo <= value <= hi):
                limit = " (the strip's V_max)" if name == "V_max" else ""
                raise ValueError(f"{name} = {value!r} is outside the allowed range [{lo:g}, {hi:g}]{limit}")
        if self.samples() > 2_000_000:
            raise ValueError(f"duration x rate = {self.samples()} samples; at most 2000000")


@dataclass
class Segments:
    """A record as held levels (V) and their hold times (samples)."""

    levels: List[float]
    holds: List[int]

    def voltage(self, n: int, slew_per_sample: float) -> np.ndarray:
        """The n-sample record: each level held, every change ramped at the slew limit."""
        V = np.zeros(n)
        k, v = 0, 0.0
        for level, hold in zip(self.levels, self.holds, strict=True):
            m = min(hold, n - k)
            if m <= 0:
                break
            ramp = v + np.sign(level - v) * slew_per_sample * np.arange(1, m + 1)
            V[k:k + m] = np.where(np.abs(ramp - v) < abs(level - v), ramp, level)
            k, v = k + m, float(V[k + m - 1])
        return V


@dataclass
class Design:
    """The designed record and what it predicts, beside the plain step's and a random square wave's."""

    V: np.ndarray
    dt: float
    half_widths: Dict[str, Dict[str, float]]  # record kind -> parameter -> relative 95 % half-width
    log_det: Dict[str, float]
    peak_deflection: Dict[str, float]
    evaluations: int = 0


def information(V: np.ndarray, dt: float, p: IPMCParams, limits: DesignLimits) -> Tuple[np.ndarray, float]:
    """(Fisher information of the fit's 10 coordinates, peak |y_tip|) of the record V under the guess p."""
    out, Ji, Jy = simulate_record_jacobian(V, dt, p.replace(R_series=0.0, beam=True))
    F = Ji @ Ji.T / limits.noise_i**2 + Jy @ Jy.T / limits.noise_y**2
    return F, float(np.max(np.abs(out["y_tip"])))


def half_widths(F: np.ndarray, p: IPMCParams) -> Dict[str, float]:
    """Relative 95 % half-width of each parameter from the information F (inf where F does not determine it)."""
    scale = np.sqrt(np.clip(np.diag(F), 1e-300, None))
    Fs = F / np.outer(scale, scale)  # the same information, conditioned for the inverse
    try:
        cov = np.linalg.inv(Fs) / np.outer(scale, scale)
        sd = np.sqrt(np.diag(cov))
        if np.linalg.cond(Fs) > 1e14 or not np.all(np.isfinite(sd)):
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        sd = np.full(len(F), np.inf)
    rel = dict(zip(JACOBIAN_COORDINATES, Z95 * sd, strict=True))
    rel["k_y"] = rel["k_y"] / max(abs(p.k_y), 1e-300)
    rel["E"] = 2.0 * rel.pop("omega")
    return {k: float(rel[k]) for k in PARAMETERS}


def log_det(F: np.ndarray) -> float:
    """log det F (-inf if singular): the D-criterion."""
    sign, value = np.linalg.slogdet(F)
    return float(value) if sign > 0 else -math.inf


def plain_step(limits: DesignLimits) -> np.ndarray:
    """The plain record: V_max held throughout (reached at the slew limit)."""
    return Segments([limits.V_max], [limits.samples()]).voltage(limits.samples(), limits.slew / limits.rate)


def square_wave(limits: DesignLimits, seed: int = 1) -> np.ndarray:
    """A random square wave: +-V_max held 0.05-0.5 s each (seeded), at the slew limit."""
    rng = np.random.default_rng(seed)
    n = limits.samples()
    holds = [max(1, int(rng.uniform(0.05, 0.5) * limits.rate)) for _ in range(int(n / (0.05 * limits.rate)) + 1)]
    levels = [limits.V_max * (1 if j % 2 == 0 else -1) for j in range(len(holds))]
    return Segments(levels, holds).voltage(n, limits.slew / limits.rate)


def time_scales(p: IPMCParams) -> Tuple[float, float]:
    """(the bending mode's period, the slowest migration law's time constant 1/beta) in s."""
    f_mode = float(mode_frequency(p.E, p.rho, p.L, p.h)) / (2.0 * math.pi)
    return 1.0 / f_mode, 1.0 / max(min(p.beta_r, p.beta_c), 1e-6)


def _family(rng: np.random.Generator, n: int, rate: float, holds_s: Tuple[float, float], V_max: float,
            levels: str) -> Segments:
    """Held levels (binary +-V_max, uniform, or five levels) with log-uniform hold times within holds_s."""
    lo, hi = (max(1, int(round(h * rate))) for h in holds_s)
    holds, levs, total = [], [], 0
    while total < n:
        h = int(round(math.exp(rng.uniform(math.log(lo), math.log(max(hi, lo + 1))))))
        v = {"binary": V_max * rng.choice((-1.0, 1.0)), "uniform": rng.uniform(-V_max, V_max),
             "five": V_max * rng.choice((-1.0, -0.5, 0.0, 0.5, 1.0))}[levels]
        holds.append(max(1, h))
        levs.append(float(v))
        total += holds[-1]
    return Segments(levs, holds)


MIXES = ((1.0, 0.0, 0.0), (0.7, 0.3, 0.0), (0.5, 0.3, 0.2), (0.3, 0.5, 0.2), (0.6, 0.2, 0.2), (0.0, 0.7, 0.3))


def _mixed(rng: np.random.Generator, n: int, rate: float, mode: float, slow: float, V_max: float,
           mix: Tuple[float, float, float]) -> Segments:
    """Pieces drawn with the probabilities mix: a square wave's hold (+-V_max, 0.05-0.5 s), a burst of 2-7 cycles
    near the bending mode's period (its frequency and damping), a long hold at a uniform level (the migration
    laws' rates)."""
    holds, levs, sign = [], [], 1.0
    while sum(holds) < n:
        kind = rng.choice(3, p=np.asarray(mix) / sum(mix))
        if kind == 0:
            sign = -sign
            holds.append(max(1, int(rng.uniform(0.05, 0.5) * rate)))
            levs.append(sign * V_max)
        elif kind == 1:
            level, base = V_max * rng.uniform(0.2, 1.0), rng.uniform(-0.5, 0.5) * V_max
            half = max(1, int(round(mode / 2 * rate * rng.uniform(0.85, 1.15))))
            for j in range(2 * int(rng.integers(2, 8))):
                holds.append(half)
                levs.append(float(np.clip(base + (level if j % 2 == 0 else -level), -V_max, V_max)))
        else:
            holds.append(max(1, int(rate * math.exp(rng.uniform(math.log(mode), math.log(3 * slow))))))
            levs.append(float(rng.uniform(-V_max, V_max)))
    return Segments(levs, holds)


def design(p: IPMCParams, limits: DesignLimits, seed: int = 1) -> Design:
    """The D-optimal record for the guess p within limits (deterministic: seeded, counted evaluations)."""
    limits.check(p)
    n, dt, per_sample = limits.samples(), 1.0 / limits.rate, limits.slew / limits.rate
    rng = np.random.default_rng(seed)
    mode, slow = time_scales(p)
    spans = [(mode / 4, mode * 2), (mode / 2, min(3 * slow, limits.duration / 4)),
             (slow / 2, min(4 * slow, limits.duration / 2)), (mode / 4, min(slow, limits.duration / 4))]
    kinds = ("binary", "uniform", "five")
    best, best_value, evaluations = None, -math.inf, 0

    def score(seg: Segments) -> float:  # a record whose deflection leaves the sensor's range: scaled into it
        nonlocal evaluations
        for _ in range(2):
            evaluations += 1
            F, peak = information(seg.voltage(n, per_sample), dt, p, limits)
            if peak <= limits.y_max:
                return log_det(F)
            seg.levels = [v * 0.95 * limits.y_max / peak for v in seg.levels]  # the deflection is nearly linear in V
        return -math.inf

    for j in range(SEARCH_EVALUATIONS):
        seg = (_mixed(rng, n, limits.rate, mode, slow, limits.V_max, MIXES[(j // 2) % len(MIXES)]) if j % 2 else
               _family(rng, n, limits.rate, spans[(j // 2) % len(spans)], limits.V_max, kinds[(j // 8) % 3]))
        value = score(seg)
        if value > best_value:
            best, best_value = seg, value
    if best is None:
        raise ValueError(f"no record within V_max = {limits.V_max:g} V keeps the predicted deflection within "
                         f"y_max = {limits.y_max:g} m; lower --V-max")
    for _ in range(REFINE_EVALUATIONS):  # one segment's level or hold changed at a time, kept if it gains
        trial = Segments(list(best.levels), list(best.holds))
        k = int(rng.integers(len(trial.levels)))
        if rng.random() < 0.5:
            trial.levels[k] = float(rng.uniform(-limits.V_max, limits.V_max))
        else:
            trial.holds[k] = max(1, int(trial.holds[k] * math.exp(rng.uniform(-1.0, 1.0))))
        value = score(trial)
        if value > best_value:
            best, best_value = trial, value
    records = {"designed": best.voltage(n, per_sample), "step": plain_step(limits),
               "square wave": square_wave(limits, seed)}
    widths, dets, peaks = {}, {}, {}
    for kind, V in records.items():
        F, peaks[kind] = information(V, dt, p, limits)
        widths[kind], dets[kind] = half_widths(F, p), log_det(F)
    return Design(records["designed"], dt, widths, dets, peaks, evaluations + len(records))


def write_design(path, d: Design):
    """The lab's file: columns time (s), V (V), one row per sample."""
    from ipmc_fmu.controller.reporting.results import write_csv

    return write_csv(path, {"time": np.arange(len(d.V)) * d.dt, "V": d.V})
