"""VoltageDriver_native.fmu and LaserSensor_native.fmu against the Python bench FMUs, and an all-native bench."""
from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from ipmc_fmu.controller.cosim.master import SystemDescription
from ipmc_fmu.controller.experiments.closed_loop import bench_system, run

RNG = np.random.default_rng(7)
N = 2500
STEPS = RNG.choice([1e-3, 2.5e-4, 3.3e-3, 1e-4, 7e-5], N)  # variable communication steps, off the DAC's grid


def _drive(path, start: dict, inp: str, outs, values, steps) -> np.ndarray:
    md = read_model_description(str(path))
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="x")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    for k, v in start.items():
        (s.setInteger if isinstance(v, int) else s.setReal)([vr[k]], [v])
    s.exitInitializationMode()
    rows, t = [], 0.0
    for x, h in zip(values, steps, strict=True):
        s.setReal([vr[inp]], [x])
        s.doStep(t, h)
        t += h
        rows.append(s.getReal([vr[o] for o in outs]))
    s.terminate()
    s.freeInstance()
    return np.array(rows)


DRIVER_CASES = [{}, {"bits": 32}, {"slew_rate": 1e3}, {"mode": 1, "amplitude": 0.1714},
                {"mode": 2, "amplitude": 0.15, "frequency": 0.6, "start_time": 0.1},
                {"mode": 3, "amplitude": 1.0, "frequency": 37.0, "offset": 0.2, "slew_rate": 2e4, "update_rate": 3e3},
                {"V_sat": 4.0, "bits": 8, "update_rate": 1234.5}]
SENSOR_CASES = [{}, {"response_time": 0.0, "resolution": 0.0}, {"response_model": 2},
                {"response_model": 2, "response_time": 0.0123}, {"range": 2e-3}, {"resolution": 1e-7}]


@pytest.mark.parametrize("start", DRIVER_CASES)
def test_the_native_driver_gives_the_python_drivers_voltages_bit_for_bit(fmu_dir, start):
    cmd = RNG.uniform(-12, 12, N)
    py = _drive(fmu_dir / "VoltageDriver.fmu", start, "V_cmd", ["V"], cmd, STEPS)
    c = _drive(fmu_dir / "VoltageDriver_native.fmu", start, "V_cmd", ["V"], cmd, STEPS)
    assert np.array_equal(py, c) and np.max(np.abs(c)) > 0.1  # not the zeros of a driver that did nothing


@pytest.mark.parametrize("start", SENSOR_CASES)
def test_the_native_sensor_gives_the_python_sensors_readings_bit_for_bit(fmu_dir, start):
    y = np.cumsum(RNG.normal(0, 4e-4, N))  # a random walk over several ranges
    py = _drive(fmu_dir / "LaserSensor.fmu", start, "y", ["y_meas", "v_out"], y, STEPS)
    c = _drive(fmu_dir / "LaserSensor_native.fmu", start, "y", ["y_meas", "v_out"], y, STEPS)
    assert np.array_equal(py, c) and np.ptp(c[:, 0]) > 1e-4


def test_the_native_bench_fmus_validate_and_declare_the_python_ones_variables(fmu_dir):
    from fmpy.validation import validate_fmu

    for name in ("VoltageDriver", "LaserSensor"):
        assert validate_fmu(str(fmu_dir / f"{name}_native.fmu")) == []
        py, c = (read_model_description(str(fmu_dir / f)) for f in (f"{name}.fmu", f"{name}_native.fmu"))
        def table(md) -> dict:
            return {v.name: (v.causality, v.type, v.unit, None if v.start is None else float(v.start), v.min, v.max)
                    for v in md.modelVariables if v.name != "fmu_error"}  # the Python FMUs' guard flag

        assert table(c) == table(py), name


def test_an_all_native_bench_runs_the_closed_loop_as_the_python_bench(fmu_dir):
    """`ipmc control --plant native` with the driver and the sensor native: the same record, bit for bit."""
    d = bench_system(False, 1, "native").to_dict()
    for c in d["components"]:
        c["fmu"] = c["fmu"].replace("VoltageDriver.fmu", "VoltageDriver_native.fmu").replace(
            "LaserSensor.fmu", "LaserSensor_native.fmu")
    native = run(fmu_dir, scenario="sine", controller="mpc", duration=3.0, system=SystemDescription.from_dict(d))
    python = run(fmu_dir, scenario="sine", controller="mpc", duration=3.0, plant="native")
    for name in ("y_tip", "y_meas", "V", "V_cmd", "i"):
        assert np.array_equal(native.columns[name], python.columns[name]), name


