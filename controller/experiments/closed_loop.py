"""Closed-loop runs: the bench FMUs + a controller, metrics, result files (`ipmc control`)."""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from ipmc_fmu.controller.control import scenarios
from ipmc_fmu.controller.control.controllers import MPCController, OpenLoopController, PIDController
from ipmc_fmu.controller.control.estimator import LoopDelays
from ipmc_fmu.controller.control.mpc import COMMAND_STEPS_LITERATURE, MPCConfig
from ipmc_fmu.controller.control.prediction import checked_command_steps, is_literature
from ipmc_fmu.controller.cosim.master import COUPLINGS, Master, RunInterrupted, SystemDescription
from ipmc_fmu.controller.experiments.reach import SATURATED, SATURATION_LIMIT, SaturationWatch, follow_amplitude, reach
from ipmc_fmu.controller.reporting.plots import plot_control, plot_overlay, windows_rms
from ipmc_fmu.controller.reporting.results import write_csv, write_json
from ipmc_fmu.models.experiments import NOMINAL_BENCH, R_SHUNT, jacobi_delays  # noqa: F401 (R_SHUNT re-exported)
from ipmc_fmu.models.experiments import reading_delay as bench_reading_delay
from ipmc_fmu.models.parameters import IPMCParams, check_parameter, parse_assignments
from ipmc_fmu.models.params_file import ParameterSet, as_parameter_set, parameter_set

COMM_STEP = 1e-3
NOISE_SIGMA = 5e-6
CSV_COLUMNS = ["time", "y_ref", "y_tip", "y_meas", "V_cmd", "V", "i", "solve_ms"]


PLANT_FMUS = {"python": "IPMC.fmu", "native": "IPMC_native.fmu"}  # the same plant and interface


def bench_system(realistic: bool = False, seed: int = 1, plant: str = "python",
                 coupling: str = "gauss-seidel") -> SystemDescription:
    """Driver -> IPMC (with the 10 Ohm shunt) -> laser sensor, the controller closing the loop."""
    if plant not in PLANT_FMUS:
        raise ValueError(f"plant {plant!r} is unknown; choose one of {', '.join(PLANT_FMUS)}")
    # nominal: ideal instruments; realistic: the Z4M-W40's 2 ms lag, 10 um resolution, plus 5 um noise, and the
    # PCI-6014's 16-bit DAC (a quantiser makes the loop sensitive to the last bit: docs/model.md N4/N5)
    nominal = NOMINAL_BENCH
    sensor = {"noise_sigma": NOISE_SIGMA, "seed": int(seed)} if realistic else dict(nominal["sensor"])
    driver = {k: v for k, v in nominal["driver"].items() if not (realistic and k == "bits")}
    return SystemDescription.from_dict({
        "step_size": COMM_STEP,
        "coupling": coupling,
        "components": [
            {"name": "driver", "fmu": "VoltageDriver.fmu", "start": driver},
            {"name": "ipmc", "fmu": PLANT_FMUS[plant], "start": dict(nominal["ipmc"])},
            {"name": "sensor", "fmu": "LaserSensor.fmu", "start": sensor},
        ],
        "connections": [["driver.V", "ipmc.V"], ["ipmc.y_tip", "sensor.y"]],
        "controller": {"inputs": {"y_meas": "sensor.y_meas", "v_shunt": "ipmc.v_shunt"}, "output": "driver.V_cmd"},
        "record": {"y_tip": "ipmc.y_tip", "y_meas": "sensor.y_meas", "V": "driver.V", "i": "ipmc.i"},
    })


def parse_mismatch(items: List[str], nominal: IPMCParams) -> Dict[str, float]:
    """'r_0=1.2' -> plant start value r_0 = 1.2 * the strip's r_0 (validated)."""
    out = {}
    for name, factor in parse_assignments(items, "--mismatch", "FACTOR").items():
        out[name] = getattr(nominal, name) * factor
        check_parameter(name, out[name])
    return out


class Progress:
    """A one-line progress bar on stderr, shown for runs that take more than a second."""

    def __init__(self, label: str, enabled: bool = True) -> None:
        self.label, self.enabled, self.t0, self.shown = label, enabled, time.perf_counter(), False
        self.ended = False

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or (not self.shown and time.perf_counter() - self.t0 < 1.0):
            return
        self.shown = True
        frac = done / max(total, 1)
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r{self.label} [{bar:<30s}] {100 * frac:5.1f}%")
        self.ended = done >= total
        if self.ended:
            sys.stderr.write("\n")
        sys.stderr.flush()

    def end(self) -> None:
        """End the bar's line where the run stopped before its end (what is printed next starts a line)."""
        if self.shown and not self.ended:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self.ended = True


