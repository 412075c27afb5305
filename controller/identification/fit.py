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
* mechanical: k_y, the mode frequency and its damping from the deflection, with the
  electrical parameters fixed.  The frequency is written as E (rho kept at its default, since
  only E/rho is observable from a tip record).

Reported: estimates with 95 % intervals (linearised, from the Jacobian at the optimum), the
residual RMS, the correlation of the estimates, and warnings for parameters the data do not
determine.  Log-parameters keep every estimate positive; the bounds are the physical ranges.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np
from scipy.optimize import least_squares

from models.mechanical import BETA1_L, mode_frequency
from models.parameters import IPMCParams
from models.params_file import params_document
from models.trajectory import beam_response, simulate_record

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


def load_record(path: Path) -> Record:
    """Read and check one CSV; errors name the file and the data row."""
    from controller.reporting.results import read_csv

    path = Path(path)
    if not path.is_file() and not path.is_dir():
        raise FileNotFoundError(f"data file {path} does not exist")
    try:
        data = read_csv(path)
    except ValueError as err:
        raise ValueError(f"data file {path}: {err}") from None
    names = tuple(data)
    missing = [c for c in ("time", "V", "i") if c not in names]
    if missing:
        raise ValueError(f"data file {path}: missing column(s) {', '.join(missing)} (found: {', '.join(names)}); "
                         f"required: time (s), V (V), i (A), optional y_tip (m)")
    cols = ["time", "V", "i"] + (["y_tip"] if "y_tip" in names else [])
    for c in cols:
        bad = np.nonzero(~np.isfinite(data[c]))[0]
        if bad.size:
            raise ValueError(f"data file {path}, data row {bad[0] + 1}: column {c} is not a finite number")
    t = data["time"]
    if t.size < MIN_SAMPLES:
        raise ValueError(f"data file {path}: {t.size} rows; at least {MIN_SAMPLES} samples are needed to identify "
                         f"anything")
    dts = np.diff(t)
    if np.any(dts <= 0):
        row = int(np.argmax(dts <= 0)) + 2
        raise ValueError(f"data file {path}, data row {row}: time {float(t[row - 1])!r} s does not increase")
    dt = float(np.median(dts))
    off = np.nonzero(np.abs(dts - dt) > 0.01 * dt)[0]
    if off.size:
        raise ValueError(f"data file {path}, data row {int(off[0]) + 2}: sampling is not uniform (step "
                         f"{float(dts[off[0]])!r} s, median {dt!r} s); resample the record to a fixed rate")
    if np.all(data["V"] == 0):
        raise ValueError(f"data file {path}: the voltage is zero throughout; nothing moves, nothing to identify")
    # the sample at t_k is the response at the end of the interval over which V[k-1] was held
    return Record(path, t[1:], data["V"][:-1], data["i"][1:], data["y_tip"][1:] if "y_tip" in names else None, dt)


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
    seconds: float = 0.0

    def to_json(self, sources: Sequence[Path]) -> dict:
        """params.json layout (FMU parameter names)."""
        return params_document({k: e.value for k, e in self.estimates.items()},
                               {k: e.ci95 for k, e in self.estimates.items()}, derived=self.derived,
                               residual_rms=self.residual_rms, correlation=self.correlation, warnings=self.warnings,
                               sources=[str(s) for s in sources], fit_seconds=self.seconds)


def _statistics(names: Sequence[str], theta: np.ndarray, jac: np.ndarray, resid: np.ndarray, transforms,
                relative_to=None):
    """Estimates with linearised 95 % intervals, the correlation matrix and identifiability warnings.

    transforms[j] maps the fitted coordinate to the parameter; relative_to[j] (optional) is the scale
    against which a coordinate's standard deviation is judged (default 1: log coordinates).
    """
    n, k = jac.shape
    s2 = float(resid @ resid) / max(n - k, 1)
    try:
        cov = s2 * np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        cov = np.full((k, k), np.inf)
    sd = np.sqrt(np.clip(np.diag(cov), 0, np.inf))
    est = {}
    for j, nm in enumerate(names):
        f = transforms[j]
        with np.errstate(over="ignore"):  # an unbounded interval is reported as such
            est[nm] = Estimate(float(f(theta[j])), sorted([float(f(theta[j] - Z95 * sd[j])),
                                                           float(f(theta[j] + Z95 * sd[j]))]))
    with np.errstate(invalid="ignore", divide="ignore"):
        c = cov / np.outer(sd, sd)
    corr = {a: {b: (float(c[i, j]) if np.isfinite(c[i, j]) else None) for j, b in enumerate(names)}
            for i, a in enumerate(names)}
    scale = relative_to or [1.0] * k
    warn = [f"{nm} is not identifiable from these data (95 % interval {est[nm].ci95[0]:.3g} .. "
            f"{est[nm].ci95[1]:.3g}); a longer record or more voltage levels would pin it down"
            for nm, sdj, sc in zip(names, sd, scale) if not Z95 * sdj < 0.2 * sc]
    return est, corr, warn


