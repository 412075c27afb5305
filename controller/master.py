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

Stepping is Gauss-Seidel in the order of "components": before a component steps,
its connected inputs take the newest values of their sources.  Any FMI 2.0 CS FMU
can be inserted by editing the description.  The master speaks FMI only.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from controller.fmi_slave import FMUError, Slave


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
        """Build from a dict of the JSON layout (validated)."""
        if not isinstance(data, dict) or "components" not in data:
            raise ValueError("system description needs a 'components' list")
        comps = data["components"]
        names = [c.get("name") for c in comps]
        if len(set(names)) != len(names) or not all(names):
            raise ValueError(f"component names must be unique and non-empty: {names}")
        conns = [tuple(c) for c in data.get("connections", [])]
        for a, b in conns:
            for ref in (a, b):
                if _split(ref)[0] not in names:
                    raise ValueError(f"connection {a} -> {b}: no component {_split(ref)[0]!r}")
        h = float(data.get("step_size", 1e-3))
        if not (h > 0 and math.isfinite(h)):
            raise ValueError(f"step_size = {h!r} s must be finite and > 0")
        return cls(comps, conns, h, data.get("controller"), dict(data.get("record", {})), Path(base))

    def to_dict(self) -> dict:
        """The JSON layout."""
        return {"step_size": self.step_size, "components": self.components,
                "connections": [list(c) for c in self.connections], "controller": self.controller,
                "record": self.record}


@dataclass
class RunResult:
    """Recorded signals, the error that stopped the run (if any) and the wall time."""

    columns: Dict[str, np.ndarray]
    error: Optional[str]
    wall_s: float
    steps: int


class Master:
    """Gauss-Seidel co-simulation of the FMUs of a system description."""

    def __init__(self, system: SystemDescription, fmu_dir: Optional[Path] = None,
                 start_overrides: Optional[Dict[str, Dict[str, float]]] = None) -> None:
        self.system = system
        base = Path(fmu_dir) if fmu_dir is not None else system.base
        self.slaves: Dict[str, Slave] = {}
        self.order = [c["name"] for c in system.components]
        self.start = {c["name"]: {**c.get("start", {}), **(start_overrides or {}).get(c["name"], {})}
                      for c in system.components}
        try:
            for c in system.components:
                self.slaves[c["name"]] = Slave(base / c["fmu"], c["name"])
        except Exception:
            self.close()
            raise
        # inputs of each component: (input vr, source component, source vr)
        self.links: Dict[str, List[Tuple[int, str, int]]] = {n: [] for n in self.order}
        for src, dst in system.connections:
            sc, sv = _split(src)
            dc, dv = _split(dst)
            self.links[dc].append((self.slaves[dc].vr([dv])[0], sc, self.slaves[sc].vr([sv])[0]))
        self.values: Dict[Tuple[str, int], float] = {}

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
        ctrl = self.system.controller or {}
        every = max(1, int(round((sample_time or h) / h))) if controller else 0
        rec_names = list(self.system.record)
        rec_refs = [self._ref(self.system.record[k]) for k in rec_names]
        in_names = list(ctrl.get("inputs", {}))
        in_refs = [self._ref(ctrl["inputs"][k]) for k in in_names]
        out_ref = self._ref(ctrl["output"]) if controller else None
        # which output vrs to read after each component's step
        needed: Dict[str, set] = {c: set() for c in self.order}
        for c in self.order:
            for _, sc, svr in self.links[c]:
                needed[sc].add(svr)
        for comp, vr in rec_refs + in_refs:
            needed[comp].add(vr)
        read = {c: sorted(v) for c, v in needed.items()}
        cols = {"time": np.zeros(n)}
        for k in rec_names + ["y_ref", "V_cmd", "solve_ms"]:
            cols[k] = np.full(n, np.nan)
        error = None
        t0 = time.perf_counter()
        done = 0
        command, solve_ms = 0.0, 0.0
        try:
            for c in self.order:
                self.slaves[c].initialize(0.0, stop_time, self.start[c])
                if read[c]:
                    for vr, v in zip(read[c], self.slaves[c].get_real_vr(read[c])):
                        self.values[(c, vr)] = v
            for k in range(n):
                t = k * h
                if controller and k % every == 0:
                    meas = {name: self.values[ref] for name, ref in zip(in_names, in_refs)}
                    tc = time.perf_counter()
                    command = float(controller(t, meas))
                    solve_ms = (time.perf_counter() - tc) * 1e3
                    self.slaves[out_ref[0]].set_real_vr([out_ref[1]], [command])
                for c in self.order:
                    s = self.slaves[c]
                    links = self.links[c]
                    if links:
                        s.set_real_vr([vr for vr, _, _ in links], [self.values[(sc, svr)] for _, sc, svr in links])
                    s.step(h, t)  # communication points k h, free of accumulated rounding
                    if read[c]:
                        for vr, v in zip(read[c], s.get_real_vr(read[c])):
                            self.values[(c, vr)] = v
                cols["time"][k] = t + h
                for name, ref in zip(rec_names, rec_refs):
                    cols[name][k] = self.values[ref]
                cols["y_ref"][k] = reference(t + h) if reference else np.nan
                cols["V_cmd"][k] = command
                cols["solve_ms"][k] = solve_ms
                done = k + 1
                if progress and k % 500 == 0:
                    progress(done, n)
        except FMUError as err:
            error = str(err)
        finally:
            wall = time.perf_counter() - t0
            self.close()
        if progress:
            progress(done, n)
        return RunResult({k: v[:done] for k, v in cols.items()}, error, wall, done)