FAULTS = textwrap.dedent("""
    import sys
    from fmpy import read_model_description, extract
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi1 import FMICallException
    path, ident = sys.argv[1], sys.argv[2]
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    where = extract(path)
    cases = {"VoltageDriver_native": [("bits", 0), ("update_rate", -1.0), ("mode", 9), ("nan", "V_cmd"),
                                      ("step_before_init", None), ("V_sat", float("inf"))],
             "LaserSensor_native": [("noise_sigma", 1e-6), ("range", 0.0), ("response_model", 0), ("nan", "y"),
                                    ("history", None)]}[ident]
    for name, value in cases:
        s = FMU2Slave(guid=md.guid, unzipDirectory=where, modelIdentifier=ident, instanceName="x")
        s.instantiate(loggingOn=True)
        try:
            if name == "step_before_init":
                s.doStep(0.0, 1e-3)
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            if name == "history":
                s.setInteger([vr["response_model"]], [2])
                s.setReal([vr["response_time"]], [1.0])
            elif name not in ("nan", "step_before_init"):
                (s.setInteger if isinstance(value, int) else s.setReal)([vr[name]], [value])
            s.exitInitializationMode()
            if name == "nan":
                s.setReal([vr[value]], [float("nan")])
            for k in range(100000 if name == "history" else 1):
                s.doStep(k * 1e-5, 1e-5)
            print("NOT REFUSED", name, flush=True)
        except FMICallException:
            print("REFUSED", name, flush=True)
        s.freeInstance()
    print("ALIVE")
""")