SETTLE_WINDOW = 1.0  # s left out of the metrics (the start-up transient), or half of a shorter run


def settled_error(t: np.ndarray, y: np.ndarray, ref: np.ndarray) -> Tuple[float, np.ndarray]:
    """(where the metrics start, y - ref from there): after SETTLE_WINDOW, or the second half of a shorter run."""
    start = min(SETTLE_WINDOW, 0.5 * float(t[-1]))
    return start, (y - ref)[t >= start]


def tracking_rms(t: np.ndarray, y: np.ndarray, ref: np.ndarray) -> float:
    """The RMS tracking error that `metrics` reports, for tip deflections y against ref at times t."""
    return float(np.sqrt(np.mean(settled_error(t, y, ref)[1] ** 2)))


def metrics(cols: Dict[str, np.ndarray], scenario: str, wall_s: float, V_max: float = IPMCParams().V_max,
            step_height: float = scenarios.STEP_HEIGHT) -> dict:
    """Tracking metrics against the true tip deflection, after the start-up window."""
    t, y, ref = cols["time"], cols["y_tip"], cols["y_ref"]
    if not len(t):
        return {"rms_error_m": None, "max_abs_error_m": None, "V_peak": 0.0, "duration_s": 0.0,
                "realtime_factor": 0.0, "metrics_from_s": None}
    start, err = settled_error(t, y, ref)
    rms = float(np.sqrt(np.mean(err**2)))
    out = {"rms_error_m": rms, "max_abs_error_m": float(np.max(np.abs(err))),
           "V_peak": float(np.max(np.abs(cols["V"]))), "duration_s": float(t[-1]),
           "realtime_factor": float(t[-1] / wall_s) if wall_s > 0 else 0.0, "metrics_from_s": start,
           "saturated_fraction": float(np.mean(np.abs(cols["V_cmd"]) >= SATURATED * V_max))}
    if scenario == "step":
        target = step_height
        outside = np.nonzero(np.abs(y - target) > 0.02 * target)[0]
        out["settling_time_s"] = float(t[outside[-1]]) if outside.size else 0.0
        out["overshoot_frac"] = float(max(0.0, np.max(y) / target - 1.0))
    return out


@dataclass
class ControlRun:
    """Everything a closed-loop run produced."""

    columns: Dict[str, np.ndarray]
    summary: dict


def make_controller(kind: str, p: IPMCParams, scen: scenarios.Scenario, cfg: MPCConfig, duration: float,
                    prediction_model: str = "physics", delays: LoopDelays = LoopDelays(), learn: bool = False,
                    sensor_lag: float = 0.0):
    """Controller object by name (mpc, pid, open-loop); the MPC predicts over the loop's delays (and, with learn,
    learns a periodic reference's correction, of the tip that the reading lags by sensor_lag s:
    controller.control.learning)."""
    if kind == "mpc":
        from ipmc_fmu.controller.control.learning import for_reference

        return MPCController(p, scen.reference, cfg, prediction_model=prediction_model, delays=delays,
                             learning=for_reference(scen.frequency, sensor_lag) if learn else None)
    if kind == "pid":
        return PIDController(scen.reference, cfg.Ts, cfg.V_max)
    if kind == "open-loop":
        return OpenLoopController(p, scen.reference, cfg, duration, COMM_STEP)
    raise ValueError(f"controller {kind!r} is unknown; choose mpc, pid or open-loop")


