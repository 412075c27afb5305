"""Plots laid out like the thesis's Figs. 25-27: deflection, voltage, current (and solve time)."""
from __future__ import annotations

from pathlib import Path
from typing import Dict, Optional, Sequence, Tuple

import numpy as np


def new_figure(rows: int):
    """(pyplot, figure, axes) of a column of `rows` panels sharing the time axis (headless backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, 1, figsize=(8, 2.4 * rows), sharex=True)
    return plt, fig, axes


def save_figure(plt, fig, path: Path) -> Path:
    """Write the figure as a PNG (atomically: a partial file is renamed) and close it."""
    from ipmc_fmu.controller.reporting.results import check_output_file

    path = check_output_file(Path(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".partial.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path


def plot_bench(cols: Dict[str, Sequence[float]], path: Path, title: str) -> Path:
    """Tip deflection (true, measured), voltage and current against time."""
    plt, fig, (ax_y, ax_v, ax_i) = new_figure(3)
    t = np.asarray(cols["time"])
    ax_y.plot(t, np.asarray(cols["y_tip"]) * 1e3, label="tip deflection (model)")
    ax_y.plot(t, np.asarray(cols["y_meas"]) * 1e3, "--", label="laser sensor reading")
    ax_y.set_ylabel("deflection [mm]")
    ax_y.legend(loc="best")
    ax_y.set_title(title)
    ax_v.plot(t, np.asarray(cols["V"]) * 1e3)
    ax_v.set_ylabel("voltage [mV]")
    ax_i.plot(t, np.asarray(cols["i"]) * 1e3)
    ax_i.set_ylabel("current [mA]")
    ax_i.set_xlabel("time [s]")
    for ax in (ax_y, ax_v, ax_i):
        ax.grid(True, alpha=0.3)
    return save_figure(plt, fig, path)


def windows_rms(t: np.ndarray, e: np.ndarray, window: float) -> Tuple[np.ndarray, np.ndarray]:
    """(start of each whole window, RMS of e over it): the error per period of a periodic reference."""
    if len(t) < 2:
        return np.zeros(0), np.zeros(0)
    # a record's sample stands for the step that ends at it (a run's first row is at t = dt, its last at the end),
    # so the record covers (t[0] - dt, t[-1]] and a window (a, a + window]
    dt = float(t[1] - t[0])
    start, tol = float(t[0]) - dt, 1e-6 * dt
    n = int(np.floor((float(t[-1]) - start) / window + 1e-9))
    starts = start + window * np.arange(n)
    rms = np.array([np.sqrt(np.mean(e[(t > a + tol) & (t <= a + window + tol)] ** 2)) for a in starts])
    return starts, rms


def plot_control(cols: Dict[str, Sequence[float]], path: Path, title: str, period: Optional[float] = None) -> Path:
    """Reference vs tip, the tracking error (um) with its RMS per period (per second if the reference has none),
    voltage (V), current and solve time of a closed-loop run."""
    plt, fig, axes = new_figure(6)
    t = np.asarray(cols["time"])
    ax_y, ax_e, ax_p, ax_v, ax_i, ax_s = axes
    ax_y.plot(t, np.asarray(cols["y_ref"]) * 1e3, "k--", label="reference")
    ax_y.plot(t, np.asarray(cols["y_tip"]) * 1e3, label="tip deflection")
    ax_y.plot(t, np.asarray(cols["y_meas"]) * 1e3, alpha=0.5, label="sensor reading")
    ax_y.set_ylabel("deflection [mm]")
    ax_y.legend(loc="best")
    ax_y.set_title(title, fontsize=9)
    e = (np.asarray(cols["y_tip"]) - np.asarray(cols["y_ref"])) * 1e6
    window = period or 1.0
    ax_e.plot(t, e, lw=0.6)
    later = e[t >= t[0] + min(window, 0.5 * (t[-1] - t[0]))] if len(t) else e
    if later.size and np.all(np.isfinite(later)):  # the start-up transient may leave the scale
        top = max(float(np.max(np.abs(later))), 1e-3) * 1.2
        ax_e.set_ylim(-top, top)
    ax_e.set_ylabel("tip - reference [um]")
    starts, rms = windows_rms(t, e, window)
    if len(starts):
        ax_p.step(np.r_[starts, starts[-1] + window], np.r_[rms, rms[-1]], where="post", color="C3")
        ax_p.set_yscale("log")
    ax_p.set_ylabel(f"RMS per {'period' if period else 'second'} [um]", fontsize=8)
    ax_v.plot(t, np.asarray(cols["V_cmd"]), label="commanded")
    ax_v.plot(t, np.asarray(cols["V"]), "--", label="applied")
    ax_v.set_ylabel("voltage [V]")
    ax_v.legend(loc="best")
    ax_i.plot(t, np.asarray(cols["i"]) * 1e3)
    ax_i.set_ylabel("current [mA]")
    ax_s.plot(t, np.asarray(cols["solve_ms"]))
    ax_s.set_ylabel("solve [ms]")
    ax_s.set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return save_figure(plt, fig, path)


def plot_overlay(runs: Dict[str, Dict[str, Sequence[float]]], path: Path, title: str) -> Path:
    """Reference and the tip deflection of several controllers, plus their voltages."""
    plt, fig, (ax_y, ax_v) = new_figure(2)
    first = next(iter(runs.values()))
    ax_y.plot(np.asarray(first["time"]), np.asarray(first["y_ref"]) * 1e3, "k--", label="reference")
    for name, cols in runs.items():
        ax_y.plot(np.asarray(cols["time"]), np.asarray(cols["y_tip"]) * 1e3, label=name)
        ax_v.plot(np.asarray(cols["time"]), np.asarray(cols["V"]), label=name)
    ax_y.set_ylabel("deflection [mm]")
    ax_y.set_title(title)
    ax_y.legend(loc="best")
    ax_v.set_ylabel("voltage [V]")
    ax_v.set_xlabel("time [s]")
    ax_v.legend(loc="best")
    for ax in (ax_y, ax_v):
        ax.grid(True, alpha=0.3)
    return save_figure(plt, fig, path)
