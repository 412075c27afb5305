"""The open-loop bench of thesis chapter 5 as an SSP, written at build time: driver -> IPMC -> laser sensor.

`build_ssp` writes dist/OpenLoopBench.ssp (SSP 1.0: SystemStructure.ssd, the three FMUs
and one parameter set per thesis experiment in resources/).  Running it is
`controller.experiments.open_loop`.
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Dict, Tuple
from xml.sax.saxutils import quoteattr

from models.experiments import EXPERIMENTS

SSP_NAME = "OpenLoopBench.ssp"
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
