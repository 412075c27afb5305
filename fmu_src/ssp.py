"""The open-loop bench of thesis chapter 5 as SSPs, written at build time: driver -> IPMC -> laser sensor.

One SSP per thesis experiment (`SSP_FILES`): OpenLoopBench.ssp runs the 171.4 mV step,
OpenLoopBench_sine.ssp the 0.6 Hz sine.  Each runs as shipped, in any SSP host: its
VoltageDriver.fmu is built with the experiment's waveform as start values, so a host that
applies no parameter binding (fmpy.ssp, which ignores them) runs the experiment too.  The same
values are also declared the SSP way: parameter connectors on the driver, bound at component
level to resources/driver_<experiment>.ssv (names relative to the driver), for hosts that read
bindings (libcosim, Ecos).  Running one is `controller.experiments.open_loop`.
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Dict, List, Tuple
from xml.sax.saxutils import quoteattr

from models.experiments import EXPERIMENTS

SSP_FILES = {"step": "OpenLoopBench.ssp", "sine": "OpenLoopBench_sine.ssp"}
# component -> (FMU file, [(connector, kind, type)])
COMPONENTS: Dict[str, Tuple[str, list]] = {
    "driver": ("VoltageDriver.fmu", [("V", "output", "Real")]),  # V_cmd unconnected: waveform mode
    "ipmc": ("IPMC.fmu", [("V", "input", "Real"), ("i", "output", "Real"), ("y_tip", "output", "Real"),
                          ("v_shunt", "output", "Real")]),
    "sensor": ("LaserSensor.fmu", [("y", "input", "Real"), ("y_meas", "output", "Real"), ("v_out", "output", "Real"),
                                   ("in_range", "output", "Boolean")]),
}
CONNECTIONS = [("driver", "V", "ipmc", "V"), ("ipmc", "y_tip", "sensor", "y")]


def driver_start(experiment: str) -> Dict[str, Tuple[str, float]]:
    """The driver's parameters of a thesis experiment: name -> (SSP type, value)."""
    return {name.split(".", 1)[1]: tv for name, tv in EXPERIMENTS[experiment]["parameters"].items()
            if name.startswith("driver.")}


def driver_defaults(experiment: str) -> Dict[str, float]:
    """The same as start values of the VoltageDriver.fmu inside the experiment's SSP."""
    return {name: (int(v) if t == "Integer" else float(v)) for name, (t, v) in driver_start(experiment).items()}


def _component(name: str, experiment: str) -> str:
    fmu, connectors = COMPONENTS[name]
    if name == "driver":
        connectors = connectors + [(p, "parameter", t) for p, (t, _) in driver_start(experiment).items()]
    conns = "\n".join(f'          <ssd:Connector name="{c}" kind="{k}"><ssc:{t}/></ssd:Connector>'
                      for c, k, t in connectors)
    binding = (f'\n        <ssd:ParameterBindings>\n          <ssd:ParameterBinding '
               f'source="resources/driver_{experiment}.ssv"/>\n        </ssd:ParameterBindings>' if name == "driver" else "")
    return (f'      <ssd:Component name="{name}" type="application/x-fmu-sharedlibrary" source="resources/{fmu}">\n'
            f"        <ssd:Connectors>\n{conns}\n        </ssd:Connectors>{binding}\n      </ssd:Component>")


def _ssd(experiment: str) -> str:
    comps = "\n".join(_component(name, experiment) for name in COMPONENTS)
    links = "\n".join(f'      <ssd:Connection startElement="{a}" startConnector="{b}" endElement="{c}" '
                      f'endConnector="{d}"/>' for a, b, c, d in CONNECTIONS)
    stop = EXPERIMENTS[experiment]["stop_time"]
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:oms="https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd" version="1.0"
    name="OpenLoopBench" generationTool="ipmc-fmu">
  <ssd:System name="OpenLoopBench" description="DAQ analog output -> IPMC strip -> laser displacement sensor ({experiment})">
    <ssd:Elements>
{comps}
    </ssd:Elements>
    <ssd:Connections>
{links}
    </ssd:Connections>
{OMS_MASTER}
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="{stop}">
{OMS_EXPERIMENT}
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""


COMM_STEP = 1e-3  # s, the communication step of the benches
# OMSimulator reads its master algorithm and result settings from these annotations and refuses an SSD whose root
# system has none ("[NewSystem] internal error"); other hosts ignore them (SSP 1.0, section 5.3 annotations)
OMS_MASTER = f"""    <ssd:Annotations>
      <ssc:Annotation type="org.openmodelica">
        <oms:Annotations>
          <oms:SimulationInformation>
            <oms:FixedStepMaster description="oms-ma" stepSize="{COMM_STEP}" absoluteTolerance="1e-06"
                relativeTolerance="1e-06"/>
          </oms:SimulationInformation>
        </oms:Annotations>
      </ssc:Annotation>
    </ssd:Annotations>"""
OMS_EXPERIMENT = """    <ssd:Annotations>
      <ssc:Annotation type="org.openmodelica">
        <oms:Annotations>
          <oms:SimulationInformation resultFile="OpenLoopBench_res.csv" loggingInterval="0" bufferSize="10"
              signalFilter=".*"/>
        </oms:Annotations>
      </ssc:Annotation>
    </ssd:Annotations>"""


def _ssv(experiment: str) -> str:
    params = "\n".join(f'    <ssv:Parameter name={quoteattr(p)}><ssv:{t} value="{v}"/></ssv:Parameter>'
                       for p, (t, v) in driver_start(experiment).items())
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0"
    name="driver_{experiment}">
  <ssv:Parameters>
{params}
  </ssv:Parameters>
</ssv:ParameterSet>
"""


def write_ssps(dist: Path, drivers: Dict[str, Path]) -> List[Path]:
    """Write dist/<SSP_FILES[e]> for each experiment e from the FMUs in dist and drivers[e] (its driver FMU)."""
    dist = Path(dist)
    out = []
    for experiment, ssp_name in SSP_FILES.items():
        path = dist / ssp_name
        partial = path.with_name(path.name + ".partial")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", _ssd(experiment))
            z.writestr(f"resources/driver_{experiment}.ssv", _ssv(experiment))
            for name, (fmu, _) in COMPONENTS.items():
                z.write(drivers[experiment] if name == "driver" else dist / fmu, f"resources/{fmu}")
        partial.replace(path)  # never leave a half-written SSP behind
        out.append(path)
    return out
