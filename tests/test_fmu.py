"""IPMC.fmu in real hosts: fmpy, a C program, libcosim; FMI features, validity and bad input."""
from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hosts import c_host, libcosim_last, run_c_host, unpack

from ipmc_fmu.controller.cosim.fmu_instance import FMUError, FMUInstance
from ipmc_fmu.models import IPMCParams, specimen
from ipmc_fmu.models.stepper import PlantStepper

ROOT = Path(__file__).resolve().parent.parent
V_STEP = 0.1714


def run(slave: FMUInstance, V: float, dt: float, n: int, names=("i", "y_tip")) -> np.ndarray:
    slave.set({"V": V})
    out = np.empty((n, len(names)))
    vrs = slave.vr(names)
    for k in range(n):
        slave.step(dt)
        out[k] = slave.get_real_vr(vrs)
    return out


def library(p: IPMCParams, V: float, dt: float, n: int) -> np.ndarray:
    st = PlantStepper(p)
    out = np.empty((n, 2))
    for k in range(n):
        a = st.advance(V, dt)
        out[k] = (a.i, a.y_tip)
    return out


def test_validates_clean_with_units_and_initial_unknowns(ipmc_fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(ipmc_fmu)) == []
    with zipfile.ZipFile(ipmc_fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        names = set(z.namelist())
    cs = root.find("CoSimulation")
    assert cs.get("modelIdentifier") == "IPMC"
    assert cs.get("needsExecutionTool") == "false"
    for flag in ("canGetAndSetFMUstate", "canSerializeFMUstate", "canHandleVariableCommunicationStepSize"):
        assert cs.get(flag) == "true"
    units = {sv.get("name"): sv.find("Real").get("unit") for sv in root.iter("ScalarVariable")
             if sv.find("Real") is not None}
    assert [units[n] for n in ("V", "i", "y_tip", "v_shunt", "R_p", "C_0")] == ["V", "A", "m", "V", "Ohm", "F"]
    assert all(sv.get("description") for sv in root.iter("ScalarVariable"))
    assert len(root.find("ModelStructure/InitialUnknowns")) >= 10
    de = root.find("DefaultExperiment")
    assert (float(de.get("startTime")), float(de.get("stopTime"))) == (0.0, 40.0)
    tag = next(n for n in names if n.startswith("resources/ipmc_fmu_")).split("/")[1][len("ipmc_fmu_"):]
    assert len(tag) == 12 and all(c in "0123456789abcdef" for c in tag)  # the build's renaming: isolation.py
    assert {"documentation/index.html", f"resources/ipmc_fmu_{tag}/models/plant.py", f"resources/ipmc_{tag}.py",
            f"resources/ipmc_fmu_{tag}/fmu_src/slaves/guarded_slave.py", f"resources/pythonfmu_{tag}/__init__.py",
            "binaries/linux64/IPMC.so"} <= names
    assert not any(n.startswith(("resources/ipmc_fmu/", "resources/pythonfmu/")) for n in names)
    with zipfile.ZipFile(ipmc_fmu) as z:
        doc = z.read("documentation/index.html").decode()
    assert "R_p" in doc and "(3.19)" in doc and "V_max" in doc


def test_step_reproduces_the_model_library(ipmc_fmu):
    s = FMUInstance(ipmc_fmu, "step")
    s.initialize()
    fmu = run(s, V_STEP, 1e-3, 40000)
    s.close()
    ref = library(IPMCParams(), V_STEP, 1e-3, 40000)
    assert np.max(np.abs(fmu[:, 0] - ref[:, 0]) / ref[:, 0]) < 1e-3
    assert np.max(np.abs(fmu[:, 1] - ref[:, 1])) < 1e-3 * 4.5e-3
    assert fmu[-1, 1] == pytest.approx(4.5e-3, rel=1e-3)


def test_communication_step_from_1e5_to_1_s(ipmc_fmu):
    ref = library(IPMCParams(), V_STEP, 1e-3, 4000)  # 4 s at 1 ms
    for dt, n in ((1.0, 4), (0.1, 40), (1e-2, 400), (1e-3, 4000)):
        s = FMUInstance(ipmc_fmu, f"dt{dt}")
        s.initialize()
        out = run(s, V_STEP, dt, n)
        s.close()
        idx = np.round((np.arange(1, n + 1) * dt) / 1e-3).astype(int) - 1
        assert np.max(np.abs(out[:, 1] - ref[idx, 1]) / np.abs(ref[idx, 1]).max()) < 1e-3, dt
        assert np.max(np.abs(out[:, 0] - ref[idx, 0]) / ref[idx, 0]) < 1e-3, dt
    s = FMUInstance(ipmc_fmu, "dt1e-5")
    s.initialize()
    out = run(s, V_STEP, 1e-5, 5000)  # 50 ms
    s.close()
    assert out[-1, 1] == pytest.approx(ref[49, 1], rel=1e-3)
    assert out[-1, 0] == pytest.approx(ref[49, 0], rel=1e-3)


def test_state_restore_is_bit_exact_and_serialises(ipmc_fmu):
    s = FMUInstance(ipmc_fmu, "state")
    s.initialize(start_values={"V": V_STEP})
    run(s, V_STEP, 1e-3, 500)
    state = s.get_state()
    a = run(s, -0.3, 1e-3, 300, names=("i", "y_tip", "v_C", "R_s", "C", "y_profile[5]"))
    s.set_state(state)
    b = run(s, -0.3, 1e-3, 300, names=("i", "y_tip", "v_C", "R_s", "C", "y_profile[5]"))
    assert np.array_equal(a, b)
    blob = s.serialize(state)
    s.free_state(state)
    run(s, 1.0, 1e-3, 100)
    s.set_state(s.deserialize(blob, 0.5))
    c = run(s, -0.3, 1e-3, 300, names=("i", "y_tip", "v_C", "R_s", "C", "y_profile[5]"))
    assert np.array_equal(a, c)
    s.close()


def test_reset_returns_to_a_fresh_instance(ipmc_fmu):
    s = FMUInstance(ipmc_fmu, "reset")
    s.initialize()
    first = run(s, 0.2, 1e-3, 200)
    s.reset()
    s.initialize()
    second = run(s, 0.2, 1e-3, 200)
    s.close()
    assert np.array_equal(first, second)


PARAM_SETS = [
    {"specimen": 1}, {"specimen": 2}, {"specimen": 3}, {"r_0": 120.0}, {"C_0": 0.02, "beam": False},
    {"R_series": 10.0}, {"zeta": 0.5, "E": 5e8}, {"k_y": 1.0, "R_p": 500.0},
]


ALONE = """
import json, sys
sys.path.insert(0, {root!r})
import numpy as np
from ipmc_fmu.controller.cosim.fmu_instance import FMUInstance
s = FMUInstance({fmu!r}, "alone")
s.initialize(start_values=json.loads({pset!r}))
vin, vout = s.vr(["V"]), s.vr(["i", "y_tip"])
rows = []
for _ in range(300):
    s.set_real_vr(vin, [{V!r}])
    s.step(1e-3)
    rows.append(list(s.get_real_vr(vout)))
s.close()
print("RESULT", json.dumps(rows))
"""


@pytest.mark.slow
def test_eight_instances_are_independent(ipmc_fmu):
    import json

    alone = []
    for k, pset in enumerate(PARAM_SETS):  # each alone, in a process of its own
        code = ALONE.format(root=str(ROOT), fmu=str(ipmc_fmu), pset=json.dumps(pset), V=0.1 + 0.02 * k)
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        alone.append(np.array(json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT"))[7:])))
    together = [FMUInstance(ipmc_fmu, f"together{k}") for k in range(8)]
    for s, pset in zip(together, PARAM_SETS, strict=True):
        s.initialize(start_values=pset)
    outs = [np.empty((300, 2)) for _ in together]
    for n in range(300):  # interleaved stepping in this one process
        for k, s in enumerate(together):
            s.set({"V": 0.1 + 0.02 * k})
            s.step(1e-3)
            outs[k][n] = s.get(["i", "y_tip"])
    for s in together:
        s.close()
    for a, b in zip(alone, outs, strict=True):
        assert np.array_equal(a, b)
    assert len({round(o[-1, 1], 12) for o in outs}) == 8  # the parameter sets really differ


def test_specimen_selection_matches_library(ipmc_fmu):
    s = FMUInstance(ipmc_fmu, "specC")
    s.initialize(start_values={"specimen": 3})
    assert s.get(["L"])[0] == pytest.approx(0.01)
    out = run(s, V_STEP, 1e-3, 1000)
    s.close()
    ref = library(specimen("C"), V_STEP, 1e-3, 1000)
    assert np.max(np.abs(out - ref) / np.abs(ref).max(axis=0)) < 1e-12


def test_non_finite_input_is_an_error_and_keeps_the_state(ipmc_fmu):
    twin, s = FMUInstance(ipmc_fmu, "twin"), FMUInstance(ipmc_fmu, "nan")
    for x in (twin, s):
        x.initialize()
        run(x, 0.15, 1e-3, 100)
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(FMUError) as err:
            s.set({"V": bad})
        assert err.value.status == 3 and "not finite" in str(err.value)
    assert np.array_equal(run(s, 0.15, 1e-3, 100), run(twin, 0.15, 1e-3, 100))
    twin.close()
    s.close()


def test_overvoltage_applies_v_max_and_warns(ipmc_fmu):
    s = FMUInstance(ipmc_fmu, "over")
    s.initialize(start_values={"V_max": 1.0})
    s.set({"V": -3.0})
    s.step(1e-3)
    assert s.get(["V_applied"]) == [-1.0]
    assert s.get_bool(["overvoltage"]) == [True]
    assert any("exceeds V_max" in m for m in s.messages(1))
    s.set({"V": 0.5})
    s.step(1e-3)
    assert s.get(["V_applied"]) == [0.5] and s.get_bool(["overvoltage"]) == [False]
    s.close()


@pytest.mark.parametrize("name,value,text", [
    ("R_p", -1.0, "R_p = -1.0 Ohm is outside the allowed range [1e-06, 1e+12]"),
    ("r_1", -0.2, "r_1 = -0.2 1 is outside the allowed range [0, 1e+06]"),
    ("L", 0.0, "L = 0.0 m is outside the allowed range [0.0001, 1]"),
    ("specimen", 7, "specimen = 7 is outside the allowed range [1, 3]")])
def test_invalid_parameter_fails_initialisation_with_its_range(ipmc_fmu, name, value, text):
    s = FMUInstance(ipmc_fmu, "bad")
    with pytest.raises(FMUError) as err:
        s.initialize(start_values={name: value})
    assert err.value.status == 3 and text in str(err.value)
    with pytest.raises(FMUError):
        s.step(1e-3)  # not initialised: an error, not a crash
    s.reset()
    s.initialize()  # the instance is still usable
    s.step(1e-3)
    s.close()


def test_fmpy_command_line_simulate(ipmc_fmu, tmp_path):
    out = tmp_path / "out.csv"
    fmpy_cli = Path(sys.executable).parent / "fmpy"  # the console script installed with fmpy
    r = subprocess.run([str(fmpy_cli), "simulate", str(ipmc_fmu), "--start-values", "V", str(V_STEP),
                        "--output-file", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert data["time"][-1] == pytest.approx(40.0)
    assert data["y_tip"][-1] == pytest.approx(4.5e-3, rel=1e-3)


def test_c_host_loads_without_ld_preload(ipmc_fmu, tmp_path):
    guid, vrs = unpack(ipmc_fmu, tmp_path / "fmu")
    # no LD_PRELOAD, no PYTHONPATH, no PYTHONHOME, no venv
    rows = run_c_host(c_host(tmp_path), tmp_path / "fmu", "IPMC", guid, vrs["V"], V_STEP, 1e-3, 4000,
                      [vrs["i"], vrs["y_tip"]])
    ref = library(IPMCParams(), V_STEP, 1e-3, 4000)
    assert np.allclose(rows[:, 1:], ref[399::400], rtol=1e-12, atol=0)


def test_libcosim_runs_it_with_the_same_numbers(ipmc_fmu, tmp_path):
    _, vrs = unpack(ipmc_fmu, tmp_path / "fmu")
    i, y = libcosim_last(ipmc_fmu, vrs["V"], V_STEP, [vrs["i"], vrs["y_tip"]], 2.0)
    ref = library(IPMCParams(), V_STEP, 1e-3, 2000)[-1]
    assert (i, y) == pytest.approx(tuple(ref), rel=1e-12)


@pytest.mark.slow
@pytest.mark.network
def test_runs_in_a_fresh_venv_with_only_fmpy_and_numpy(ipmc_fmu, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "fmpy", "numpy"], capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    listed = subprocess.run([str(py), "-m", "pip", "list", "--format=freeze"], capture_output=True, text=True).stdout
    assert "casadi" not in listed and "pythonfmu" not in listed and "scipy" not in listed
    script = (f"from fmpy import simulate_fmu\n"
              f"r = simulate_fmu({str(ipmc_fmu)!r}, stop_time=4.0, output_interval=1e-3, "
              f"start_values={{'V': {V_STEP}}})\n"
              f"print(r['i'][-1], r['y_tip'][-1])\n")
    r = subprocess.run([str(py), "-c", script], capture_output=True, text=True, timeout=600, cwd=tmp_path,
                       env={"PATH": os.environ.get("PATH", "/usr/bin:/bin")})
    assert r.returncode == 0, r.stderr[-2000:]
    i, y = (float(v) for v in r.stdout.split()[-2:])
    ref = library(IPMCParams(), V_STEP, 1e-3, 4000)[-1]
    assert (i, y) == pytest.approx(tuple(ref), rel=1e-9)


def test_log_categories_are_switched_by_the_host_errors_always_reach_it(ipmc_fmu):
    s = FMUInstance(ipmc_fmu, "logs")
    s.initialize(start_values={"V_max": 1.0})
    s.fmu.setDebugLogging(False, [])  # host switches logging off
    s.set({"V": 2.0})
    s.step(1e-3)
    assert not s.messages(1)  # the overvoltage warning is not logged ...
    with pytest.raises(FMUError, match="not finite"):
        s.set({"V": float("nan")})  # ... errors still are
    s.fmu.setDebugLogging(True, ["logStatusWarning"])
    s.set({"V": 0.0})
    s.step(1e-3)
    s.set({"V": -2.0})
    s.step(1e-3)
    assert any("exceeds V_max" in m for m in s.messages(1))
    s.close()


def test_two_builds_with_different_defaults_in_one_process_keep_their_own(ipmc_fmu, tmp_path):
    import json

    from ipmc_fmu import build_fmu

    params = tmp_path / "p.json"
    params.write_text(json.dumps({"parameters": {"r_0": {"value": 120.0}, "k_y": {"value": 1.0}}}))
    other = build_fmu.build_ipmc(tmp_path / "other", params)
    a, b, c = FMUInstance(ipmc_fmu, "default1"), FMUInstance(other, "fitted"), FMUInstance(ipmc_fmu, "default2")
    for s in (a, b, c):
        s.initialize(start_values={"V": V_STEP})
    assert (a.get(["r_0"])[0], b.get(["r_0"])[0], c.get(["r_0"])[0]) == (91.3, 120.0, 91.3)
    assert b.get(["k_y"])[0] == 1.0 and a.get(["k_y"])[0] == pytest.approx(IPMCParams().k_y)
    for s in (a, b, c):
        s.close()


def test_serialised_state_is_validated_and_a_refused_one_changes_nothing(ipmc_fmu):
    import hashlib
    import json

    s, twin = FMUInstance(ipmc_fmu, "ser"), FMUInstance(ipmc_fmu, "twin")
    for x in (s, twin):
        x.initialize(start_values={"V": V_STEP})
        run(x, V_STEP, 1e-3, 100)
    good = s.serialize(s.get_state())
    tag, digest, body = good.split(b"\n", 2)
    assert tag == b"IPMC-PYSTATE-1" and hashlib.sha256(body).hexdigest().encode() == digest
    state = json.loads(body)
    state["model"]["x"][0] = float("nan")
    nan_body = json.dumps(state, sort_keys=True).encode()
    resealed = tag + b"\n" + hashlib.sha256(nan_body).hexdigest().encode() + b"\n" + nan_body
    flipped = bytearray(good)
    flipped[-5] ^= 0x01
    for what, blob in {"short": good[:-3], "tag": b"X" + good[1:], "checksum": bytes(flipped), "nan": resealed,
                       "empty": b""}.items():
        with pytest.raises(FMUError) as err:
            s.set_state(s.deserialize(blob, 0.1))
        assert err.value.status == 3 and err.value.messages, what
    assert np.array_equal(run(s, 0.2, 1e-3, 100), run(twin, 0.2, 1e-3, 100))  # nothing changed
    _ = [x.close() for x in (s, twin)]


def test_profile_outputs_follow_the_exact_large_deflection_profile_of_the_tip(ipmc_fmu):
    """y_profile[k] and slope_tip (evaluated by the Python back end's generated C) against the model's exact profile
    (Newton +
    quadrature) for the tip the FMU reports, at small and large deflection, and the same profile on floats."""
    from ipmc_fmu.models.mechanical import N_PROFILE, fixed_point_profile, profile_for_tip

    names = ["y_tip", "slope_tip"] + [f"y_profile[{k}]" for k in range(1, N_PROFILE + 1)]
    for L, V, k_y in ((0.03, V_STEP, None), (0.03, 3.0, 0.5)):
        s = FMUInstance(ipmc_fmu, "profile")
        s.initialize(0.0, None, {"L": L, **({"k_y": k_y} if k_y else {})})
        got = run(s, V, 1e-3, 400, names=names)[-1]
        s.close()
        y_tip = got[0]
        xs = L * np.arange(1, N_PROFILE + 1) / N_PROFILE
        exact = [profile_for_tip(x, y_tip, L) for x in xs]
        np.testing.assert_allclose(got[2:], [e[0] for e in exact], rtol=1e-9, atol=1e-12 * abs(y_tip))
        np.testing.assert_allclose(got[1], exact[-1][1], rtol=1e-9)
        ys, slope = fixed_point_profile(float(y_tip), L)  # the Python evaluation of the same table
        np.testing.assert_allclose(got[2:], ys, rtol=1e-12)
        assert abs(got[1] - slope) <= 1e-12 * abs(slope)
        assert abs(got[-1] - y_tip) <= 1e-9 * abs(y_tip)  # the last point is the tip


def _slave_object(class_name: str, instance_name: str):
    """The pythonfmu slave object of a Python FMU instance in this process (fmpy shares the interpreter)."""
    import gc

    found = [o for o in gc.get_objects() if type(o).__name__ == class_name and hasattr(o, "_exchange")
             and getattr(o, "instance_name", None) == instance_name]
    assert len(found) == 1, found
    return found[0]


def test_inputs_held_and_outputs_published_by_the_python_back_end_keep_every_call_order(ipmc_fmu):
    """While stepping, set / doStep / get cross into Python once per step, with the answers of the full path.

    The Python back end holds V until the step and serves the outputs the slave published; a read of V, a state taken or
    restored in between must see exactly what the Python-only path gives.
    """
    names = ["i", "y_tip", "V_applied", "v_shunt", "y_profile[7]", "slope_tip"]
    volts = [0.3 * np.sin(0.05 * k) for k in range(200)]

    def ref_run():
        s = FMUInstance(ipmc_fmu, "ref")
        s.initialize(start_values={"R_series": 4.7})
        rows = []
        for v in volts:
            s.set_real_vr(s.vr(["V"]), [v])
            s.step(1e-3)
            rows.append(s.get(names))
        s.close()
        return np.array(rows)

    a = ref_run()
    s = FMUInstance(ipmc_fmu, "held")
    s.initialize(start_values={"R_series": 4.7})
    slave = _slave_object("IPMC", "held")
    calls = {"set_real": 0, "get_real": 0, "do_step": 0}
    def counting(name):
        method = getattr(slave, name)

        def counted(*args):
            calls[name] += 1
            return method(*args)
        return counted

    for name in calls:
        setattr(slave, name, counting(name))
    vin = s.vr(["V"])
    rows = []
    for v in volts[:100]:
        s.set_real_vr(vin, [v])
        s.step(1e-3)
        rows.append(s.get(names))
    assert calls == {"set_real": 0, "get_real": 0, "do_step": 100}  # one crossing per step
    s.set_real_vr(vin, [volts[100]])
    assert s.get(["V"]) == [volts[100]]  # the held input reaches the slave before any other call
    state = s.get_state()  # the snapshot holds V = volts[100]
    s.set_real_vr(vin, [9.0])  # held, then overwritten by the restored state
    s.set_state(state)
    assert s.get(["V"]) == [volts[100]]
    assert s.get(names) == list(a[99])  # the restored state's outputs, not those published before
    s.step(1e-3)  # V as restored
    rows.append(s.get(names))
    for v in volts[101:]:
        s.set_real_vr(vin, [v])
        s.step(1e-3)
        rows.append(s.get(names))
    assert np.array_equal(np.array(rows), a)
    s.close()


@pytest.mark.parametrize("kind", ["IPMC", "LaserSensor", "VoltageDriver"])
def test_a_python_fmu_carries_one_c_library_for_glibc_2_17_that_exports_only_fmi2(fmu_dir, kind, tmp_path):
    """The Python FMUs' binary is the project's C (front, Python back end, libpython loader): no C++ runtime, no
    libpython linked, no glibc symbol newer than 2.17, and only the fmi2* functions exported."""
    import re
    import shutil

    if shutil.which("objdump") is None:
        pytest.skip("objdump (binutils) is not installed")
    with zipfile.ZipFile(fmu_dir / f"{kind}.fmu") as z:
        binaries = [n for n in z.namelist() if n.startswith("binaries/") and not n.endswith("/")]
        assert binaries == [f"binaries/linux64/{kind}.so"], binaries
        lib = tmp_path / f"{kind}.so"
        lib.write_bytes(z.read(binaries[0]))
    dynamic = subprocess.run(["objdump", "-T", str(lib)], capture_output=True, text=True, check=True).stdout
    versions = {tuple(int(x) for x in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", dynamic)}
    assert versions and max(versions) <= (2, 17), sorted(versions)
    assert "GLIBCXX" not in dynamic and "CXXABI" not in dynamic
    needed = re.findall(r"NEEDED\s+(\S+)", subprocess.run(["objdump", "-p", str(lib)], capture_output=True, text=True,
                                                          check=True).stdout)
    assert {n.split(".so")[0] for n in needed} <= {"libc", "libm", "libdl", "ld-linux-x86-64"}, needed  # glibc only
    exported = [ln.split()[-1] for ln in dynamic.splitlines() if " g " in ln and ".text" in ln]
    assert exported and all(name.startswith("fmi2") for name in exported), exported