@pytest.mark.parametrize("ident,expected", [
    ("VoltageDriver_native", ["parameter bits = 0 is outside the allowed range [1, 32]",
                              "parameter update_rate = -1 Hz is outside the allowed range [0.001, 1e+09]",
                              "parameter mode = 9 is outside the allowed range [0, 3]", "V_cmd = nan is not finite",
                              "fmi2DoStep called before the FMU was initialised", "V_sat = inf"]),
    ("LaserSensor_native", ["noise_sigma = 1e-06 m: LaserSensor_native has no noise generator",
                            "parameter range = 0 m is outside the allowed range (0, 1]",
                            "parameter response_model = 0 is outside the allowed range [1, 2]", "y = nan is not finite",
                            "the dead time of 1 s needs more than 8192 stored inputs at steps of 1e-05 s"]),
])
def test_the_native_bench_fmus_refuse_bad_input_with_a_message_in_a_child(fmu_dir, ident, expected):
    """Every refusal is fmi2Error with a message naming the value and its limit; the host process lives on."""
    r = subprocess.run([sys.executable, "-c", FAULTS, str(fmu_dir / f"{ident}.fmu"), ident], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "NOT REFUSED" not in r.stdout and r.stdout.strip().endswith("ALIVE"), r.stdout[-3000:]
    assert r.stdout.count("REFUSED") == len(expected)
    for text in expected:
        assert text in r.stdout, (text, r.stdout[-3000:])


PREFIX_HEAD = r"""
#include <stdio.h>
#include <stdlib.h>
#include "fmi2FunctionTypes.h"
#define DECLARE(p)                                                                                           \
    fmi2InstantiateTYPE p##fmi2Instantiate; fmi2SetupExperimentTYPE p##fmi2SetupExperiment;                 \
    fmi2EnterInitializationModeTYPE p##fmi2EnterInitializationMode;                                          \
    fmi2ExitInitializationModeTYPE p##fmi2ExitInitializationMode; fmi2SetRealTYPE p##fmi2SetReal;           \
    fmi2DoStepTYPE p##fmi2DoStep; fmi2GetRealTYPE p##fmi2GetReal; fmi2FreeInstanceTYPE p##fmi2FreeInstance;
static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...)
{
    (void)e; (void)n; (void)s; (void)c;
    fprintf(stderr, "%s\n", m);
}
/* argv from a: GUID, input's and output's value references, input value, step size */
#define RUN(p, a)                                                                                            \
    {                                                                                                        \
        fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};                                      \
        fmi2Component c = p##fmi2Instantiate(#p, fmi2CoSimulation, argv[a], "", &cb, 0, 0);                 \
        fmi2ValueReference vi = atoi(argv[a + 1]), vo = atoi(argv[a + 2]);                                   \
        fmi2Real v = atof(argv[a + 3]), h = atof(argv[a + 4]), y = 0.0;                                      \
        if (!c || p##fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) || p##fmi2EnterInitializationMode(c) ||   \
            p##fmi2ExitInitializationMode(c)) return 1;                                                      \
        double t = 0.0; /* accumulated, as the test's host does */                                          \
        for (int k = 0; k < 100; ++k, t += h)                                                                \
            if (p##fmi2SetReal(c, &vi, 1, &v) || p##fmi2DoStep(c, t, h, 1)) return 2;                      \
        if (p##fmi2GetReal(c, &vo, 1, &y)) return 3;                                                         \
        printf(#p " %.17g\n", y);                                                                           \
        p##fmi2FreeInstance(c);                                                                              \
    }
"""
# every native FMI 2.0 FMU: input, output, the input's value and the step size of 100 steps
PREFIX_CASES = {"IPMC_native": ("V", "y_tip", 0.1714, 1e-3), "IPMC_MPC": ("y_ref", "V_cmd", 1e-3, 1e-3),
                "VoltageDriver_native": ("V_cmd", "V", 0.2, 1e-4), "LaserSensor_native": ("y", "y_meas", 1e-3, 1e-4)}


@pytest.mark.slow  # compiles the large generated C several times (~40 s cold)
def test_two_copies_of_every_native_fmu_link_into_one_program_with_function_prefixes(fmu_dir, tmp_path):
    """The shipped sources take FMI2_FUNCTION_PREFIX (FMI 2.0, 2.1.2) for every external name, the casadi-generated
    functions too: two copies of each native FMI 2.0 FMU, compiled with a_<FMU>_ and b_<FMU>_, link into one C
    program, and every copy's numbers are the FMU's in fmpy, bit for bit."""
    import shutil
    import zipfile

    if shutil.which("cc") is None:
        pytest.skip("no C compiler (cc)")
    objects, args, prefixes = [], [], []
    for ident, (inp, out, value, h) in PREFIX_CASES.items():
        src = tmp_path / ident
        with zipfile.ZipFile(fmu_dir / f"{ident}.fmu") as z:
            z.extractall(src, [n for n in z.namelist() if n.startswith("sources/")])
        md = read_model_description(str(fmu_dir / f"{ident}.fmu"))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        for copy in ("a", "b"):
            prefix = f"{copy}_{ident}_"
            for c_file in sorted((src / "sources").glob("*.c")):
                obj = tmp_path / f"{prefix}{c_file.stem}.o"
                subprocess.run(["cc", "-std=c99", "-c", "-O1", f"-DFMI2_FUNCTION_PREFIX={prefix}",
                                "-DCASADI_SYMBOL_EXPORT=", f"-I{src / 'sources'}", "-o", str(obj), str(c_file)],
                               check=True)
                objects.append(str(obj))
            prefixes.append(prefix)
            args += [md.guid, str(vr[inp]), str(vr[out]), repr(value), repr(h)]
    main = PREFIX_HEAD + "".join(f"DECLARE({p})\n" for p in prefixes) + "int main(int argc, char** argv)\n{\n"
    main += "".join(f"    RUN({p}, {1 + 5 * k})\n" for k, p in enumerate(prefixes)) + "    return argc == 0;\n}\n"
    (tmp_path / "main.c").write_text(main)
    exe = tmp_path / "copies"
    r = subprocess.run(["cc", "-std=c99", f"-I{tmp_path / 'IPMC_native' / 'sources'}", "-o", str(exe),
                        str(tmp_path / "main.c"), *objects, "-lm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]  # no symbol of the eight copies collides
    run = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, (run.returncode, run.stderr[-3000:])
    got = dict(line.split() for line in run.stdout.splitlines())
    assert sorted(got) == sorted(prefixes), run.stdout
    for ident, (inp, out, value, h) in PREFIX_CASES.items():
        expected = _drive(fmu_dir / f"{ident}.fmu", {}, inp, [out], [value] * 100, [h] * 100)[-1][0]
        assert expected != 0.0, ident  # the run moves the output
        for copy in ("a", "b"):
            assert float(got[f"{copy}_{ident}_"]) == expected, (ident, copy, got, expected)


TWIN_CHILD = textwrap.dedent("""
    import sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi1 import FMICallException
    path, name, value = sys.argv[1], sys.argv[2], float(sys.argv[3])
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="x")
    s.instantiate(loggingOn=True)  # fmpy's logger prints the FMU's messages
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    try:
        s.setReal([vr[name]], [value])
        s.exitInitializationMode()
        s.setReal([vr["V_cmd"]], [0.5])
        s.doStep(0.0, 1e-3)
        print("ACCEPTED", repr(s.getReal([vr["V"]])[0]))
    except FMICallException as e:
        print("REFUSED", e.status)
""")


@pytest.mark.slow  # two child processes per case
@pytest.mark.parametrize("name,value", [("dac_range", 5e-324), ("update_rate", 5e-324), ("slew_rate", 5e-324),
                                        ("dac_range", 1e-6), ("update_rate", 1e-3), ("slew_rate", 1e-9)])
def test_the_driver_twins_refuse_a_parameter_that_cannot_work_alike_and_agree_at_its_bound(fmu_dir, name, value):
    """A DAC full scale, update rate or slew rate so small that the LSB, the update period or the slew time is
    not a finite number: both twins refuse it (fmi2Error, the parameter named); at the declared bound both run
    and give the same voltage."""
    got = []
    for ident in ("VoltageDriver", "VoltageDriver_native"):
        r = subprocess.run([sys.executable, "-c", TWIN_CHILD, str(fmu_dir / f"{ident}.fmu"), name, repr(value)],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
        got.append((r.stdout.strip().splitlines()[-1], r.stdout))
    if value == 5e-324:
        for ident, (line, out) in zip(("VoltageDriver", "VoltageDriver_native"), got, strict=True):
            assert line == "REFUSED 3" and f"{name} = 5e-324" in out.replace("4.94066e-324", "5e-324"), (ident, out)
    else:
        assert got[0][0].startswith("ACCEPTED") and got[0][0] == got[1][0], got
