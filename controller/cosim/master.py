"""Co-simulation master: loads FMI 2.0 co-simulation FMUs from a system description and steps them.

System description (JSON; paths relative to the file, or to `fmu_dir` when given):

    {
      "step_size": 0.001,
      "components": [{"name": "driver", "fmu": "VoltageDriver.fmu", "start": {"mode": 0}}, ...],
      "connections": [["driver.V", "ipmc.V"], ["ipmc.y_tip", "sensor.y"]],
      "controller": {"inputs": {"y_meas": "sensor.y_meas", "v_shunt": "ipmc.v_shunt"},
                     "output": "driver.V_cmd"},
      "record": {"y_tip": "ipmc.y_tip", "V": "driver.V", "i": "ipmc.i", "y_meas": "sensor.y_meas"}
    }

Stepping ("coupling") is Gauss-Seidel by default, in the order of "components": before a component steps,
its connected inputs take the newest values of their sources.  "coupling": "jacobi" steps as fmpy.ssp,
libcosim, Ecos and OMSimulator do: every input takes its source's value at the start of the step, so each
connection adds one communication step of delay, and so does the controller (its command reaches its
input at the next step, as an FMU's output would).  Any FMI 2.0 CS FMU
can be inserted by editing the description.  The master speaks FMI only.
"""
from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from ipmc_fmu.controller.cosim.fast_loop import compiled_loop
from ipmc_fmu.controller.cosim.fmu_instance import FMUError, FMUInstance

# Set by the command line's SIGINT handler.  Python code inside an in-process FMU (pythonfmu) swallows a
# KeyboardInterrupt raised there, so the master also checks this flag after every step.
INTERRUPT = threading.Event()


COUPLINGS = ("gauss-seidel", "jacobi")


def _split(ref: str) -> Tuple[str, str]:
    comp, _, var = ref.partition(".")
    if not comp or not var:
        raise ValueError(f"variable reference {ref!r} must be 'component.variable'")
    return comp, var


@dataclass
class SystemDescription:
    """Components, connections, controller hook and recorded variables of a co-simulation."""

    components: List[dict]
    connections: List[Tuple[str, str]]
    step_size: float = 1e-3
    controller: Optional[dict] = None
    record: Dict[str, str] = field(default_factory=dict)
    base: Path = Path(".")
    coupling: str = "gauss-seidel"

    @classmethod
    def load(cls, path: Path) -> "SystemDescription":
        """Read a system description JSON file (errors name the file and the problem)."""
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as err:
            raise ValueError(f"system description {path}: {err}") from None
        return cls.from_dict(data, path.parent)

    @classmethod
    def from_dict(cls, data: dict, base: Path = Path(".")) -> "SystemDescription":
        """Build from a dict of the JSON layout (validated: every error names the entry and what it needs)."""
        if not isinstance(data, dict) or not isinstance(data.get("components"), list) or not data["components"]:
            raise ValueError("system description needs a non-empty 'components' list")
        comps = data["components"]
        for k, c in enumerate(comps):
            if not (isinstance(c, dict) and isinstance(c.get("name"), str) and isinstance(c.get("fmu"), str)):
                raise ValueError(f"components[{k}] must be an object with string 'name' and 'fmu', got {c!r}")
            start = c.get("start", {})
            if not (isinstance(start, dict) and all(isinstance(v, (int, float, bool)) for v in start.values())):
                raise ValueError(f"components[{k}] ({c['name']}): 'start' must map variable names to numbers")
        names = [c["name"] for c in comps]
        if len(set(names)) != len(names) or not all(names):
            raise ValueError(f"component names must be unique and non-empty: {names}")
        conns = data.get("connections", [])
        if not isinstance(conns, list) or not all(isinstance(c, (list, tuple)) and len(c) == 2 and
                                                  all(isinstance(r, str) for r in c) for c in conns):
            raise ValueError("'connections' must be a list of [\"component.output\", \"component.input\"] pairs")
        conns = [tuple(c) for c in conns]
        for a, b in conns:
            for ref in (a, b):
                if _split(ref)[0] not in names:
                    raise ValueError(f"connection {a} -> {b}: no component {_split(ref)[0]!r}")
        record, ctrl = data.get("record", {}), data.get("controller")
        if not (isinstance(record, dict) and all(isinstance(v, str) for v in record.values())):
            raise ValueError("'record' must map column names to \"component.variable\" strings")
        if ctrl is not None and not (isinstance(ctrl, dict) and isinstance(ctrl.get("inputs", {}), dict)
                                     and isinstance(ctrl.get("output"), str)):
            raise ValueError("'controller' must hold 'inputs' (name -> \"component.variable\") and an 'output' string")
        try:
            h = float(data.get("step_size", 1e-3))
        except (TypeError, ValueError):
            raise ValueError(f"step_size = {data.get('step_size')!r} is not a number of seconds") from None
        if not (h > 0 and math.isfinite(h)):
            raise ValueError(f"step_size = {h!r} s must be finite and > 0")
        coupling = data.get("coupling", "gauss-seidel")
        if coupling not in COUPLINGS:
            raise ValueError(f"coupling = {coupling!r} is unknown; choose one of {', '.join(COUPLINGS)}")
        return cls(comps, conns, h, ctrl, dict(record), Path(base), coupling)

    def to_dict(self) -> dict:
        """The JSON layout."""
        return {"step_size": self.step_size, "components": self.components,
                "connections": [list(c) for c in self.connections], "controller": self.controller,
                "record": self.record, "coupling": self.coupling}


