"""Python FMUs that share a host process: any mix of this project's FMUs, of different builds, beside a host that
imported the project itself, each gives the numbers it gives alone, and a freed FMU leaves nothing in the host.

Every case runs in a child process (fmpy, or the C host tests/c_host/shared_host.c), as a user's notebook or tool
would load the FMUs; the reference numbers come from each FMU alone in a process of its own.
"""
from __future__ import annotations

import itertools
import json
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path
from typing import Dict, List

import pytest
from hosts import unpack

ROOT = Path(__file__).resolve().parent.parent
SHARED_HOST = ROOT / "tests" / "c_host" / "shared_host.c"
# (input, value, output) of each Python FMU: the step each one is given
PROBES = {"IPMC": ("V", 0.1714, "y_tip"), "LaserSensor": ("y", 1.0e-3, "y_meas"), "VoltageDriver": ("V_cmd", 0.5, "V")}
STEPS, DT = 50, 1e-3

# The child: runs FMUs through fmpy, alone one after the other ("seq", each freed before the next) or all at once
# ("sim"), and reports each one's output history as float.hex (bits), and what it left in sys.path / sys.modules.
CHILD = textwrap.dedent("""
    import json, sys
    spec = json.loads(sys.argv[1])
    for name in spec.get("host_imports", []):
        __import__(name)
    before_path, before_mods = list(sys.path), set(sys.modules)
    host_mods = {name: sys.modules[name] for name in spec.get("host_imports", [])}
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    import shutil
    base_path, base_mods = list(sys.path), set(sys.modules)

    def open_fmu(k, fmu):
        md = read_model_description(fmu["path"])
        vr = {v.name: v.valueReference for v in md.modelVariables}
        d = extract(fmu["path"])
        s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="fmu%d" % k)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        return {"slave": s, "dir": d, "vin": vr[fmu["input"]], "vout": vr[fmu["output"]], "value": fmu["value"],
                "out": []}

    def step(f, k):
        f["slave"].setReal([f["vin"]], [f["value"]])
        f["slave"].doStep(currentCommunicationPoint=k * spec["dt"], communicationStepSize=spec["dt"])
        f["out"].append(f["slave"].getReal([f["vout"]])[0].hex())

    def close(f):
        f["slave"].terminate()
        f["slave"].freeInstance()
        shutil.rmtree(f["dir"], ignore_errors=True)

    results = []
    if spec["mode"] == "seq":
        for k, fmu in enumerate(spec["fmus"]):
            f = open_fmu(k, fmu)
            for n in range(spec["steps"]):
                step(f, n)
            close(f)
            results.append(f["out"])
    else:
        fs = [open_fmu(k, fmu) for k, fmu in enumerate(spec["fmus"])]
        for n in range(spec["steps"]):
            for f in fs:
                step(f, n)
        for f in fs:
            close(f)
        results = [f["out"] for f in fs]
    left_mods = sorted(m for m in set(sys.modules) - base_mods
                       if "_" in m and (m.split(".")[0].startswith(("ipmc_fmu_", "pythonfmu_"))
                                        or any(m.startswith(s) for s in ("ipmc_", "laser_sensor_", "voltage_driver_"))))
    print(json.dumps({"out": results, "path_added": [p for p in sys.path if p not in base_path],
                      "modules_left": left_mods,
                      "host_modules_kept": all(sys.modules.get(n) is m for n, m in host_mods.items()),
                      "pythonfmu": getattr(sys.modules.get("pythonfmu"), "__file__", None)}))
""")