FIT_BUDGET_S = 15.0  # s: a fit that has not converged by then reports what it has, with a warning


class _OutOfTime(Exception):
    pass


def _budgeted(residual, deadline: float, log=None):
    """residual(theta), raising _OutOfTime past the deadline; remembers the best theta seen."""
    best = {"cost": math.inf, "theta": None, "calls": 0}

    def wrapped(theta):
        if time.perf_counter() > deadline:
            raise _OutOfTime
        r = residual(theta)
        best["calls"] += 1
        cost = float(r @ r)
        if cost < best["cost"]:
            best["cost"], best["theta"] = cost, np.array(theta, dtype=float)
        if log and best["calls"] % 25 == 0:
            log(f"identify: {best['calls']} model evaluations, cost {best['cost']:.4g}")
        return r
    return wrapped, best


def _least_squares(residual, theta0, deadline: float, log=None, **kw):
    """scipy's least_squares within a time budget: past it, the best point so far (sol.jac from there)."""
    from types import SimpleNamespace


    wrapped, best = _budgeted(residual, deadline, log)
    try:
        return least_squares(wrapped, theta0, **kw), False
    except _OutOfTime:
        th = best["theta"] if best["theta"] is not None else np.asarray(theta0, dtype=float)
        f0 = residual(th)
        h = 1e-6 * np.maximum(1.0, np.abs(th))
        jac = np.column_stack([(residual(th + np.eye(len(th))[k] * h[k]) - f0) / h[k] for k in range(len(th))])
        return SimpleNamespace(x=th, fun=f0, jac=jac, cost=0.5 * float(f0 @ f0)), True


def fit(records: Sequence[Record], guess: Optional[IPMCParams] = None, fit_mechanics: bool = True,
        budget_s: float = FIT_BUDGET_S, log=None) -> FitResult:
    """Fit the electrical (and, with y_tip, the mechanical) parameters to the records jointly."""
    t0 = time.perf_counter()
    deadline = t0 + budget_s
    base = (guess or IPMCParams()).replace(R_series=0.0)
    scales = [max(float(np.max(np.abs(r.i))), 1e-30) for r in records]

    def params_of(theta):
        return dataclasses.replace(base, **{n: float(np.exp(v)) for n, v in zip(ELECTRICAL, theta)}, beam=False)

    def residual(theta):
        p = params_of(theta)
        return np.concatenate([(simulate_record(r.V, r.dt, p)["i"] - r.i) / s for r, s in zip(records, scales)])

    lo = np.log([LOG_BOUNDS[n][0] for n in ELECTRICAL])
    hi = np.log([LOG_BOUNDS[n][1] for n in ELECTRICAL])
    theta0 = np.clip(np.log([getattr(base, n) for n in ELECTRICAL]), lo + 1e-9, hi - 1e-9)
    sol, late = _least_squares(residual, theta0, deadline, log, bounds=(lo, hi), method="trf", x_scale=1.0,
                               diff_step=1e-6, xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=400)
    est, corr, warn = _statistics(ELECTRICAL, sol.x, sol.jac, sol.fun, [np.exp] * len(ELECTRICAL))
    warn += _trajectory_warnings(records, scales, sol.fun, late, budget_s)
    fitted = params_of(sol.x)
    unscaled = sol.fun * np.concatenate([np.full(len(r.i), s) for r, s in zip(records, scales)])
    rms = {"i_A": float(np.sqrt(np.mean(unscaled**2)))}  # the residuals at the optimum, in A
    derived: Dict[str, float] = {}
    result_params = fitted.replace(beam=base.beam)
    if fit_mechanics and all(r.y is not None for r in records) and not late and not warn_broken(warn):
        joint = _fit_joint(records, _fit_mechanics(records, fitted, base), base, t0, deadline, log)
        if joint is not None:
            return joint
        warn.append(f"the joint fit of the deflection did not finish within {budget_s:g} s; only the electrical "
                    f"parameters were fitted")
    return FitResult(result_params, est, corr, rms, warn, derived, time.perf_counter() - t0)


