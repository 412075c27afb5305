"""Parameter identification from lab records (thesis section 3.3): `ipmc identify`.

Input: CSV files with columns time (s), V (V), i (A) and optionally y_tip (m), one experiment
each, sampled uniformly.  Fitted jointly:

* electrical: R_p, r_0, r_1, beta_r, C_0, c_1, beta_c from the current.  Formulation: output
  error — the model (models.plant, simulated for the recorded voltage by models.trajectory) is
  fitted to the measured current by bounded nonlinear least squares in log-parameters.  The
  thesis's route, (3.14)-(3.18), fits Theta di/dt + Psi i = Phi V and needs di/dt of a noisy
  current; differentiating 1 % noise at 1 kHz makes that equation-error fit biased and poorly
  conditioned, and it holds for a single step from rest only.  The output-error fit uses any
  voltage history and weights the data as measured.
* mechanical: k_y, the mode frequency and its damping from the deflection.  The frequency is
  written as E (rho kept at its default, since only E/rho is observable from a tip record).

Stages: the electrical parameters on the current; a grid over the mode's frequency and damping
(the deflection is multimodal in the frequency) with k_y in closed form; then all parameters on
current and deflection jointly, each channel of each record weighted by its noise, estimated
once from the data and once more from the residuals.  Jacobians are the exact forward
sensitivities of the model's own recurrences (`models.trajectory.simulate_record_jacobian`).
Limits count model evaluations (`MAX_EVALUATIONS` per stage), never seconds: the same files
give the same estimates on any machine, however busy.

Reported: estimates with 95 % intervals (linearised, from the Jacobian at the optimum), the
residual RMS, the correlation of the estimates, whether every stage converged, and warnings for
parameters the data do not determine.  Log-parameters keep every estimate positive; the bounds
are the physical ranges.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ipmc_fmu.controller.identification.channel_delay import delayed
from ipmc_fmu.models.mechanical import BETA1_L, mode_frequency
from ipmc_fmu.models.parameters import IPMCParams
from ipmc_fmu.models.params_file import params_document
from ipmc_fmu.models.trajectory import JACOBIAN_COORDINATES, beam_response, simulate_record, simulate_record_jacobian

ELECTRICAL = ("R_p", "r_0", "r_1", "beta_r", "C_0", "c_1", "beta_c")
LOG_BOUNDS = {"R_p": (1e-2, 1e7), "r_0": (1e-2, 1e7), "r_1": (1e-6, 1e3), "beta_r": (1e-4, 1e3),
              "C_0": (1e-9, 1e3), "c_1": (1e-6, 1e3), "beta_c": (1e-4, 1e3)}
MIN_SAMPLES = 50
Z95 = 1.959963984540054


def step_sequence(seed: int, duration: float, dt: float, amplitude: float = 1.0, hold=(0.05, 0.5)) -> np.ndarray:
    """An identification input: voltage steps held 0.05-0.5 s within +-amplitude (seeded).

    Rich enough for every parameter: several levels and both polarities for the electrical
    laws, frequent steps that ring the bending mode for its frequency and damping.
    """
    rng = np.random.default_rng(seed)
    n = int(round(duration / dt))
    V = np.zeros(n)
    k = 0
    while k < n:
        d = max(1, int(rng.uniform(*hold) / dt))
        V[k:k + d] = rng.uniform(-amplitude, amplitude)
        k += d
    return V


@dataclass
class Record:
    """One experiment: uniformly sampled voltage, current and (optionally) tip deflection."""

    path: Path
    t: np.ndarray
    V: np.ndarray  # held over [t_k, t_k + dt]
    i: np.ndarray  # measured at t_k + dt (end of the interval)
    y: Optional[np.ndarray]
    dt: float
    notes: List[str] = field(default_factory=list)  # how the file was read (separator, units, columns)
    observed: Optional[np.ndarray] = None  # False where a sample was dropped (i and y interpolated there, unused)
    prehold: int = 0  # samples of V[0] held from rest before the record (its initial state; --initial-state fit)

    def mask(self) -> np.ndarray:
        """1 where i and y were measured, 0 where the sample was dropped."""
        return np.ones(len(self.i)) if self.observed is None else self.observed.astype(float)

    def voltage(self) -> np.ndarray:
        """The voltage the model is driven with from rest: V[0] held for `prehold` samples, then the record's."""
        return np.r_[np.full(self.prehold, self.V[0]), self.V] if self.prehold else self.V

    def response(self, p: IPMCParams, omega: Optional[float] = None, delay: float = 0.0) -> Dict[str, np.ndarray]:
        """The model's i, y_qs and y_tip over the record (after its pre-hold) for p (omega: the mode's, if not
        p's; delay: of the deflection channel, read through the pre-hold)."""
        out = simulate_record(self.voltage(), self.dt, p.replace(beam=False))
        if p.beam:
            out["y_tip"] = beam_response(out["y_qs"], self.dt, p, omega=omega)
            if delay:
                out["y_tip"] = delayed(out["y_tip"], delay, self.dt)[0]
        return {k: v[self.prehold:] for k, v in out.items()}


JITTER = 0.05  # of the sample step: the largest deviation of a sample's time from the uniform grid taken as it


def _sample_grid(path: Path, t: np.ndarray, dts: np.ndarray) -> Tuple[float, float, np.ndarray]:
    """(step, start, steps between rows) of the uniform grid nearest the sample times; ValueError off it."""
    dt = float(np.median(dts))
    steps = np.maximum(np.rint(dts / dt), 1.0)  # a step of m sample steps: m - 1 samples dropped there
    grid = np.r_[0.0, np.cumsum(steps)]
    dt, t0 = (float(v) for v in np.polyfit(grid, t, 1))  # the uniform grid nearest the sample times
    # a clock whose samples lie within JITTER of a uniform grid is taken as uniform: the response moves by less
    # than that fraction of one step's change (a step ends a little early or late, the next one starts so)
    off = np.nonzero(np.abs(t - t0 - grid * dt) > JITTER * dt)[0]
    if off.size:
        raise ValueError(f"data file {path}, data row {int(off[0]) + 1}: sampling is not uniform (t = "
                         f"{float(t[off[0]])!r} s is {float(t[off[0]] - t0 - grid[off[0]] * dt)!r} s off the grid "
                         f"of the record's mean step {dt!r} s, more than {JITTER:.0%} of it); ipmc identify takes a "
                         f"fixed rate, a clock jittered within {JITTER:.0%} of its step, and dropped samples: "
                         f"resample the record onto a uniform time grid first")
    return dt, t0, steps