def child(fmus: List[dict], mode: str, host_imports=(), extra_path: str = "") -> dict:
    """Run the FMUs in a fresh fmpy process; its report."""
    spec = {"fmus": fmus, "mode": mode, "steps": STEPS, "dt": DT, "host_imports": list(host_imports)}
    env = None
    if extra_path:
        import os

        env = {**os.environ, "PYTHONPATH": extra_path}
    r = subprocess.run([sys.executable, "-c", CHILD, json.dumps(spec)], capture_output=True, text=True,
                       timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def probe(path: Path, kind: str) -> dict:
    """The child's description of one FMU and the step it is given."""
    inp, value, out = PROBES[kind]
    return {"path": str(path), "input": inp, "value": value, "output": out}


@pytest.fixture(scope="module")
def alone(fmu_dir) -> Dict[str, List[str]]:
    """Each Python FMU's output history, alone in a process of its own (the reference bits)."""
    return {kind: child([probe(fmu_dir / f"{kind}.fmu", kind)], "seq")["out"][0] for kind in PROBES}


@pytest.mark.slow  # a dozen child processes
@pytest.mark.parametrize("mode", ["seq", "sim"])
def test_every_ordered_pair_of_the_python_fmus_in_one_fmpy_process_gives_each_its_own_bits(fmu_dir, alone, mode):
    """LaserSensor then VoltageDriver (the README's first notebook) and every other order, one after the other (the
    first freed) and at the same time: each FMU's outputs are the bits it gives alone, and nothing is left behind."""
    for a, b in itertools.permutations(PROBES, 2):
        rep = child([probe(fmu_dir / f"{a}.fmu", a), probe(fmu_dir / f"{b}.fmu", b)], mode)
        assert rep["out"] == [alone[a], alone[b]], (a, b, mode)
        assert rep["path_added"] == [] and rep["modules_left"] == [], (a, b, rep["path_added"], rep["modules_left"])


def test_a_host_that_imported_the_project_pythonfmu_and_its_own_models_is_not_disturbed(fmu_dir, alone, tmp_path):
    """The host's own `models` and `controller` packages, the installed ipmc_fmu and pythonfmu stay what the host
    imported, the FMU computes with its own copy (the same bits as alone), and the host's pythonfmu stays its own."""
    for name in ("models", "controller"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("OWN = True\n")
    rep = child([probe(fmu_dir / "IPMC.fmu", "IPMC"), probe(fmu_dir / "VoltageDriver.fmu", "VoltageDriver")], "sim",
                host_imports=["models", "controller", "ipmc_fmu.models.stepper", "pythonfmu"], extra_path=str(tmp_path))
    assert rep["out"] == [alone["IPMC"], alone["VoltageDriver"]]
    assert rep["host_modules_kept"]
    assert "resources" not in (rep["pythonfmu"] or ""), rep["pythonfmu"]
    assert rep["path_added"] == [] and rep["modules_left"] == []


def _rebuilt(fmu: Path, dest: Path, patch) -> Path:
    """fmu as a build of other code would be: its resources' names un-tagged, patch(name, text) applied to every
    Python file, and the build's renaming (fmu_src/build/isolation.py) done again."""
    from ipmc_fmu.fmu_src.build.archive import Archive
    from ipmc_fmu.fmu_src.build.isolation import isolate

    with zipfile.ZipFile(fmu) as z:
        members = {i.filename: z.read(i.filename) for i in z.infolist() if not i.is_dir()}
    slave = members["resources/slavemodule.txt"].decode().strip()
    tag = slave.rsplit("_", 1)[1]
    raw = {}
    for name, data in members.items():
        name = name.replace(f"_{tag}", "")
        if name.endswith(".py"):
            data = patch(name, data.decode().replace(f"_{tag}", "")).encode()
        raw[name.replace(f"resources/{slave.rsplit('_', 1)[0]}.py", f"resources/{slave.rsplit('_', 1)[0]}_0.py")] = data
    raw["resources/slavemodule.txt"] = f"{slave.rsplit('_', 1)[0]}_0\n".encode()
    out = dest / fmu.name
    with Archive(out) as z:
        for name, data in sorted(isolate(raw).items()):
            z.add(name, data)
    return out


@pytest.mark.slow  # a dozen child processes
def test_an_ipmc_fmu_of_other_code_beside_the_current_one_computes_with_its_own(fmu_dir, alone, tmp_path):
    """A copy of IPMC.fmu whose models differ (here its tip law scaled by 1.25, as another version of the project
    would differ) loaded with the current one, at once and one after the other: each gives its own numbers."""
    def scaled(name: str, text: str) -> str:
        if name.endswith("models/mechanical.py"):
            text += "\n_quasi_static_tip = quasi_static_tip\n" \
                    "def quasi_static_tip(*a, **k):\n    return 1.25 * _quasi_static_tip(*a, **k)\n"
        return text

    other = _rebuilt(fmu_dir / "IPMC.fmu", tmp_path, scaled)
    other_alone = child([probe(other, "IPMC")], "seq")["out"][0]
    assert other_alone != alone["IPMC"]  # the patch changes the numbers, else this test proves nothing
    for mode in ("seq", "sim"):
        rep = child([probe(fmu_dir / "IPMC.fmu", "IPMC"), probe(other, "IPMC")], mode)
        assert rep["out"] == [alone["IPMC"], other_alone], mode
        rep = child([probe(other, "IPMC"), probe(fmu_dir / "IPMC.fmu", "IPMC")], mode)
        assert rep["out"] == [other_alone, alone["IPMC"]], mode


@pytest.mark.slow  # a dozen child processes
def test_two_ipmc_fmus_of_different_parameter_sets_at_once(fmu_dir, alone, tmp_path):
    """IPMC.fmu built for another strip (other defaults) beside the Table 1 one: each its own numbers."""
    from ipmc_fmu.fmu_src.build.dist import build_ipmc

    other = build_ipmc(tmp_path, start={"R_p": 60.0, "k_y": 3.0})
    other_alone = child([probe(other, "IPMC")], "seq")["out"][0]
    assert other_alone != alone["IPMC"]
    rep = child([probe(fmu_dir / "IPMC.fmu", "IPMC"), probe(other, "IPMC")], "sim")
    assert rep["out"] == [alone["IPMC"], other_alone]


@pytest.mark.slow  # a dozen child processes
def test_simulate_ssp_after_a_plain_simulate_fmu(fmu_dir):
    """fmpy's simulate_ssp of the open-loop bench (its three Python FMUs) in a process that ran IPMC.fmu before
    gives the bench's numbers of a fresh process."""
    script = textwrap.dedent(f"""
        import json
        from fmpy import simulate_fmu
        from fmpy.ssp.simulation import simulate_ssp
        if {{first}}:
            simulate_fmu({str(fmu_dir / "LaserSensor.fmu")!r}, stop_time=0.01, step_size=1e-3)
            simulate_fmu({str(fmu_dir / "IPMC.fmu")!r}, stop_time=0.01, step_size=1e-3)
        r = simulate_ssp({str(fmu_dir / "OpenLoopBench.ssp")!r}, stop_time=0.2, step_size=1e-3)
        print(json.dumps([float(v).hex() for v in r[r.dtype.names[-1]]]))
    """)
    runs = []
    for first in (False, True):
        r = subprocess.run([sys.executable, "-c", script.replace("{first}", str(first))], capture_output=True,
                           text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
        runs.append(json.loads(r.stdout.strip().splitlines()[-1]))
    assert runs[0] == runs[1] and len(runs[0]) > 100


@pytest.fixture(scope="module")
def shared_host(tmp_path_factory) -> Path:
    """tests/c_host/shared_host.c compiled for this machine."""
    if shutil.which("cc") is None:
        pytest.skip("no C compiler (cc) for the C host")
    exe = tmp_path_factory.mktemp("shared_host") / "shared_host"
    subprocess.run(["cc", "-O2", "-Wall", "-o", str(exe), str(SHARED_HOST), "-ldl", "-lpthread"], check=True)
    return exe


def _spec(fmu: Path, kind: str, dest: Path) -> str:
    """The C host's FMU argument: the FMU extracted into dest."""
    guid, vrs = unpack(fmu, dest)
    inp, value, out = PROBES[kind]
    return f"{dest},{fmu.stem},{guid},{vrs[inp]},{value!r},{vrs[out]}"


def _c_run(exe: Path, mode: str, specs: List[str]) -> List[str]:
    """The C host's last outputs, as float.hex, with no Python in its environment."""
    r = subprocess.run([str(exe), mode, str(STEPS), repr(DT), *specs], capture_output=True, text=True,
                       env={"PATH": "/usr/bin:/bin"}, timeout=600)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-3000:])
    return [float(line.split()[1]).hex() for line in r.stdout.splitlines()]


@pytest.mark.slow  # a dozen child processes
@pytest.mark.parametrize("mode", ["seq", "sim"])
def test_every_ordered_pair_of_the_python_fmus_in_one_c_host_gives_each_its_own_bits(fmu_dir, alone, shared_host,
                                                                                     tmp_path, mode):
    """The same pairs in a C host that loads both FMUs' libraries into one process (an embedded interpreter)."""
    for a, b in itertools.permutations(PROBES, 2):
        specs = [_spec(fmu_dir / f"{k}.fmu", k, tmp_path / f"{a}-{b}-{n}") for n, k in enumerate((a, b))]
        assert _c_run(shared_host, mode, specs) == [alone[a][-1], alone[b][-1]], (a, b, mode)


REPEATS = 100  # processes per thread count: the race is in a process's first instantiation


@pytest.mark.slow
@pytest.mark.parametrize("threads", [8, 16])
def test_threads_that_instantiate_a_python_fmu_first_at_once_do_not_crash_the_host(fmu_dir, alone, shared_host,
                                                                                  tmp_path, threads):
    """8 and 16 threads of a C host calling fmi2Instantiate of IPMC.fmu for the process's first time at the same
    moment (a barrier), REPEATS processes each: every run ends, every instance gives the bits of IPMC.fmu alone."""
    spec = _spec(fmu_dir / "IPMC.fmu", "IPMC", tmp_path / "ipmc")
    for _ in range(REPEATS):
        assert _c_run(shared_host, f"threads:{threads}", [spec]) == [alone["IPMC"][-1]] * threads