@dataclass
class RunSettings:
    """One closed-loop run: what to track, with which controller, on which bench (do-mpc style settings)."""

    scenario: str = "sine"  # step, sine or file (reference_file)
    controller: str = "mpc"  # mpc, pid or open-loop
    duration: Optional[float] = None  # s; None: the scenario's own length
    realistic: bool = False  # sensor lag, quantisation and noise (seeded)
    mismatch: Dict[str, float] = field(default_factory=dict)  # plant start values that differ from the nominal
    mpc: Optional[MPCConfig] = None  # None: MPCConfig's defaults with the strip's V_max
    reference_file: Optional[Path] = None  # CSV time, y_ref for scenario "file" (or its scenarios.reference_table)
    system: Optional[SystemDescription] = None  # None: the bench of `bench_system`
    seed: int = 1  # of the sensor noise
    progress: bool = False  # a progress bar on stderr
    prediction_model: str = "physics"  # the MPC's tip model (models.variants)
    plant: str = "python"  # python (IPMC.fmu) or native (IPMC_native.fmu), for the default bench
    # the strip (plant FMUs built for it, MPC, EKF): a ParameterSet, IPMCParams (`fit(...).params`), a dict of
    # values or a params.json path; None: Table 1
    params: Optional[ParameterSet] = None
    # gauss-seidel: no delay inside the loop; jacobi: one step per connection, as fmpy.ssp, libcosim, Ecos and
    # OMSimulator step (the closed-loop SSPs)
    coupling: str = "gauss-seidel"
    # the MPC predicts over the bench's Jacobi delays (models.experiments.jacobi_delays), as IPMC_MPC.fmu in the
    # closed-loop SSPs; False shows what the delays cost uncompensated.  A --system's loop is not known: none.
    compensate_delays: bool = True
    # the reference's shape (None: the thesis's 3 mm / 0.6 Hz sine, 4.5 mm step)
    amplitude: Optional[float] = None  # m, of the sine
    frequency: Optional[float] = None  # Hz, of the sine
    step_height: Optional[float] = None  # m, of the step
    warn: Optional[Callable[[str], None]] = None  # told during the run when the command saturates too often
    learn: bool = False  # the MPC learns a periodic reference's correction (controller.control.learning)

    def __post_init__(self) -> None:
        if self.params is not None:
            self.params = as_parameter_set(self.params)
        if self.mpc is None:
            self.mpc = MPCConfig(V_max=self.strip().params().V_max)

    def strip(self) -> ParameterSet:
        """The parameter set of the run."""
        return self.params if self.params is not None else parameter_set()


MAX_DURATION = 3600.0  # s of simulated time per run: 3.6 million communication steps


def check_settings(st: RunSettings) -> scenarios.Scenario:
    """The scenario of valid settings; ValueError naming the value and its limit otherwise (before any work)."""
    if st.controller not in ("mpc", "pid", "open-loop"):
        raise ValueError(f"controller {st.controller!r} is unknown; choose mpc, pid or open-loop")
    scen = scenarios.make(st.scenario, st.reference_file, st.amplitude, st.frequency, st.step_height)
    duration = scen.duration if st.duration is None else st.duration
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and 0 < duration <= MAX_DURATION):
        what = "--duration" if st.duration is not None else f"the {st.scenario} scenario's length"
        raise ValueError(f"{what} = {duration!r} s is outside the allowed range (0, {MAX_DURATION:g}] s")
    Ts, N = st.mpc.Ts, st.mpc.N
    if not (math.isfinite(Ts) and Ts >= COMM_STEP - 1e-12 and abs(Ts / COMM_STEP - round(Ts / COMM_STEP)) < 1e-6
            and Ts <= 1.0):
        raise ValueError(f"--sample-time = {Ts!r} s must be a multiple of the communication step {COMM_STEP:g} s "
                         f"in [{COMM_STEP:g}, 1] s")
    if duration < Ts - 1e-12:
        what = "--duration" if st.duration is not None else f"the {st.scenario} scenario's length"
        raise ValueError(f"{what} = {duration!r} s is shorter than one controller sample ({Ts:g} s)")
    if not (isinstance(N, int) and 1 <= N <= MAX_HORIZON):
        raise ValueError(f"--horizon = {N!r} samples is outside the allowed range [1, {MAX_HORIZON}]")
    if scen.frequency is not None and not scen.frequency < 0.5 / Ts:
        raise ValueError(f"--frequency = {scen.frequency!r} Hz is not below half the controller's sample rate "
                         f"({0.5 / Ts:g} Hz at --sample-time {Ts:g} s)")
    check_mpc_limits(st.mpc, st.strip().params().V_max)
    if st.mpc.command_steps is not None:
        checked_command_steps(st.mpc.command_steps, "--command-steps")
    if st.plant not in PLANT_FMUS:
        raise ValueError(f"plant {st.plant!r} is unknown; choose one of {', '.join(PLANT_FMUS)}")
    if st.coupling not in COUPLINGS:
        raise ValueError(f"coupling {st.coupling!r} is unknown; choose one of {', '.join(COUPLINGS)}")
    return scen