def _dropped_samples_back(path: Path, data: Dict[str, np.ndarray], steps: np.ndarray, t0: float, dt: float,
                          notes: List[str]):
    """(times, columns, notes, observed) on the full grid: V held over a gap, i and y not observed inside it."""
    observed = None
    if np.any(steps > 1):  # the full grid: V held over a gap, i and y not observed inside it
        where = np.r_[0, np.cumsum(steps)].astype(int)
        full = np.arange(where[-1] + 1)
        observed = np.zeros(len(full), dtype=bool)
        observed[where] = True
        data = {k: np.interp(full, where, v) for k, v in data.items() if k != "V"} | {
            "V": np.repeat(data["V"][:-1], steps.astype(int)).tolist() + [float(data["V"][-1])]}
        data["V"] = np.asarray(data["V"])
        notes = notes + [f"{path.name}: {int(np.sum(steps - 1))} dropped sample(s) (steps of {int(steps.max())} "
                         f"sample steps at most): the voltage held over each gap, the samples inside it not used"]
        observed = observed[1:]
    t = t0 + np.arange(int(np.sum(steps)) + 1) * dt  # the grid's times
    return t, data, notes, observed


def load_record(path: Path, columns: Optional[Dict[str, str]] = None, units: Optional[Dict[str, str]] = None,
                decimate: int = 1, initial_state: str = "rest") -> Record:
    """Read and check one lab record (controller.identification.lab_records: separator, decimal comma, units in
    the header or given, another column's name; decimated by `decimate` if asked; initial_state "rest" refuses a
    record whose deflection does not start at rest); errors name the file once, the data row and what is wrong."""
    from ipmc_fmu.controller.identification.lab_records import check_units, read_lab_record

    path = Path(path)
    if not path.is_file() and not path.is_dir():
        raise FileNotFoundError(f"data file {path} does not exist")
    try:
        lab = read_lab_record(path, columns, units)
    except ValueError as err:
        text = str(err)
        raise ValueError(text if text.startswith(str(path)) else f"data file {path}: {text}") from None
    data = lab.columns
    cols = ["time", "V", "i"] + (["y_tip"] if "y_tip" in data else [])
    for c in cols:
        bad = np.nonzero(~np.isfinite(data[c]))[0]
        if bad.size:
            row, cell = lab.text.get(c, (int(bad[0]) + 1, None))
            what = f"{cell!r} is not a number" if cell is not None and row == int(bad[0]) + 1 else \
                "is not a finite number"
            raise ValueError(f"data file {path}, data row {int(bad[0]) + 1}: column {c} {what}")
    t = data["time"]
    if t.size < MIN_SAMPLES:
        raise ValueError(f"data file {path}: {t.size} rows; at least {MIN_SAMPLES} samples are needed to identify "
                         f"anything")
    dts = np.diff(t)
    if np.any(dts <= 0):
        row = int(np.argmax(dts <= 0)) + 2
        raise ValueError(f"data file {path}, data row {row}: time {float(t[row - 1])!r} s does not increase")
    check_units(path, t, data["V"], data["i"], data.get("y_tip"), frozenset(lab.stated))
    dt, t0, steps = _sample_grid(path, t, dts)
    if np.all(data["V"] == 0):
        raise ValueError(f"data file {path}: the voltage is zero throughout; nothing moves, nothing to identify")
    if "y_tip" in data and initial_state == "rest":
        _check_rest(path, t, data["y_tip"])
    # the sample at t_k is the response at the end of the interval over which V[k-1] was held
    t, data, notes, observed = _dropped_samples_back(path, data, steps, t0, dt, lab.notes)
    if decimate > 1:
        t, data, observed, notes = _decimated(path, t, data, observed, decimate, notes)
        dt *= decimate
    elif dt < 1.0 / HIGH_RATE:
        notes = notes + [f"{path.name}: sampled at {1 / dt:.4g} Hz, fitted at that rate; --decimate "
                         f"{max(2, int(round(1e-3 / dt)))} fits it at about 1 kHz, that many times faster"]
    y = data["y_tip"][1:] if "y_tip" in data else None
    return Record(path, t[1:], data["V"][:-1], data["i"][1:], y, dt, notes, observed)


HIGH_RATE = 4000.0  # Hz: above this a record is fitted as it is but the note says how to decimate it


def _check_rest(path: Path, t: np.ndarray, y: np.ndarray) -> None:
    """ValueError if the deflection does not start at rest (a strip at rest cannot jump, whatever the voltage)."""
    rest = 5.0 * noise_level(y) + 0.01 * float(np.max(np.abs(y)))
    if abs(float(y[0])) > rest:
        raise ValueError(f"data file {path}: the record does not start from rest: y_tip = {float(y[0]):.3g} m at "
                         f"t = {float(t[0]):.4g} s (a strip at rest is within {rest:.2g} m of 0 there); record from "
                         f"before the first voltage, cut the record where the strip rests, or fit its initial state "
                         f"(--initial-state fit)")


def _decimated(path: Path, t: np.ndarray, data: Dict[str, np.ndarray], observed: Optional[np.ndarray], n: int,
               notes: List[str]):
    """Every n-th row kept: i and y sampled there, V the mean over each new step (held as the model holds it)."""
    rows = (len(t) - 1) // n  # whole new steps
    if rows < MIN_SAMPLES:
        raise ValueError(f"data file {path}: --decimate {n} leaves {rows} samples; at least {MIN_SAMPLES} are needed")
    blocks = data["V"][:rows * n].reshape(rows, n)
    change = np.ptp(blocks, axis=1)
    out = {k: v[:rows * n + 1:n] for k, v in data.items() if k != "V"}
    out["V"] = np.r_[blocks.mean(axis=1), data["V"][rows * n]]
    if observed is not None:
        observed = observed[n - 1:rows * n:n]
    dt = float(t[n] - t[0])
    notes = notes + [f"{path.name}: decimated by {n} as asked: {1 / dt:.4g} Hz, i and y_tip every {n}th sample, V "
                     f"the mean over each new step of {dt:.4g} s (exact where V is constant over it; it changes "
                     f"within {int(np.count_nonzero(change))} of {rows} steps, by up to {float(change.max()):.3g} V)"]
    return t[:rows * n + 1:n], out, observed, notes


