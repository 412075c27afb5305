"""The thesis's benches as SSPs, written at build time.

Open loop, one SSP per thesis experiment (`SSP_FILES`): driver -> IPMC -> laser sensor; OpenLoopBench.ssp
runs the 171.4 mV step, OpenLoopBench_sine.ssp the 0.6 Hz sine.  Closed loop (`CLOSED_LOOP_FILES`), every FMU
native: VoltageDriver_native -> IPMC_native -> LaserSensor_native -> IPMC_MPC -> driver, on the nominal bench of
models.experiments, tracking the 4.5 mm step or the 3 mm, 0.6 Hz sine.

Each SSP runs as shipped, in any SSP host: the FMU copies inside it are built with the bench's values as start
values, so a host that applies no parameter binding (fmpy.ssp, which ignores them) runs the experiment too.
The same values are also declared the SSP way: parameter connectors on the component, bound at component level
to resources/<component>_<experiment>.ssv (names relative to the component), for hosts that read bindings
(libcosim, Ecos, OMSimulator).  Running the open-loop ones is `controller.experiments.open_loop`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List, NamedTuple, Tuple
from xml.sax.saxutils import quoteattr

from ipmc_fmu.models.experiments import CLOSED_LOOP, EXPERIMENTS, NOMINAL_BENCH, STEP_SIZE, jacobi_delays, reading_delay

from .archive import Archive

SSP_FILES = {"step": "OpenLoopBench.ssp", "sine": "OpenLoopBench_sine.ssp"}
CLOSED_LOOP_FILES = {"step": "ClosedLoop_step.ssp", "sine": "ClosedLoop_sine.ssp"}
Connector = Tuple[str, str, str]  # name, kind, SSP type
Values = Dict[str, Tuple[str, float]]  # parameter name -> (SSP type, value)

DRIVER = ("VoltageDriver.fmu", [("V_cmd", "input", "Real"), ("V", "output", "Real")])
PLANT = [("V", "input", "Real"), ("i", "output", "Real"), ("y_tip", "output", "Real"),
         ("v_shunt", "output", "Real")]
SENSOR = ("LaserSensor.fmu", [("y", "input", "Real"), ("y_meas", "output", "Real"), ("v_out", "output", "Real"),
                              ("in_range", "output", "Boolean")])
MPC = ("IPMC_MPC.fmu", [("y_meas", "input", "Real"), ("v_shunt", "input", "Real"), ("V_cmd", "output", "Real"),
                        ("t_sample", "output", "Real"), ("solves", "output", "Integer"),
                        ("solver_failures", "output", "Integer")])
OPEN_LOOP_COMPONENTS = {"driver": (DRIVER[0], DRIVER[1][1:]),  # V_cmd unconnected: waveform mode
                        "ipmc": ("IPMC.fmu", PLANT), "sensor": SENSOR}
OPEN_LOOP_CONNECTIONS = [("driver", "V", "ipmc", "V"), ("ipmc", "y_tip", "sensor", "y")]
# every FMU of the closed loop native: the SSP runs where no Python is
CLOSED_LOOP_COMPONENTS = {"driver": ("VoltageDriver_native.fmu", DRIVER[1]), "ipmc": ("IPMC_native.fmu", PLANT),
                          "sensor": ("LaserSensor_native.fmu", SENSOR[1]), "mpc": MPC}
CLOSED_LOOP_CONNECTIONS = [("mpc", "V_cmd", "driver", "V_cmd"), ("driver", "V", "ipmc", "V"),
                           ("ipmc", "y_tip", "sensor", "y"), ("sensor", "y_meas", "mpc", "y_meas"),
                           ("ipmc", "v_shunt", "mpc", "v_shunt")]
MPC_SCENARIOS = {"step": 1, "sine": 2}  # IPMC_MPC.fmu's `scenario` (fmu_src/build/ipmc_mpc.py SCENARIOS)


class Bench(NamedTuple):
    """One SSP: its name, components (name -> FMU file, connectors), connections, stop time, bound values."""

    name: str
    description: str
    components: Dict[str, Tuple[str, List[Connector]]]
    connections: List[Tuple[str, str, str, str]]
    stop_time: float
    values: Dict[str, Values]  # component -> its parameter values (start values of its FMU copy too)


def _typed(start: Dict[str, float]) -> Values:
    return {k: ("Integer" if isinstance(v, int) and not isinstance(v, bool) else "Real", v) for k, v in start.items()}


def open_loop_bench(experiment: str) -> Bench:
    """Driver (in the experiment's waveform) -> IPMC -> laser sensor."""
    driver = {name.split(".", 1)[1]: tv for name, tv in EXPERIMENTS[experiment]["parameters"].items()
              if name.startswith("driver.")}
    return Bench("OpenLoopBench", f"DAQ analog output -> IPMC strip -> laser displacement sensor ({experiment})",
                 OPEN_LOOP_COMPONENTS, OPEN_LOOP_CONNECTIONS, EXPERIMENTS[experiment]["stop_time"], {"driver": driver})


def mpc_start(scenario: str) -> Dict[str, float]:
    """IPMC_MPC.fmu's start values that generate a closed-loop scenario's reference inside it."""
    kind, amplitude, frequency = CLOSED_LOOP[scenario]["reference"]
    delays = {f"delay_{k}": v for k, v in jacobi_delays(COMM_STEP).items() if v}  # every SSP host steps Jacobi
    # with learn = 1 the layer takes out the reading's delay behind the tip (every SSP host steps Jacobi)
    lag = {"sensor_lag": reading_delay(NOMINAL_BENCH["sensor"], COMM_STEP, jacobi=True)} if kind == "sine" else {}
    return {"scenario": MPC_SCENARIOS[kind], "amplitude": amplitude,
            **({"frequency": frequency} if kind == "sine" else {}), **delays, **lag,
            "R_series": NOMINAL_BENCH["ipmc"]["R_series"]}  # the controller predicts through the bench's shunt


def closed_loop_bench(scenario: str) -> Bench:
    """The nominal bench with IPMC_MPC.fmu closing the loop on the scenario."""
    values = {name: _typed(start) for name, start in NOMINAL_BENCH.items()}
    values["mpc"] = _typed(mpc_start(scenario))
    return Bench("ClosedLoop", f"IPMC_MPC -> DAQ analog output -> IPMC strip -> laser sensor -> IPMC_MPC ({scenario})",
                 CLOSED_LOOP_COMPONENTS, CLOSED_LOOP_CONNECTIONS, CLOSED_LOOP[scenario]["stop_time"], values)


def start_values(bench: Bench, component: str) -> Dict[str, float]:
    """A component's bound values as start values of its FMU copy."""
    return {name: (int(v) if t == "Integer" else float(v)) for name, (t, v) in bench.values.get(component, {}).items()}


def driver_defaults(experiment: str) -> Dict[str, float]:
    """The start values of the VoltageDriver.fmu inside the experiment's open-loop SSP."""
    return start_values(open_loop_bench(experiment), "driver")


def _ssv_name(component: str, experiment: str) -> str:
    return f"resources/{component}_{experiment}.ssv"


def _component(bench: Bench, name: str, experiment: str) -> str:
    fmu, connectors = bench.components[name]
    values = bench.values.get(name, {})
    connectors = connectors + [(p, "parameter", t) for p, (t, _) in values.items()]
    conns = "\n".join(f'          <ssd:Connector name="{c}" kind="{k}"><ssc:{t}/></ssd:Connector>'
                      for c, k, t in connectors)
    binding = (f'\n        <ssd:ParameterBindings>\n          <ssd:ParameterBinding '
               f'source="{_ssv_name(name, experiment)}"/>\n        </ssd:ParameterBindings>' if values else "")
    return (f'      <ssd:Component name="{name}" type="application/x-fmu-sharedlibrary" source="resources/{fmu}">\n'
            f"        <ssd:Connectors>\n{conns}\n        </ssd:Connectors>{binding}\n      </ssd:Component>")


def _ssd(bench: Bench, experiment: str) -> str:
    comps = "\n".join(_component(bench, name, experiment) for name in bench.components)
    links = "\n".join(f'      <ssd:Connection startElement="{a}" startConnector="{b}" endElement="{c}" '
                      f'endConnector="{d}"/>' for a, b, c, d in bench.connections)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:oms="https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd" version="1.0"
    name="{bench.name}" generationTool="ipmc-fmu">
  <ssd:System name="{bench.name}" description={quoteattr(bench.description)}>
    <ssd:Elements>
{comps}
    </ssd:Elements>
    <ssd:Connections>
{links}
    </ssd:Connections>
{OMS_MASTER}
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="{bench.stop_time}">
{OMS_EXPERIMENT.format(name=bench.name)}
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""


COMM_STEP = STEP_SIZE  # s, the communication step of the benches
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
          <oms:SimulationInformation resultFile="{name}_res.csv" loggingInterval="0" bufferSize="10"
              signalFilter=".*"/>
        </oms:Annotations>
      </ssc:Annotation>
    </ssd:Annotations>"""


def _ssv(name: str, values: Values) -> str:
    params = "\n".join(f'    <ssv:Parameter name={quoteattr(p)}><ssv:{t} value="{v}"/></ssv:Parameter>'
                       for p, (t, v) in values.items())
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0"
    name="{name}">
  <ssv:Parameters>
{params}
  </ssv:Parameters>
</ssv:ParameterSet>
"""


def write_ssp(path: Path, bench: Bench, experiment: str, fmus: Dict[str, Path]) -> Path:
    """Write one SSP of bench at path; fmus: the FMU file of each component (copies with the bench's values)."""
    with Archive(path) as z:  # never a half-written SSP
        z.add("SystemStructure.ssd", _ssd(bench, experiment))
        for name, values in bench.values.items():
            z.add(_ssv_name(name, experiment), _ssv(f"{name}_{experiment}", values))
        z.add_files((f"resources/{fmu}", fmus[name]) for name, (fmu, _) in bench.components.items())
    return path


def write_ssps(dist: Path, drivers: Dict[str, Path]) -> List[Path]:
    """Write dist/<SSP_FILES[e]> for each experiment e of drivers from the FMUs in dist and drivers[e] (its driver)."""
    dist = Path(dist)
    out = []
    for experiment, driver in drivers.items():
        bench = open_loop_bench(experiment)
        fmus = {name: driver if name == "driver" else dist / fmu for name, (fmu, _) in bench.components.items()}
        out.append(write_ssp(dist / SSP_FILES[experiment], bench, experiment, fmus))
    return out
