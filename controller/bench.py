"""The open-loop bench of thesis chapter 5 as an SSP: driver -> IPMC -> laser sensor.

`build_ssp` writes dist/OpenLoopBench.ssp (SSP 1.0: SystemStructure.ssd, the three
FMUs and one parameter set per thesis experiment in resources/).  `run_bench` runs
an experiment with fmpy's SSP simulator and writes results.csv and a plot.
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Dict, Tuple
from xml.sax.saxutils import quoteattr

import numpy as np

from controller.results import write_csv

SSP_NAME = "OpenLoopBench.ssp"
STEP_SIZE = 1e-3

# Thesis experiments (section 5.5): the 171.4 mV step (Fig. 25) and the 150 mV, 0.6 Hz sine (Figs. 26-27).
EXPERIMENTS: Dict[str, Dict] = {
    "step": {"stop_time": 40.0, "parameters": {"driver.mode": ("Integer", 1), "driver.amplitude": ("Real", 0.1714),
                                               "driver.start_time": ("Real", 0.0)}},
    "sine": {"stop_time": 20.0, "parameters": {"driver.mode": ("Integer", 2), "driver.amplitude": ("Real", 0.150),
                                               "driver.frequency": ("Real", 0.6),
                                               "driver.start_time": ("Real", 0.0)}},
}

# component -> (FMU file, [(connector, kind)])
COMPONENTS: Dict[str, Tuple[str, list]] = {
    "driver": ("VoltageDriver.fmu", [("V", "output")]),  # V_cmd unconnected: waveform mode
    "ipmc": ("IPMC.fmu", [("V", "input"), ("i", "output"), ("y_tip", "output"), ("v_shunt", "output")]),
    "sensor": ("LaserSensor.fmu", [("y", "input"), ("y_meas", "output"), ("v_out", "output"),
                                   ("in_range", "output")]),
}
CONNECTIONS = [("driver", "V", "ipmc", "V"), ("ipmc", "y_tip", "sensor", "y")]


def _ssd(default: str) -> str:
    comps = []
    for name, (fmu, connectors) in COMPONENTS.items():
        conns = "\n".join(
            f'          <ssd:Connector name="{c}" kind="{k}"><ssc:{"Boolean" if c == "in_range" else "Real"}/>'
            f"</ssd:Connector>" for c, k in connectors)
        comps.append(f'      <ssd:Component name="{name}" type="application/x-fmu-sharedlibrary" '
                     f'source="resources/{fmu}">\n        <ssd:Connectors>\n{conns}\n        </ssd:Connectors>\n'
                     f"      </ssd:Component>")
    links = "\n".join(f'      <ssd:Connection startElement="{a}" startConnector="{b}" endElement="{c}" '
                      f'endConnector="{d}"/>' for a, b, c, d in CONNECTIONS)
    stop = EXPERIMENTS[default]["stop_time"]
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" version="1.0" name="OpenLoopBench"
    generationTool="ipmc-fmu">
  <ssd:System name="OpenLoopBench" description="DAQ analog output -> IPMC strip -> laser displacement sensor">
    <ssd:ParameterBindings>
      <ssd:ParameterBinding source="resources/{default}.ssv"/>
    </ssd:ParameterBindings>
    <ssd:Elements>
{chr(10).join(comps)}
    </ssd:Elements>
    <ssd:Connections>
{links}
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="{stop}"/>
</ssd:SystemStructureDescription>
"""


def _ssv(name: str) -> str:
    params = "\n".join(f'    <ssv:Parameter name={quoteattr(p)}><ssv:{t} value="{v}"/></ssv:Parameter>'
                       for p, (t, v) in EXPERIMENTS[name]["parameters"].items())
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0"
    name="{name}">
  <ssv:Parameters>
{params}
  </ssv:Parameters>
</ssv:ParameterSet>
"""


def build_ssp(dist: Path) -> Path:
    """Write dist/OpenLoopBench.ssp from the FMUs already in dist."""
    dist = Path(dist)
    out = dist / SSP_NAME
    partial = out.with_name(out.name + ".partial")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", _ssd("step"))
        for name in EXPERIMENTS:
            z.writestr(f"resources/{name}.ssv", _ssv(name))
        for fmu, _ in COMPONENTS.values():
            z.write(dist / fmu, f"resources/{fmu}")
    partial.replace(out)
    return out


def parameter_set(ssp: Path, experiment: str):
    """The fmpy ParameterSet of a thesis experiment shipped inside the SSP."""
    from fmpy.ssp.ssd import read_ssv

    if experiment not in EXPERIMENTS:
        raise ValueError(f"experiment {experiment!r} is unknown; choose one of {', '.join(EXPERIMENTS)}")
    return read_ssv(str(ssp), resource=f"resources/{experiment}.ssv")


def simulate(ssp: Path, experiment: str, stop_time: float = None, step_size: float = STEP_SIZE) -> Dict[str, np.ndarray]:
    """Run a thesis experiment on the SSP with fmpy.ssp.simulate_ssp; return columns by connector path."""
    from fmpy.ssp.simulation import simulate_ssp

    stop = EXPERIMENTS[experiment]["stop_time"] if stop_time is None else stop_time
    res = simulate_ssp(str(ssp), stop_time=stop, step_size=step_size, parameter_set=parameter_set(ssp, experiment))
    return {n: np.asarray(res[n], dtype=float) for n in res.dtype.names}


def run_bench(ssp: Path, experiment: str, out_dir: Path, stop_time: float = None) -> Dict[str, Path]:
    """Simulate a thesis experiment and write results.csv and bench.png (thesis Figs. 25/27 layout)."""
    from controller.plots import plot_bench

    res = simulate(ssp, experiment, stop_time)
    # simulate_ssp stores the values at the start of each step; shift to the end-of-step times
    cols = {"time": res["time"] + STEP_SIZE, "V": res["driver.V"], "i": res["ipmc.i"], "y_tip": res["ipmc.y_tip"],
            "y_meas": res["sensor.y_meas"], "v_out": res["sensor.v_out"], "in_range": res["sensor.in_range"]}
    out_dir = Path(out_dir)
    csv = write_csv(out_dir / "results.csv", cols)
    png = plot_bench(cols, out_dir / "bench.png", title=f"Open-loop bench: {experiment} (thesis section 5.5)")
    return {"csv": csv, "png": png}