@dataclass
class RunResult:
    """Recorded signals, the error that stopped the run (if any) and the wall time."""

    columns: Dict[str, np.ndarray]
    error: Optional[str]
    wall_s: float
    steps: int


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run: still a KeyboardInterrupt (a caller's loop stops), with the part that ran as `partial`."""

    def __init__(self, partial) -> None:
        super().__init__("interrupted")
        self.partial = partial


class Master:
    """Gauss-Seidel co-simulation of the FMUs of a system description."""

    def __init__(self, system: SystemDescription, fmu_dir: Optional[Path] = None,
                 start_overrides: Optional[Dict[str, Dict[str, float]]] = None) -> None:
        self.system = system
        base = Path(fmu_dir) if fmu_dir is not None else system.base
        self.slaves: Dict[str, FMUInstance] = {}
        self.order = [c["name"] for c in system.components]
        self.start = {c["name"]: {**c.get("start", {}), **(start_overrides or {}).get(c["name"], {})}
                      for c in system.components}
        try:
            for c in system.components:
                self.slaves[c["name"]] = FMUInstance(base / c["fmu"], c["name"])
        except Exception:
            self.close()
            raise
        # inputs of each component: (input vr, source component, source vr)
        self.links: Dict[str, List[Tuple[int, str, int]]] = {n: [] for n in self.order}
        for src, dst in system.connections:
            sc, sv = _split(src)
            dc, dv = _split(dst)
            self.links[dc].append((self.slaves[dc].vr([dv])[0], sc, self.slaves[sc].vr([sv])[0]))

    def fmus(self) -> Dict[str, dict]:
        """Per component: the FMU file, its SHA-256 and its GUID (what a result records of the FMUs that ran)."""
        import hashlib

        return {name: {"file": s.path.name, "sha256": hashlib.sha256(s.path.read_bytes()).hexdigest(),
                       "guid": s.md.guid} for name, s in self.slaves.items()}

    def _ref(self, ref: str) -> Tuple[str, int]:
        comp, var = _split(ref)
        if comp not in self.slaves:
            raise ValueError(f"variable reference {ref!r}: no component {comp!r}")
        return comp, self.slaves[comp].vr([var])[0]

    def close(self) -> None:
        """Free every FMU instance."""
        for s in self.slaves.values():
            try:
                s.close()
            except Exception:  # noqa: BLE001 - freeing must not mask the original error
                pass
        self.slaves = {}

    def run(self, stop_time: float, controller: Optional[Callable] = None, sample_time: Optional[float] = None,
            reference: Optional[Callable[[float], float]] = None, progress: Optional[Callable] = None) -> RunResult:
        """Simulate to stop_time; call controller(t, inputs) -> command every sample_time."""
        h = self.system.step_size
        n = int(round(stop_time / h))
        plan = self._plan(controller is not None)
        names = list(self.system.record)
        rec = np.full((len(names), n), np.nan)  # one block: the C loop writes the recorded columns
        cols = {"time": np.zeros(n), **{k: rec[j] for j, k in enumerate(names)}}
        for k in ["y_ref", "V_cmd", "solve_ms"]:
            cols[k] = np.full(n, np.nan)
        error, done, interrupted = None, 0, False
        t0 = time.perf_counter()
        try:
            self._initialize(plan, n * h)  # the stop time of the steps taken (no FMU steps past it)
            every = max(1, int(round((sample_time or h) / h))) if controller else SEGMENT
            loop = _Loop(plan, cols, rec, controller, self.slaves, self.system.coupling == "jacobi")
            per = _steps_per_level(every, loop.levels, h)
            # Jacobi: a sample's command reaches its input one step later, as an FMU's output would
            lag = 1 if controller and loop.jacobi else 0
            while done < n:
                end = min(n, done + every)
                if controller:
                    loop.sample(done * h)
                reached, failure = loop.advance(done, min(done + lag, end), h)
                for i in range(loop.levels if failure is None else 0):  # the command's staircase (1: held)
                    if controller:
                        loop.apply(i)
                    stop = end if i == loop.levels - 1 else min(end, done + lag + (i + 1) * per)
                    reached, failure = loop.advance(reached, stop, h)
                    if failure is not None:
                        break
                loop.fill(done, reached, h, reference, lag, per)
                done = reached
                if failure is not None:
                    raise failure
                if progress and done // PROGRESS_EVERY != (done - every) // PROGRESS_EVERY:
                    progress(done, n)
                if INTERRUPT.is_set():
                    raise KeyboardInterrupt
        except KeyboardInterrupt:
            interrupted = True  # `done` counts the steps recorded whole: the columns up to it are consistent
        except FMUError as err:
            interrupted = INTERRUPT.is_set()
            error = None if interrupted else str(err)
        finally:
            wall = time.perf_counter() - t0
            self.close()
        if progress:
            progress(done, n)
        result = RunResult({k: v[:done] for k, v in cols.items()}, error, wall, done)
        if interrupted:
            result.error = f"interrupted (Ctrl-C) at t = {done * h:g} s of {n * h:g} s"
            raise RunInterrupted(result)
        return result

    def _plan(self, with_controller: bool) -> "_Plan":
        """Value table, per-component I/O arrays and the slots of the recorded and measured variables."""
        ctrl = self.system.controller or {}
        rec_names = list(self.system.record)
        rec_refs = [self._ref(self.system.record[k]) for k in rec_names]
        in_names = list(ctrl.get("inputs", {}))
        in_refs = [self._ref(ctrl["inputs"][k]) for k in in_names]
        needed: Dict[str, set] = {c: set() for c in self.order}  # output vrs to read after each step
        for c in self.order:
            for _, sc, svr in self.links[c]:
                needed[sc].add(svr)
        for comp, vr in rec_refs + in_refs:
            needed[comp].add(vr)
        read = {c: sorted(v) for c, v in needed.items()}
        slot = {key: i for i, key in enumerate((c, vr) for c in self.order for vr in read[c])}
        steps = []
        for c in self.order:
            s, links = self.slaves[c], self.links[c]
            steps.append((s, s.real_io([vr for vr, _, _ in links]) if links else None,
                          [slot[(sc, svr)] for _, sc, svr in links], s.real_io(read[c]) if read[c] else None,
                          [slot[(c, vr)] for vr in read[c]]))
        out_ref = self._ref(ctrl["output"]) if with_controller else None
        return _Plan(np.zeros(len(slot)), steps, rec_names, [slot[r] for r in rec_refs], in_names,
                     [slot[r] for r in in_refs], out_ref)

    def _initialize(self, plan: "_Plan", stop_time: float) -> None:
        """Initialise every FMU with its start values and read its outputs into the value table."""
        for s, _, _, getter, out_slots in plan.steps:
            s.initialize(0.0, stop_time, self.start[s.name])
            if getter:
                for j, v in zip(out_slots, getter.get(), strict=True):
                    plan.values[j] = v


def _steps_per_level(every: int, levels: int, h: float) -> int:
    """Communication steps in each of a sample's `levels` parts, or ValueError when they do not divide it."""
    if every % levels:
        raise ValueError(f"the command moves in {levels} steps a sample, but a sample of {every} communication "
                         f"steps of {h:g} s does not divide into {levels} equal parts: choose a step size that does, "
                         f"or command_steps 1")
    return every // levels


@dataclass
class _Plan:
    """The hot path's data: one value table and flat index lists into it."""

    values: np.ndarray
    steps: list  # per component: (instance, input setter, source slots, output getter, output slots)
    rec_names: List[str]
    rec_slots: List[int]
    in_names: List[str]
    in_slots: List[int]
    out_ref: Optional[Tuple[str, int]]


SEGMENT = 100  # communication steps per call of the loop when no controller samples
PROGRESS_EVERY = 500  # steps between progress reports


class _Loop:
    """Communication steps of the master: the controller at each sample, then each FMU per step.

    The steps between samples run in C (controller.cosim.fast_loop) when it can be compiled, else here in
    Python: the same FMI calls in the same order on the same value table.
    """

    def __init__(self, plan: _Plan, cols: Dict[str, np.ndarray], rec: np.ndarray, controller, slaves,
                 jacobi: bool = False) -> None:
        self.plan, self.controller, self.jacobi = plan, controller, jacobi
        self.out_io = slaves[plan.out_ref[0]].real_io([plan.out_ref[1]]) if controller else None
        self.time_col, self.rec, self.cols = cols["time"], rec, cols
        self.command, self.solve_ms = 0.0, 0.0
        self.levels = int(getattr(controller, "command_steps", 1)) if controller else 1  # parts of a sample
        self.commands = [0.0] * self.levels
        self.fast = compiled_loop(plan.steps, plan.values, plan.rec_slots, rec, self.time_col, jacobi)
        # Gauss-Seidel: each component's inputs, step and outputs in turn; Jacobi: every input from the values
        # at the step's start, then every step, then every output
        self.groups = [plan.steps] if jacobi else [[c] for c in plan.steps]

    def sample(self, t: float) -> None:
        """Call the controller on the measured inputs (`apply` sets its command)."""
        plan, values = self.plan, self.plan.values
        meas = {name: float(values[j]) for name, j in zip(plan.in_names, plan.in_slots, strict=True)}
        tc = time.perf_counter()
        self.command = float(self.controller(t, meas))
        # a controller whose command moves over the sample in steps gives them (MPC's `levels`), else it is held
        self.commands = [float(v) for v in self.controller.levels()] if self.levels > 1 else [self.command]
        # the controller's own solve time if it reports one (MPC), else the whole call
        self.solve_ms = getattr(self.controller, "last_solve_ms", (time.perf_counter() - tc) * 1e3)

    def apply(self, i: int = 0) -> None:
        """Set the controller's command over the sample's part i on its output variable."""
        self.out_io.set([self.commands[i]])

    def advance(self, k0: int, k1: int, h: float) -> Tuple[int, Optional[FMUError]]:
        """Steps k0 .. k1-1: (the first step not done, the error that stopped them or None)."""
        if self.fast is not None:
            return self.fast.advance(k0, k1, h)
        for k in range(k0, k1):
            try:
                self._step(k, h)
            except FMUError as err:
                return k, err
        return k1, None

    def _step(self, k: int, h: float) -> None:
        """Step k: from k h to (k + 1) h (communication points free of accumulated rounding)."""
        plan, values, t = self.plan, self.plan.values, k * h
        for group in self.groups:
            for _, setter, src, _, _ in group:
                if setter:
                    setter.set([values[j] for j in src])
            for s, *_ in group:
                s.fast_step(t, h)
            for _, _, _, getter, out_slots in group:
                if getter:
                    for j, v in zip(out_slots, getter.get(), strict=True):
                        values[j] = v
        self.time_col[k] = t + h
        for r, j in enumerate(plan.rec_slots):
            self.rec[r, k] = values[j]

    def fill(self, k0: int, k1: int, h: float, reference, lag: int = 0, per: int = 1) -> None:
        """The reference, command and solve-time columns of steps k0 .. k1-1 (a sample's from k0; the command's
        part i from k0 + lag + i per)."""
        c = self.cols
        c["y_ref"][k0:k1] = [reference(k * h + h) for k in range(k0, k1)] if reference else np.nan
        if self.levels == 1:
            c["V_cmd"][k0:k1] = self.command
        else:
            part = np.clip((np.arange(k0, k1) - k0 - lag) // per, 0, self.levels - 1)
            c["V_cmd"][k0:k1] = np.asarray(self.commands)[part]
        c["solve_ms"][k0:k1] = self.solve_ms