@dataclass
class Estimate:
    """A fitted parameter with its 95 % interval."""

    value: float
    ci95: List[float]


@dataclass
class FitResult:
    """Everything `ipmc identify` reports."""

    params: IPMCParams
    estimates: Dict[str, Estimate]
    correlation: Dict[str, Dict[str, float]]
    residual_rms: Dict[str, float]
    warnings: List[str] = field(default_factory=list)
    derived: Dict[str, float] = field(default_factory=dict)
    converged: bool = True
    evaluations: int = 0
    seconds: float = 0.0  # reported on the console only: params.json holds nothing that depends on the clock
    model_check: list = field(default_factory=list)  # model_check.Whiteness per record and channel
    offsets: Dict[str, Dict[str, Estimate]] = field(default_factory=dict)  # record -> i_A / y_tip_m, if fitted
    delay: Optional[Estimate] = None  # s, the deflection channel's delay behind the current, if fitted
    effective_samples: float = float("nan")  # independent samples the intervals' covariance found in the data
    initial_state: Dict[str, Tuple[float, Estimate]] = field(default_factory=dict)  # record -> (V held, s held)

    def to_json(self, sources: Sequence[Path]) -> dict:
        """params.json layout (FMU parameter names)."""
        return params_document({k: e.value for k, e in self.estimates.items()},
                               {k: e.ci95 for k, e in self.estimates.items()}, derived=self.derived,
                               residual_rms=self.residual_rms, correlation=self.correlation, warnings=self.warnings,
                               converged=self.converged, model_evaluations=self.evaluations,
                               sources=[str(s) for s in sources], effective_samples=self.effective_samples,
                               model_check=[w.as_json() for w in self.model_check],
                               **({"offsets": {name: {k: {"value": e.value, "ci95": e.ci95} for k, e in chans.items()}
                                               for name, chans in self.offsets.items()}} if self.offsets else {}),
                               **({"channel_delay_s": {"value": self.delay.value, "ci95": self.delay.ci95}}
                                  if self.delay else {}),
                               **({"initial_state": {name: {"held_V": v, "held_s": {"value": e.value, "ci95": e.ci95}}
                                                     for name, (v, e) in self.initial_state.items()}}
                                  if self.initial_state else {}))


def _statistics(names: Sequence[str], theta: np.ndarray, jac: np.ndarray, resid: np.ndarray, transforms,
                relative_to=None, segments: Optional[Sequence[int]] = None):
    """Estimates with linearised 95 % intervals, the correlation matrix, identifiability warnings and the
    effective number of independent samples.

    The covariance is the sandwich A^-1 Omega A^-1 (A = J'J) with Omega from batch means of the scores J_t r_t
    over blocks longer than the residuals' correlation (docs/model.md I4): honest under noise that is not
    white or not of constant variance; the interval's quantile is Student's t with the blocks' degrees of freedom.
    transforms[j] maps the fitted coordinate to the parameter; relative_to[j] (optional) is the scale
    against which a coordinate's standard deviation is judged (default 1: log coordinates); segments are the
    lengths of the residual's records and channels (default: one).
    """
    from ipmc_fmu.controller.identification.covariance import sandwich

    n, k = jac.shape
    robust, quantile, cov = sandwich(jac, resid, list(segments or [n]))
    sd = np.sqrt(np.clip(np.diag(cov), 0, np.inf))
    # each interval is the wider of the white-noise one and the sandwich's: never narrower than before
    half = np.maximum(Z95 * sd, quantile * np.sqrt(np.clip(np.diag(robust), 0, np.inf)))
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.diag(cov) / np.diag(robust)
    effective = float(n * np.nanmedian(ratio)) if np.all(np.isfinite(robust)) else float("nan")
    est = {}
    for j, nm in enumerate(names):
        f = transforms[j]
        with np.errstate(over="ignore"):  # an unbounded interval is reported as such
            est[nm] = Estimate(float(f(theta[j])), sorted([float(f(theta[j] - half[j])),
                                                           float(f(theta[j] + half[j]))]))
    with np.errstate(invalid="ignore", divide="ignore"):
        c = cov / np.outer(sd, sd)
    corr = {a: {b: (float(c[i, j]) if np.isfinite(c[i, j]) else None) for j, b in enumerate(names)}
            for i, a in enumerate(names)}
    scale = relative_to or [1.0] * k
    warn = [f"{nm} is not identifiable from these data (95 % interval {est[nm].ci95[0]:.3g} .. "
            f"{est[nm].ci95[1]:.3g}); a longer record or more voltage levels would pin it down"
            for nm, hj, sc in zip(names, half, scale, strict=True) if not hj < 0.2 * sc]
    return est, corr, warn, effective


MAX_EVALUATIONS = 300  # model evaluations per stage of the fit: a count, never a time
K_Y = JACOBIAN_COORDINATES.index("k_y")
ELECTRICAL_COLUMNS = list(range(len(ELECTRICAL)))
ALL_COLUMNS = list(range(len(JACOBIAN_COORDINATES)))
DELAY = len(JACOBIAN_COORDINATES)  # the coordinate after the model's: the deflection channel's delay (s)
MAX_DELAY = 0.05  # s: a sensor lag of more than this is not a lag
PREHOLD = DELAY + 1  # the first record's pre-hold coordinate, log(1 + samples / PREHOLD_SCALE) (initial_state.py)
PREHOLD_SCALE = 10.0
# bounds of the fitted coordinates: logarithms of the physical ranges, k_y itself, the delay
COORDINATE_BOUNDS = ([math.log(LOG_BOUNDS[n][0]) for n in ELECTRICAL] + [-1e4, math.log(2 * math.pi * 0.01),
                                                                          math.log(1e-4), -MAX_DELAY],
                     [math.log(LOG_BOUNDS[n][1]) for n in ELECTRICAL] + [1e4, math.log(2 * math.pi * 1e5),
                                                                         math.log(10.0), MAX_DELAY])