MAX_HORIZON = 200  # samples: the dense QP is N x N; 200 keeps one solve in milliseconds


def with_command_steps(cfg: MPCConfig, prediction_model: str, step_size: float) -> MPCConfig:
    """cfg with its command's steps per sample resolved for samples of this many communication steps (a literature
    model's default: the most up to COMMAND_STEPS_LITERATURE that divide them); ValueError if a given count does
    not divide them."""
    n = max(1, int(round(cfg.Ts / step_size)))
    if cfg.command_steps is None:
        top = COMMAND_STEPS_LITERATURE if is_literature(prediction_model) else 1
        return dataclasses.replace(cfg, command_steps=max(d for d in range(1, top + 1) if n % d == 0))
    S = checked_command_steps(cfg.command_steps, "--command-steps")
    if n % S:
        raise ValueError(f"--command-steps = {S} does not divide the sample's {n} communication steps of "
                         f"{step_size:g} s: choose a divisor of {n}")
    return cfg


def check_mpc_limits(cfg: MPCConfig, strip_V_max: float) -> None:
    """ValueError naming an MPC weight or limit outside its range (V_max at most the strip's)."""
    for option, value, lo, hi, closed in (("--V-max", cfg.V_max, 0.0, strip_V_max, False),
                                          ("--du-max", cfg.du_max, 0.0, 1e3, False),
                                          ("--q", cfg.q, 0.0, 1e12, False), ("--q-v", cfg.q_v, 0.0, 1e12, True),
                                          ("--r-u", cfg.r_u, 0.0, 1e12, True),
                                          ("--r-du", cfg.for_model().r_du, 0.0, 1e12, True)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and (lo <= value if closed else lo < value)
                and value <= hi):
            limit = " (the strip's V_max)" if option == "--V-max" else ""
            raise ValueError(f"{option} = {value!r} is outside the allowed range {'[' if closed else '('}{lo:g}, "
                             f"{hi:g}]{limit}")


def controller_sources(params: ParameterSet) -> Dict[str, str]:
    """The C controller (dist/ipmc_controller/, IPMC_MPC.fmu) of `run`'s MPC for this strip.

    Its series resistance defaults to the strip's (the plant FMUs' default); the closed-loop SSPs set the bench's
    shunt on both, as `run` does.
    """
    from ipmc_fmu.controller.control.c_controller import LIBRARY_README, generate_sources

    files = generate_sources(params.params(), RunSettings().mpc)
    return {**files, "README.txt": LIBRARY_README}


def reading_delay(st: RunSettings, system: SystemDescription) -> float:
    """The bench's sensor reading's delay behind the tip (s), which the learning layer takes out; a --system's: 0."""
    if st.system is not None:
        return 0.0
    sensor = next(c.get("start", {}) for c in system.components if c["name"] == "sensor")
    return bench_reading_delay(sensor, system.step_size, system.coupling == "jacobi")


def loop_delays(st: RunSettings) -> LoopDelays:
    """The delays the MPC predicts over: the bench's with Jacobi coupling, else none."""
    if st.system is None and st.coupling == "jacobi" and st.compensate_delays:
        return LoopDelays(**jacobi_delays(COMM_STEP))
    return LoopDelays()


def run(fmu_dir: Path, settings: Optional[RunSettings] = None, **changes) -> ControlRun:
    """One closed-loop run through the FMUs; keyword arguments change fields of the settings."""
    st = dataclasses.replace(settings or RunSettings(), **changes)
    scen = check_settings(st)
    duration = scen.duration if st.duration is None else float(st.duration)
    nominal = st.strip().params().replace(R_series=R_SHUNT)  # the controller's model of the strip on the bench
    system = st.system or bench_system(st.realistic, st.seed, st.plant, st.coupling)
    # the FMUs first: a wrong file is reported before the controller is built (and compiled on first use)
    master = Master(system, fmu_dir=fmu_dir, start_overrides={"ipmc": dict(st.mismatch)})
    try:
        fmus = master.fmus()
        st = dataclasses.replace(st, mpc=with_command_steps(st.mpc, st.prediction_model, system.step_size))
        ctrl = make_controller(st.controller, nominal, scen, st.mpc, duration, st.prediction_model, loop_delays(st),
                               st.learn, reading_delay(st, system))
    except BaseException:
        master.close()
        raise
    bar = Progress(f"{st.controller} {st.scenario}", st.progress)
    watch = SaturationWatch(ctrl, st.mpc.V_max, _interrupting(bar, st.warn), lambda: what_it_can_follow(scen, nominal,
                                                                                                       st.mpc))
    try:
        res = master.run(duration, watch, ctrl.sample_time, scen.reference, bar)
    except RunInterrupted as stop:  # the part that ran, summarised as such, goes with the interrupt
        bar.end()
        part = stop.partial
        summary = _summary(st, scen, ctrl, part, nominal, fmus)
        summary["interrupted"] = True
        raise RunInterrupted(ControlRun(part.columns, summary)) from None
    return ControlRun(res.columns, {**_summary(st, scen, ctrl, res, nominal, fmus), "interrupted": False})