BROKEN = "does not follow one trajectory"


def warn_broken(warnings: List[str]) -> bool:
    """True if a warning says the record is not one experiment."""
    return any(BROKEN in w for w in warnings)


def _trajectory_warnings(records, scales, scaled_residual, late: bool, budget_s: float) -> List[str]:
    """Warnings when the best fit leaves a residual far above the records' noise, with where it starts."""
    out, pos = [], 0
    if late:
        out.append(f"the fit did not converge within {budget_s:g} s; the estimates are the best point so far")
    for r, s in zip(records, scales):
        res = scaled_residual[pos:pos + len(r.i)] * s
        pos += len(r.i)
        noise = float(np.median(np.abs(np.diff(r.i)))) / 0.954 + 1e-3 * s  # ~sigma of white noise, or 0.1 %
        rms = float(np.sqrt(np.mean(res**2)))
        if rms > 5 * noise:
            # at a constant voltage the model's current is continuous: a jump there is where the record breaks
            jumps = np.nonzero((np.abs(np.diff(r.i)) > 20 * noise) & (np.diff(r.V) == 0))[0]
            if jumps.size:
                where = (f"the record breaks near t = {float(r.t[jumps[0] + 1]):.4g} s (the current jumps at a "
                         f"constant voltage there, and at {jumps.size - 1} more places)")
            else:
                window = max(1, len(res) // 200)
                smooth = np.convolve(np.abs(res), np.ones(window) / window, mode="same")
                where = f"the misfit starts near t = {float(r.t[int(np.argmax(smooth > 5 * noise))]):.4g} s"
            out.append(f"{r.path.name} {BROKEN} of the model: residual RMS {rms:.3g} A against a noise of about "
                       f"{noise:.2g} A; {where}. A file that joins separate experiments (each from rest) is not one "
                       f"record: give each experiment its own file")
    return out




def _fit_joint(records, start: IPMCParams, base: IPMCParams, t0: float, deadline: float, log=None):
    """All parameters on current and deflection together, from the staged estimates."""
    si = [max(float(np.max(np.abs(r.i))), 1e-30) for r in records]
    sy = [max(float(np.max(np.abs(r.y))), 1e-30) for r in records]

    def unpack(th):
        vals = {n: float(np.exp(v)) for n, v in zip(ELECTRICAL, th[:7])}
        return dataclasses.replace(start, **vals, k_y=float(th[7]), zeta=float(np.exp(th[9])), beam=True), \
            float(np.exp(th[8]))

    def residual(th):
        p, om = unpack(th)
        out = []
        for r, a, b in zip(records, si, sy):
            sim = simulate_record(r.V, r.dt, p.replace(beam=False))
            out += [(sim["i"] - r.i) / a, (beam_response(sim["y_qs"], r.dt, p, omega=om) - r.y) / b]
        return np.concatenate(out)

    omega0 = float(mode_frequency(start.E, start.rho, start.L, start.h))
    th0 = np.r_[np.log([getattr(start, n) for n in ELECTRICAL]), start.k_y, math.log(omega0), math.log(start.zeta)]
    lo = np.r_[np.log([LOG_BOUNDS[n][0] for n in ELECTRICAL]), -1e4, math.log(2 * math.pi * 0.01), math.log(1e-4)]
    hi = np.r_[np.log([LOG_BOUNDS[n][1] for n in ELECTRICAL]), 1e4, math.log(2 * math.pi * 1e5), math.log(10.0)]
    sol, late = _least_squares(residual, np.clip(th0, lo + 1e-9, hi - 1e-9), deadline, log, bounds=(lo, hi),
                               method="trf", diff_step=1e-7, xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=100)
    if late:
        return None

    names = list(ELECTRICAL) + ["k_y", "f_mode", "zeta"]
    transforms = [np.exp] * 7 + [lambda v: v, lambda v: np.exp(v) / (2 * math.pi), np.exp]
    est, corr, warn = _statistics(names, sol.x, sol.jac, sol.fun, transforms,
                                  relative_to=[1.0] * 7 + [max(abs(sol.x[7]), 1e-30), 1.0, 1.0])
    p, om = unpack(sol.x)
    E = base.rho * 12.0 / base.h**2 * (om * base.L**2 / BETA1_L**2) ** 2
    E_ci = sorted(base.rho * 12.0 / base.h**2 * (2 * math.pi * f * base.L**2 / BETA1_L**2) ** 2
                  for f in est["f_mode"].ci95)
    derived = {"f_mode_Hz": est.pop("f_mode").value, "rho_assumed": base.rho}
    est["E"] = Estimate(float(E), [float(v) for v in E_ci])
    p = p.replace(E=float(E))
    i_res, y_res, pos = [], [], 0
    res = sol.fun  # the scaled residuals at the optimum
    for r, a, b in zip(records, si, sy):  # residuals are [i, y] per record, each scaled
        n_r = len(r.i)
        i_res.append(res[pos:pos + n_r] * a)
        y_res.append(res[pos + n_r:pos + 2 * n_r] * b)
        pos += 2 * n_r
    rms = {"i_A": float(np.sqrt(np.mean(np.concatenate(i_res) ** 2))),
           "y_tip_m": float(np.sqrt(np.mean(np.concatenate(y_res) ** 2)))}
    return FitResult(p, est, corr, rms, warn, derived, time.perf_counter() - t0)


def _fit_mechanics(records, fitted: IPMCParams, base: IPMCParams) -> IPMCParams:
    """Starting values for the joint fit: k_y, omega, zeta with the electrical parameters fixed."""
    # y_qs is linear in k_y: compute the unit response once, then fit k_y, omega, zeta on the beam filter
    unit = [simulate_record(r.V, r.dt, fitted.replace(k_y=1.0, beam=False))["y_qs"] for r in records]
    scales = [max(float(np.max(np.abs(r.y))), 1e-30) for r in records]
    omega0 = float(mode_frequency(base.E, base.rho, base.L, base.h))

    def model(th, k):
        ky, om, ze = th[0], math.exp(th[1]), math.exp(th[2])
        return beam_response(ky * unit[k], records[k].dt, fitted.replace(zeta=ze, beam=True), omega=om)

    def residual(th):
        return np.concatenate([(model(th, k) - r.y) / s for k, (r, s) in enumerate(zip(records, scales))])

    th0 = np.array([base.k_y, math.log(omega0), math.log(max(base.zeta, 1e-3))])
    lo = np.array([-1e4, math.log(2 * math.pi * 0.01), math.log(1e-4)])
    hi = np.array([1e4, math.log(2 * math.pi * 1e5), math.log(10.0)])
    best = None
    for start in (th0, th0 + [0, math.log(0.5), 0], th0 + [0, math.log(2.0), 0]):  # the frequency is multimodal
        s = least_squares(residual, np.clip(start, lo + 1e-9, hi - 1e-9), bounds=(lo, hi), method="trf",
                          diff_step=1e-7, xtol=1e-12, ftol=1e-12, max_nfev=200)
        if best is None or s.cost < best.cost:
            best = s

    omega = math.exp(best.x[1])
    E = base.rho * 12.0 / base.h**2 * (omega * base.L**2 / BETA1_L**2) ** 2  # omega -> E at the default rho
    return fitted.replace(k_y=float(best.x[0]), zeta=float(math.exp(best.x[2])), E=float(E), beam=True)


def plot_fit(records: Sequence[Record], result: FitResult, path: Path) -> Path:
    """Data against the fitted model, with residuals."""
    from controller.reporting.plots import new_figure, save_figure

    has_y = all(r.y is not None for r in records)
    plt, fig, axes = new_figure(4 if has_y else 2)
    p = result.params
    for r in records:
        sim = simulate_record(r.V, r.dt, p)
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