def noise_level(x: np.ndarray) -> float:
    """The standard deviation of white noise on a smooth signal, from its sample-to-sample differences."""
    scale = float(np.max(np.abs(x))) if x.size else 0.0
    # median |x_{k+1} - x_k| of N(0, 2 s^2) is 0.954 s; steps of the signal are too rare to move the median
    return max(float(np.median(np.abs(np.diff(x)))) / 0.954, 1e-9 * scale, 1e-300)


@dataclass
class _Solution:
    """The end point of a fit: coordinates, weighted residuals, their Jacobian, and whether it converged."""

    x: np.ndarray
    fun: np.ndarray
    jac: np.ndarray
    converged: bool


class _Problem:
    """Weighted residuals of the records and their exact Jacobian, over a subset of the 10 coordinates."""

    def __init__(self, records: Sequence[Record], base: IPMCParams, theta: np.ndarray, free: Sequence[int],
                 sigma: Dict[str, List[float]], offsets: bool = False) -> None:
        self.records, self.base, self.free, self.sigma = records, base, list(free), sigma
        # a pre-hold coordinate per record after the model's and the delay (used when free: --initial-state fit)
        self.theta = np.r_[np.asarray(theta, dtype=float)[:PREHOLD],
                           [math.log1p(r.prehold / PREHOLD_SCALE) for r in records]]
        self.preholds = any(j >= PREHOLD for j in self.free)
        # with offsets, each record's channel carries a constant of its own, eliminated in closed form (variable
        # projection): the residual and the Jacobian rows are centred, the optimal offset is their mean
        self.offsets = offsets
        self.channels = [c for c in ("i", "y") if c in sigma]
        self.evaluations = 0

    def continued(self, theta: np.ndarray, sigma: Dict[str, List[float]]) -> "_Problem":
        """The same problem from theta (its pre-holds included) with these weights, its evaluations counted on."""
        again = _Problem(self.records, self.base, theta, self.free, sigma, self.offsets)
        again.theta, again.evaluations = np.array(theta, dtype=float), self.evaluations
        return again

    def params(self, theta: np.ndarray) -> Tuple[IPMCParams, float]:
        """(parameters, mode frequency omega) of a full coordinate vector."""
        vals = {n: float(np.exp(v)) for n, v in zip(ELECTRICAL, theta[:K_Y], strict=True)}
        return dataclasses.replace(self.base, **vals, k_y=float(theta[K_Y]), zeta=float(np.exp(theta[9])),
                                   beam="y" in self.sigma), float(np.exp(theta[8]))

    def full(self, x: np.ndarray) -> np.ndarray:
        """The full coordinate vector with the free ones set to x."""
        th = self.theta.copy()
        th[self.free] = x
        return th

    def residual(self, x: np.ndarray, with_jacobian: bool = False):
        """Weighted residuals at x (and their Jacobian in the free coordinates)."""
        th = self.full(np.asarray(x, dtype=float))
        p, om = self.params(th)
        res, jac = [], []
        for k, r in enumerate(self.records):
            out, Ji, Jy = self._response(k, r, th, p, om, with_jacobian)
            for c in self.channels:
                s = self.sigma[c][k]
                sim, meas = (out["i"], r.i) if c == "i" else (out["y_tip"], r.y)
                w = r.mask()  # a dropped sample: no residual
                e = (sim - meas) / s * w
                res.append((e - w * (e.sum() / w.sum())) if self.offsets else e)
                if with_jacobian:
                    J = (Ji if c == "i" else Jy)[self.free] / s * w
                    jac.append((J - np.outer(J.sum(axis=1) / w.sum(), w)) if self.offsets else J)
        self.evaluations += 1
        return (np.concatenate(res), np.hstack(jac)) if with_jacobian else np.concatenate(res)

    def _response(self, k: int, r: Record, th: np.ndarray, p: IPMCParams, om: float, with_jacobian: bool):
        """(i and y_tip of record k, their Jacobians in every coordinate or None); with free pre-holds, linear in
        the pre-hold between whole samples (the Jacobian in the parameters from the lower one)."""
        delay = float(th[DELAY])
        u = PREHOLD_SCALE * math.expm1(th[PREHOLD + k]) if self.preholds else float(r.prehold)
        m = int(math.floor(u + 1e-12))
        rec = r if m == r.prehold else dataclasses.replace(r, prehold=m)
        out, Ji, Jy = _simulated(rec, p, om, delay, "y" in self.channels, with_jacobian)
        if not self.preholds:
            return out, Ji, Jy
        nxt = _simulated(dataclasses.replace(r, prehold=m + 1), p, om, delay, "y" in self.channels, False)[0]
        diff = {c: nxt[c] - out[c] for c in out}
        out = {c: out[c] + (u - m) * diff[c] for c in out}
        if with_jacobian:  # rows for the pre-hold coordinates: record k's alone moves its residuals
            du = PREHOLD_SCALE * math.exp(th[PREHOLD + k])
            rows = np.zeros((len(self.records), len(r.i)))
            rows[k] = diff["i"] * du
            Ji = np.vstack([Ji, rows])
            if Jy is not None:
                rows = np.zeros_like(rows)
                rows[k] = diff["y_tip"] * du
                Jy = np.vstack([Jy, rows])
        return out, Ji, Jy

    def solve(self, max_evaluations: int) -> "_Solution":
        """Levenberg-Marquardt within the bounds from the current coordinates (limits count evaluations)."""
        lo, hi = (b[self.free] for b in self.bounds())
        x = np.clip(self.theta[self.free], lo + 1e-9, hi - 1e-9)
        r, J = self.residual(x, True)
        cost, lam, converged = float(r @ r), None, False
        held = np.array([j >= PREHOLD for j in self.free])
        while self.evaluations < max_evaluations:
            A, g = J @ J.T, J @ r  # J: a row per free coordinate
            D = np.full(len(x), max(float(np.max(np.diag(A)[~held])), 1e-300))  # the log coordinates' one scale
            D[held] = np.maximum(np.diag(A)[held], 1e-300)  # a pre-hold's own: its curvature is not theirs
            lam = 1e-3 if lam is None else lam
            # a pre-hold at its bound that the gradient pushes beyond it is held there: the others' step without it
            move = ~(held & (((x <= lo + 1e-9) & (g > 0)) | ((x >= hi - 1e-9) & (g < 0))))
            step = np.zeros_like(x)
            try:
                step[move] = np.linalg.solve((A + lam * np.diag(D))[np.ix_(move, move)], -g[move])
            except np.linalg.LinAlgError:
                step = np.full_like(x, np.nan)
            xn = np.clip(x + step, lo, hi)
            d = xn - x
            rn = self.residual(xn) if np.all(np.isfinite(d)) else np.full_like(r, np.inf)
            cn = float(rn @ rn) if np.all(np.isfinite(rn)) else math.inf
            if cn < cost:
                small = cost - cn <= 1e-12 * cost or np.max(np.abs(d)) <= 1e-10 * (1.0 + np.max(np.abs(x)))
                x, cost = xn, cn
                r, J = self.residual(x, True)
                lam = max(lam / 3.0, 1e-12)
                if small:
                    converged = True
                    break
            else:
                lam *= 4.0
                if lam > 1e12:  # no step of any length lowers the cost: a minimum (within the bounds)
                    converged = True
                    break
        self.theta = self.full(x)
        return _Solution(x, r, J, converged)

    def bounds(self) -> Tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of every coordinate (a pre-hold from none to MAX_PREHOLD_S)."""
        from ipmc_fmu.controller.identification.initial_state import MAX_PREHOLD_S

        top = [math.log1p(MAX_PREHOLD_S / r.dt / PREHOLD_SCALE) for r in self.records]
        return (np.r_[COORDINATE_BOUNDS[0], np.zeros(len(top))], np.r_[COORDINATE_BOUNDS[1], top])

    def channel_rms(self, residual: np.ndarray) -> Dict[str, List[float]]:
        """Per channel and record, the RMS of the unweighted residuals."""
        out = {c: [] for c in self.channels}
        pos = 0
        for k, r in enumerate(self.records):
            for c in self.channels:
                out[c].append(float(np.sqrt(np.sum(residual[pos:pos + len(r.i)] ** 2) / r.mask().sum()))
                              * self.sigma[c][k])
                pos += len(r.i)
        return out

    def pooled_rms(self, residual: np.ndarray) -> Dict[str, float]:
        """Per channel, the RMS of the unweighted residuals over all samples of all records."""
        n = sum(len(r.i) for r in self.records)
        return {c: float(np.sqrt(sum(len(r.i) * v**2 for r, v in zip(self.records, per, strict=True)) / n))
                for c, per in self.channel_rms(residual).items()}


def _simulated(r: Record, p: IPMCParams, om: float, delay: float, with_y: bool, with_jacobian: bool):
    """(i and y_tip over the record after its pre-hold, d/d(model coordinates, delay) of each or None)."""
    m = r.prehold  # the model runs from rest through the pre-hold; its residuals start with the record
    if not with_jacobian:
        out = r.response(p.replace(beam=with_y), om, delay)
        return {c: out[c] for c in (("i", "y_tip") if with_y else ("i",))}, None, None
    out, Ji, Jy = simulate_record_jacobian(r.voltage(), r.dt, p, om)
    Ji = np.vstack([Ji, np.zeros((1, Ji.shape[1]))])[:, m:]  # the current has no delay
    sim = {"i": out["i"][m:]}
    if with_y:
        (y, dy), (Jy, _) = delayed(out["y_tip"], delay, r.dt), delayed(Jy, delay, r.dt)
        sim["y_tip"], Jy = y[m:], np.vstack([Jy, dy])[:, m:]
    return sim, Ji, Jy if with_y else None


def _coordinates(p: IPMCParams) -> np.ndarray:
    omega = float(mode_frequency(p.E, p.rho, p.L, p.h))
    return np.r_[np.log([getattr(p, n) for n in ELECTRICAL]), p.k_y, math.log(omega), math.log(max(p.zeta, 1e-4)),
                 0.0]  # no delay


WARM_SAMPLES = 200_000  # records longer than this in all are first fitted on their first samples (a warm start)


@dataclass(frozen=True)
class FitOptions:
    """What a fit estimates besides the electrical parameters."""

    mechanics: bool = True  # k_y, the bending mode's frequency (E) and damping, from the deflection
    offsets: bool = False  # a constant offset of each record's current and deflection readings
    delay: bool = False  # a delay of the deflection channel behind the current (a sensor's lag)
    initial_state: bool = False  # each record's initial state (its first voltage held from rest for a time)


def fit(records: Sequence[Record], guess: Optional[IPMCParams] = None, fit_mechanics: bool = True,
        max_evaluations: int = MAX_EVALUATIONS, log=None, fit_offsets: bool = False,
        fit_delay: bool = False, initial_state: str = "rest") -> FitResult:
    """Fit the electrical (and, with y_tip, the mechanical) parameters to the records jointly (and, with
    fit_offsets, each record's reading offsets; with fit_delay, the deflection channel's delay; with
    initial_state "fit", each record's initial state, initial_state.py)."""
    if initial_state not in ("rest", "fit"):
        raise ValueError(f"initial_state = {initial_state!r}; give 'rest' or 'fit'")
    options = FitOptions(fit_mechanics, fit_offsets, fit_delay, initial_state == "fit")
    base = (guess or IPMCParams()).replace(R_series=0.0)
    prior = 0
    if options.initial_state and not any(r.prehold for r in records):  # a start for each record's pre-hold
        from ipmc_fmu.controller.identification.initial_state import choose_preholds

        records, prior = choose_preholds(records, base)
    t0 = time.perf_counter()
    total = sum(len(r.i) for r in records)
    keep = WARM_SAMPLES // len(records)
    if total > WARM_SAMPLES and keep >= MIN_SAMPLES:  # the same fit on the records' beginnings: a start
        warm = fit([dataclasses.replace(r, t=r.t[:keep], V=r.V[:keep], i=r.i[:keep],
                                        y=None if r.y is None else r.y[:keep],
                                        observed=None if r.observed is None else r.observed[:keep])
                    for r in records], guess, fit_mechanics, max_evaluations, log, fit_offsets, fit_delay,
                   initial_state)
        if warm.converged and not warn_broken(warm.warnings):
            return _checked(records, _fit(_held_as(records, warm), warm.params.replace(R_series=0.0), options,
                                          max_evaluations, log, t0, base, prior + warm.evaluations,
                                          warm_start=True), options)
    return _checked(records, _fit(records, base, options, max_evaluations, log, t0, base, prior, warm_start=False),
                    options)


def _held_as(records: Sequence[Record], result: FitResult) -> List[Record]:
    """The records with the pre-holds a fit found (unchanged where it found none)."""
    held = {name: e.value for name, (_, e) in result.initial_state.items()}
    return [dataclasses.replace(r, prehold=int(round(held[r.path.name] / r.dt))) if r.path.name in held else r
            for r in records]


def _responses(records: Sequence[Record], result: FitResult) -> List[Dict[str, np.ndarray]]:
    """The fitted model's response over each record (the records with their fitted pre-holds), its deflection
    read with the fitted delay."""
    p = result.params.replace(R_series=0.0)
    delay = result.delay.value if result.delay is not None else 0.0
    return [r.response(p.replace(beam=p.beam and r.y is not None), delay=delay) for r in records]


def _checked(records: Sequence[Record], result: FitResult, options: FitOptions) -> FitResult:
    """The result with the fitted offsets, the model check of its residuals (model_check.py) and its warnings."""
    from ipmc_fmu.controller.identification.model_check import model_check

    records = _held_as(records, result)
    sims = _responses(records, result)
    with_y = "y_tip_m" in result.residual_rms
    if options.offsets:  # the mean misfit of each channel, with its white-noise 95 % interval
        for r, sim in zip(records, sims, strict=True):
            chans = {}
            for key, meas, name in (("i_A", r.i, "i"), ("y_tip_m", r.y if with_y else None, "y_tip")):
                if meas is None:
                    continue
                e = (meas - sim[name])[r.mask() > 0]
                c, half = float(np.mean(e)), Z95 * float(np.std(e)) / math.sqrt(len(e))
                chans[key] = Estimate(c, [c - half, c + half])
                sim[name] = sim[name] + c
            result.offsets[r.path.name] = chans
    result.model_check, warnings = model_check(
        [r if with_y else dataclasses.replace(r, y=None) for r in records], sims)
    result.warnings += warnings
    return result


def _fit(records, start: IPMCParams, options: FitOptions, max_evaluations, log, t0, base, evaluations,
         warm_start: bool) -> FitResult:
    """The stages of `fit` from start (a warm start goes straight to the joint fit)."""
    sigma = {"i": [noise_level(r.i) for r in records]}
    holds = list(range(PREHOLD, PREHOLD + len(records))) if options.initial_state else []
    # stage 1: the electrical parameters (and pre-holds) on the current
    elec = _Problem(records, start, _coordinates(start), ELECTRICAL_COLUMNS + holds, sigma, options.offsets)
    with_y = options.mechanics and all(r.y is not None for r in records)
    sol = elec.solve(max_evaluations if not (warm_start and with_y) else 1)
    converged = sol.converged or (warm_start and with_y)
    evaluations += elec.evaluations
    records = _with_preholds(records, elec.theta) if holds else records
    if log:
        log(f"identify: electrical parameters after {evaluations} model evaluations")
    warn = _trajectory_warnings(records, sigma["i"], sol.fun, options.initial_state)
    skipped = _mechanics_skipped(records, options.mechanics, warn_broken(warn))
    with_y = with_y and not skipped
    warn += [skipped] if skipped else []
    if not with_y:
        names = list(ELECTRICAL) + [_prehold_name(r) for r in records][:len(holds)]
        est, corr, stat_warn, effective = _statistics(names, sol.x, sol.jac.T, sol.fun,
                                                      [np.exp] * 7 + [_prehold_seconds(r) for r in records][
                                                          :len(holds)], segments=[len(r.i) for r in records])
        rms = {"i_A": elec.pooled_rms(sol.fun)["i"]}
        fitted = elec.params(elec.theta)[0].replace(beam=base.beam)
        result = _result(fitted, est, corr, rms, warn + stat_warn, {}, converged, evaluations, t0, max_evaluations)
        result.effective_samples = effective
        return _initial_states(result, records)
    # stage 2: the bending mode's frequency and damping on a grid, k_y in closed form (or the warm start's)
    theta, sigma_y = ((_coordinates(start), _mode_rms(records, start, options.offsets)) if warm_start
                      else _mode_grid(records, elec))
    theta[:K_Y] = elec.theta[:K_Y]
    # stage 3: everything on both channels, each weighted by the residual RMS of its stage
    free = ALL_COLUMNS + ([DELAY] if options.delay else []) + holds
    joint = _Problem(records, base, theta, free, {"i": elec.channel_rms(sol.fun)["i"], "y": sigma_y},
                     options.offsets)
    sol = joint.solve(max_evaluations)
    joint, sol = _reweighted(joint, sol, max_evaluations)
    joint, sol = _off_the_bounds(joint, sol, start, max_evaluations)
    converged, evaluations = converged and sol.converged, evaluations + joint.evaluations
    if log:
        log(f"identify: all parameters after {evaluations} model evaluations")
    result = _joint_result(joint, sol, options, warn, converged, evaluations, t0, max_evaluations)
    return _initial_states(result, _with_preholds(records, joint.theta) if holds else records)


REWEIGHT_TOLERANCE = 0.01  # of a channel's weight: the joint fit is weighted by the noise it leaves, to 1 %
REWEIGHT_PASSES = 3


def _reweighted(joint: "_Problem", sol: _Solution, max_evaluations: int) -> Tuple["_Problem", _Solution]:
    """The joint fit again, each channel of each record weighted by the residual RMS the last pass left, until
    the weights move by less than REWEIGHT_TOLERANCE (the evaluations count against the stage's limit).

    The stages' weights can be far from the noise the joint fit leaves (the mode grid's deflection residual
    holds the coarse grid's error; under 20 ms-correlated noise they were up to 45 % off), and the intervals,
    which take each channel's noise as the fit leaves it, then describe another estimator than the one fitted."""
    for _ in range(REWEIGHT_PASSES):
        sigma = joint.channel_rms(sol.fun)
        moved = max(abs(a / b - 1.0) for c in sigma for a, b in zip(sigma[c], joint.sigma[c], strict=True))
        if not moved > REWEIGHT_TOLERANCE or joint.evaluations >= max_evaluations:
            break
        joint = joint.continued(joint.theta, sigma)
        sol = joint.solve(max_evaluations)
    return joint, sol


def _off_the_bounds(joint: "_Problem", sol: _Solution, start: IPMCParams,
                    max_evaluations: int) -> Tuple["_Problem", _Solution]:
    """A joint fit that left an electrical parameter at its bound, tried again from the start's electrical
    parameters (and the fitted rest); the one of lower cost at the first one's weights is kept.

    At a bound of its log coordinate a parameter's effect, and so its gradient, has all but vanished (c_1 at 1e-6
    leaves the capacitance's growth out, whatever beta_c): the fit cannot come back from there, even when the
    strip's optimum is elsewhere (under 20 ms-correlated noise the electrical stage, on the current alone, went
    there once in 200 strips, and the joint fit stayed with a cost 7 % above the strip's optimum)."""
    lo, hi = joint.bounds()
    cols = np.array(ELECTRICAL_COLUMNS)
    if not np.any((joint.theta[cols] <= lo[cols] + 1e-6) | (joint.theta[cols] >= hi[cols] - 1e-6)):
        return joint, sol
    theta = joint.theta.copy()
    theta[cols] = _coordinates(start)[cols]
    again = joint.continued(theta, joint.sigma)
    other = again.solve(max_evaluations)
    other_joint, other = _reweighted(again, other, max_evaluations)
    better = float(np.sum(joint.residual(other.x) ** 2)) < float(sol.fun @ sol.fun)
    kept, kept_sol = (other_joint, other) if better else (joint, sol)
    kept.evaluations = other_joint.evaluations + 1  # the try counts, and the comparison
    return kept, kept_sol


def _joint_result(joint: "_Problem", sol: _Solution, options: FitOptions, warn, converged, evaluations, t0,
                  max_evaluations) -> FitResult:
    """The joint fit's estimates and intervals, with each channel's noise as the fit leaves it."""
    records, base = joint.records, joint.base
    sigma, pooled = joint.channel_rms(sol.fun), joint.pooled_rms(sol.fun)
    weights = np.concatenate([np.full(len(r.i), joint.sigma[c][k] / sigma[c][k])
                              for k, r in enumerate(records) for c in joint.channels])
    sol = _Solution(sol.x, sol.fun * weights, sol.jac * weights, sol.converged)
    holds = joint.preholds
    names = (list(ELECTRICAL) + ["k_y", "f_mode", "zeta"] + (["delay_s"] if options.delay else [])
             + ([_prehold_name(r) for r in records] if holds else []))
    transforms = ([np.exp] * 7 + [lambda v: v, lambda v: np.exp(v) / (2 * math.pi), np.exp]
                  + ([lambda v: v] if options.delay else [])
                  + ([_prehold_seconds(r) for r in records] if holds else []))
    scales = ([1.0] * 7 + [max(abs(sol.x[K_Y]), 1e-30), 1.0, 1.0]
              + ([max(abs(sol.x[DELAY]), min(r.dt for r in records))] if options.delay else [])
              + [1.0] * (len(records) if holds else 0))
    est, corr, stat_warn, effective = _statistics(names, sol.x, sol.jac.T, sol.fun, transforms,
                                                  relative_to=scales,
                                                  segments=[len(r.i) for r in records for _ in joint.channels])
    p, om = joint.params(joint.theta)
    E = _modulus(om, base)
    E_ci = sorted(_modulus(2 * math.pi * f, base) for f in est["f_mode"].ci95)
    derived = {"f_mode_Hz": est.pop("f_mode").value, "rho_assumed": base.rho}
    delay = est.pop("delay_s", None)
    est["E"] = Estimate(float(E), [float(v) for v in E_ci])
    rms = {"i_A": pooled["i"], "y_tip_m": pooled["y"]}
    result = _result(p.replace(E=float(E)), est, corr, rms, warn + stat_warn, derived, converged, evaluations, t0,
                     max_evaluations)
    result.delay, result.effective_samples = delay, effective
    return result


def _prehold_name(r: Record) -> str:
    return f"the initial state of {r.path.name}"


def _prehold_seconds(r: Record):
    """The pre-hold coordinate of r in seconds."""
    return lambda v: PREHOLD_SCALE * np.expm1(v) * r.dt


def _with_preholds(records, theta: np.ndarray) -> List[Record]:
    """The records with the pre-holds of theta, to the nearest sample."""
    return [dataclasses.replace(r, prehold=int(round(PREHOLD_SCALE * math.expm1(theta[PREHOLD + k]))))
            for k, r in enumerate(records)]


def _initial_states(result: FitResult, records) -> FitResult:
    """The pre-holds' estimates moved from the parameters' to result.initial_state (record -> (V held, s))."""
    names = {_prehold_name(r) for r in records}
    result.correlation = {a: {b: v for b, v in row.items() if b not in names}
                          for a, row in result.correlation.items() if a not in names}
    for r in records:
        e = result.estimates.pop(_prehold_name(r), None)
        if e is not None:  # a hold cannot last less than no time
            result.initial_state[r.path.name] = (float(r.V[0]), Estimate(e.value, [max(e.ci95[0], 0.0), e.ci95[1]]))
    return result


def _mechanics_skipped(records, fit_mechanics: bool, broken: bool) -> str:
    """Why the deflection of records that have one is not fitted ('' if it is, or if none has one)."""
    have = [r.path.name for r in records if r.y is not None]
    if not have or not fit_mechanics:
        return ""
    keep = "k_y, E and zeta keep their starting values"
    if broken:
        return f"the deflection was not fitted, since a record does not follow one trajectory (above): {keep}"
    lacking = [r.path.name for r in records if r.y is None]
    if lacking:
        return (f"the deflection was not fitted: {', '.join(lacking)} {'has' if len(lacking) == 1 else 'have'} no "
                f"y_tip column, and the mechanical stage fits every record's: {keep} (fit the records with a "
                f"deflection on their own for them)")
    return ""


def _result(p, est, corr, rms, warn, derived, converged, evaluations, t0, max_evaluations) -> FitResult:
    if not converged:
        warn = [f"the fit did not converge within {max_evaluations} model evaluations per stage; the estimates "
                f"are the best point reached"] + warn
    return FitResult(p, est, corr, rms, warn, derived, converged, evaluations, time.perf_counter() - t0)


def _modulus(omega: float, base: IPMCParams) -> float:
    """E of the first mode at omega, with base's rho, L, h (only E / rho is observable)."""
    return base.rho * 12.0 / base.h**2 * (omega * base.L**2 / BETA1_L**2) ** 2


GRID_OCTAVES = 3.0  # the mode's frequency is searched within 2^-3 .. 2^3 of the guess
DAMPING_GRID = (0.01, 0.03, 0.1, 0.3, 1.0)


def _mode_grid(records, elec: _Problem) -> Tuple[np.ndarray, List[float]]:
    """Coordinates with the best (k_y, omega, zeta) of a coarse-to-fine grid, k_y by linear least squares; the
    deflection's residual RMS per record there."""
    p, _ = elec.params(elec.theta)
    unit = [simulate_record(r.voltage(), r.dt, p.replace(k_y=1.0, beam=False))["y_qs"] for r in records]
    weight = [1.0 / noise_level(r.y) ** 2 for r in records]
    centre = (lambda x: x - x.mean()) if elec.offsets else (lambda x: x)  # an offset each: the means apart
    measured = [centre(r.y) for r in records]

    def cost(log_om: float, zeta: float) -> Tuple[float, float, float, float]:
        q = p.replace(zeta=zeta, beam=True)
        resp = [centre(beam_response(u, r.dt, q, omega=math.exp(log_om))[r.prehold:])
                for u, r in zip(unit, records, strict=True)]
        num = sum(float(f @ y) * w for f, y, w in zip(resp, measured, weight, strict=True))
        den = sum(float(f @ f) * w for f, w in zip(resp, weight, strict=True))
        k = num / den if den > 0 else 0.0
        cost = sum(float(np.sum((k * f - y) ** 2)) * w for f, y, w in zip(resp, measured, weight, strict=True))
        return cost, k, log_om, zeta

    theta = elec.theta.copy()
    middle, step = theta[8], math.log(2.0) / 8
    best = min(cost(middle + j * step, z) for j in range(-int(8 * GRID_OCTAVES), int(8 * GRID_OCTAVES) + 1)
               for z in DAMPING_GRID)
    fine = min(cost(best[2] + j * step / 8, best[3] * f) for j in range(-8, 9) for f in (0.6, 0.8, 1.0, 1.25, 1.6))
    lo, hi = COORDINATE_BOUNDS
    theta[K_Y], theta[8], theta[9] = fine[1], float(np.clip(fine[2], lo[8], hi[8])), math.log(fine[3])
    return theta, _mode_rms(records, p.replace(k_y=fine[1], zeta=fine[3], E=_modulus(math.exp(fine[2]), p)),
                            elec.offsets)


def _mode_rms(records, p: IPMCParams, offsets: bool = False) -> List[float]:
    """Per record, the RMS of the deflection's residual for the parameters p (an offset each: its mean apart)."""
    res = [r.response(p.replace(beam=True))["y_tip"] - r.y for r in records]
    rms = [float(np.std(e) if offsets else np.sqrt(np.mean(e**2))) for e in res]
    return [max(v, 1e-300) for v in rms]


BROKEN = "does not follow one trajectory"


def warn_broken(warnings: List[str]) -> bool:
    """True if a warning says the record is not one experiment."""
    return any(BROKEN in w for w in warnings)


def _trajectory_warnings(records, sigma, weighted_residual, initial_state: bool = False) -> List[str]:
    """Warnings when the best fit leaves a residual far above the records' noise, with where it starts."""
    out, pos = [], 0
    for r, s in zip(records, sigma, strict=True):
        res = weighted_residual[pos:pos + len(r.i)] * s
        pos += len(r.i)
        noise = s + 1e-3 * float(np.max(np.abs(r.i)))  # the white noise seen in the data, or 0.1 %
        rms = float(np.sqrt(np.mean(res**2)))
        if rms > 5 * noise:
            # at a constant voltage the model's current is continuous: a jump there is where the record breaks
            jumps = np.nonzero((np.abs(np.diff(r.i)) > 20 * noise) & (np.diff(r.V) == 0))[0]
            start = None
            if jumps.size:
                where = (f"the record breaks near t = {float(r.t[jumps[0] + 1]):.4g} s (the current jumps at a "
                         f"constant voltage there, and at {jumps.size - 1} more places)")
            else:
                window = max(1, len(res) // 200)
                smooth = np.convolve(np.abs(res), np.ones(window) / window, mode="same")
                start = int(np.argmax(smooth > 5 * noise))
                where = f"the misfit starts near t = {float(r.t[start]):.4g} s"
            at_start = initial_state and start is not None and float(r.t[start] - r.t[0]) <= 0.01
            out.append(f"{r.path.name} {BROKEN} of the model: residual RMS {rms:.3g} A against a noise of about "
                       f"{noise:.2g} A; {where}. {NOT_A_HOLD if at_start else JOINED}")
    return out


JOINED = ("A file that joins separate experiments (each from rest) is not one record: give each experiment its own "
          "file")
NOT_A_HOLD = ("Its start is not the state of a constant voltage held from rest, the initial states --initial-state "
              "fit covers: cut the record where the strip rests or at the end of a hold")


def plot_fit(records: Sequence[Record], result: FitResult, path: Path) -> Path:
    """Data against the fitted model, with residuals."""
    from ipmc_fmu.controller.reporting.plots import new_figure, save_figure

    has_y = all(r.y is not None for r in records)
    plt, fig, axes = new_figure(4 if has_y else 2)
    records = _held_as(records, result)
    for r, sim in zip(records, _responses(records, result), strict=True):
        axes[0].plot(r.t, r.i * 1e3, ".", ms=1, alpha=0.4, label=f"{r.path.name} data")
        axes[0].plot(r.t, sim["i"] * 1e3, label=f"{r.path.name} model")
        axes[1].plot(r.t, (r.i - sim["i"]) * 1e3, lw=0.5)
        if has_y:
            axes[2].plot(r.t, r.y * 1e3, ".", ms=1, alpha=0.4)
            axes[2].plot(r.t, sim["y_tip"] * 1e3)
            axes[3].plot(r.t, (r.y - sim["y_tip"]) * 1e6, lw=0.5)
    axes[0].set_ylabel("current [mA]")
    axes[0].legend(loc="best", fontsize=7)
    axes[0].set_title("identification: data and fitted model")
    axes[1].set_ylabel("residual [mA]")
    if has_y:
        axes[2].set_ylabel("tip [mm]")
        axes[3].set_ylabel("residual [um]")
    axes[-1].set_xlabel("time [s]")
    return save_figure(plt, fig, path)