def _interrupting(bar: Progress, warn: Optional[Callable[[str], None]]) -> Optional[Callable[[str], None]]:
    """warn, after ending the progress bar's line (the bar starts a new one after it)."""
    if warn is None:
        return None

    def told(text: str) -> None:
        if bar.shown and not bar.ended:
            sys.stderr.write("\n")
        warn(text)
    return told


def sine_advice(amplitude: float, frequency: float, top: float) -> str:
    """What to change when a sine of amplitude (m) at frequency saturates a strip that follows at most top (m)."""
    asked = f"asked: {amplitude * 1e3:.3g} mm"
    if amplitude <= top:
        asked += ", within it, but tracking it from rest needs the command at its limit"
    return (f"at {frequency:g} Hz this strip follows a sine of at most {top * 1e3:.3g} mm in steady state at V_max "
            f"({asked}); lower --amplitude or --frequency, or raise --V-max")


def what_it_can_follow(scen: scenarios.Scenario, nominal: IPMCParams, cfg: MPCConfig) -> str:
    """What the strip can follow of this reference's kind, in words (for the saturation warnings)."""
    limit = nominal.replace(V_max=cfg.V_max)
    if scen.name == "sine":
        top = min(follow_amplitude(limit, scen.frequency), cfg.y_max)
        return sine_advice(scen.amplitude, scen.frequency, top)
    top = min(reach(limit), cfg.y_max)
    return (f"the strip settles at most {top * 1e3:.3g} mm from rest; the reference asks for faster or larger "
            f"moves than the command can give")


def _summary(st: RunSettings, scen: scenarios.Scenario, ctrl, res, nominal: IPMCParams,
             fmus: Dict[str, dict]) -> dict:
    summary = {"scenario": st.scenario, "controller": st.controller, "realistic": st.realistic,
               "mismatch": dict(st.mismatch), "sample_time_s": ctrl.sample_time, "horizon": st.mpc.N,
               "prediction_model": st.prediction_model, "plant": st.plant,
               "coupling": (st.system.coupling if st.system else st.coupling),
               "loop_delays_s": dataclasses.asdict(getattr(ctrl, "delays", LoopDelays())),
               "completed": res.error is None, "error": res.error,
               **metrics(res.columns, st.scenario, res.wall_s, st.mpc.V_max, scen.amplitude or 0.0),
               **ctrl.summary(), "parameters": st.strip().record(), "fmus": fmus,
               "reference": {"kind": scen.name, **({"height_m": scen.amplitude} if scen.name == "step" else {}),
                             **({"amplitude_m": scen.amplitude, "frequency_Hz": scen.frequency}
                                if scen.name == "sine" else {})},
               "mpc": {k: getattr(st.mpc.for_model(st.prediction_model), k)
                       for k in ("q", "q_v", "r_u", "r_du", "V_max", "du_max", "command_steps")}}
    ref = res.columns["y_ref"]
    limit = nominal.replace(V_max=st.mpc.V_max)
    # the settled tip at V_max, within the sensor's range that the MPC keeps the output in
    summary["reach_m"] = min(reach(limit), st.mpc.y_max)
    within = not np.any(np.abs(ref[np.isfinite(ref)]) > summary["reach_m"])
    if scen.name == "sine":  # a sine beyond what V_max drives at its frequency cannot be followed
        summary["follow_amplitude_m"] = min(follow_amplitude(limit, scen.frequency), st.mpc.y_max)
        within = within and scen.amplitude <= summary["follow_amplitude_m"]
    summary["saturation_limit"] = SATURATION_LIMIT
    if scen.name == "sine" and len(res.columns["time"]):  # the error per period: does it settle, or grow?
        cols = res.columns
        summary["rms_error_per_period_m"] = windows_rms(cols["time"], cols["y_tip"] - cols["y_ref"],
                                                        1.0 / scen.frequency)[1].tolist()
    summary["reachable"] = bool(within and not summary.get("saturated_fraction", 0.0) > SATURATION_LIMIT)
    if st.controller != "mpc":  # the solve time column holds the controller's own computing time
        s = res.columns["solve_ms"][~np.isnan(res.columns["solve_ms"])]
        s = s if s.size else np.zeros(1)
        summary.update({"solve_ms_median": float(np.median(s)), "solve_ms_p95": float(np.percentile(s, 95)),
                        "solve_ms_p99": float(np.percentile(s, 99)), "solve_ms_max": float(np.max(s))})
    return summary


def run_title(summary: dict) -> str:
    """What ran, in a plot's title: controller, reference, plant, instruments, mismatch, prediction model."""
    ref = summary.get("reference", {"kind": summary["scenario"]})
    what = {"sine": lambda: f"{ref['amplitude_m'] * 1e3:.3g} mm / {ref['frequency_Hz']:g} Hz sine",
            "step": lambda: f"{ref['height_m'] * 1e3:.3g} mm step"}.get(ref["kind"], lambda: "reference file")()
    mismatch = ", ".join(f"{k} x{v / summary['parameters']['values'][k]:.3g}" if k in summary['parameters'].get(
        'values', {}) else k for k, v in summary["mismatch"].items()) or "none"
    model = summary.get("prediction_model", "physics")
    return (f"{summary['controller']} on the {what}{' (interrupted)' if summary.get('interrupted') else ''}\n"
            f"plant {summary['plant']}, {'realistic' if summary['realistic'] else 'ideal'} instruments, mismatch "
            f"{mismatch}" + (f", prediction model {model}" if summary["controller"] == "mpc" else ""))


def write_run(r: ControlRun, out: Path, title: Optional[str] = None) -> Dict[str, Path]:
    """results.csv, summary.json and control.png in out (its title: run_title of the summary unless given)."""
    out = Path(out)
    csv = write_csv(out / "results.csv", {k: r.columns[k] for k in CSV_COLUMNS})
    js = write_json(out / "summary.json", r.summary)
    freq = r.summary.get("reference", {}).get("frequency_Hz")
    png = (plot_control(r.columns, out / "control.png", title or run_title(r.summary), 1.0 / freq if freq else None)
           if len(r.columns["time"]) else None)
    return {"csv": csv, "summary": js, "png": png}


def compare(fmu_dir: Path, out: Path, settings: RunSettings) -> Path:
    """Run mpc, pid and open-loop on one scenario; write comparison.md and compare.png."""
    runs = {}
    for kind in ("mpc", "pid", "open-loop"):
        r = run(fmu_dir, settings, controller=kind)
        write_run(r, Path(out) / kind)
        runs[kind] = r
    keys = ["rms_error_m", "max_abs_error_m", "V_peak", "solve_ms_median", "solve_ms_p99", "solver_failures",
            "realtime_factor"]
    if settings.scenario == "step":
        keys[2:2] = ["settling_time_s", "overshoot_frac"]
    def heading(k: str) -> str:  # lengths in um, the unit of the tracking errors
        return k[:-2] + " (um)" if k.endswith("_m") else k

    def cell(k: str, v) -> str:
        return "-" if v is None else (f"{v * 1e6:.3g}" if k.endswith("_m") else f"{v:.4g}")

    lines = ["| controller | " + " | ".join(heading(k) for k in keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for kind, r in runs.items():
        lines.append(f"| {kind} | " + " | ".join(cell(k, r.summary.get(k)) for k in keys) + " |")
    lines.append(f"\nPlot: compare.png (the three runs overlaid). Each run's files: {', '.join(runs)}/.")
    table = Path(out) / "comparison.md"
    table.write_text("\n".join(lines) + "\n", encoding="utf-8")
    plot_overlay({k: r.columns for k, r in runs.items()}, Path(out) / "compare.png",
                 f"controllers on the {settings.scenario} scenario")
    return table
