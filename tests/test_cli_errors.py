"""A user's mistakes on the command line: `ipmc: error: ...` naming the value and the limit, exit 2, in seconds.

Each case runs the installed `ipmc` console script as a subprocess and asserts the exit code, the
message and that no traceback reached the user.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

IPMC = str(Path(sys.executable).parent / "ipmc")


def ipmc(*args, cwd=None, timeout=120):
    t0 = time.perf_counter()
    r = subprocess.run([IPMC, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=timeout)
    return r, time.perf_counter() - t0


def refused(r, elapsed, *fragments):
    assert r.returncode == 2, (r.returncode, r.stdout[-1500:], r.stderr[-1500:])
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr[-3000:]
    assert r.stderr.startswith("ipmc: error: "), r.stderr
    for f in fragments:
        assert f in r.stderr, (f, r.stderr)
    assert elapsed < 20, elapsed


@pytest.fixture()
def files(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    header_only = tmp_path / "header.csv"
    header_only.write_text("time,V,i\n")
    far = tmp_path / "far.csv"
    far.write_text("time,y_ref\n0,0\n1e9,0.001\n")
    notzip = tmp_path / "NotAnFMU.fmu"
    notzip.write_text("hello")
    bad_shape = tmp_path / "bad_shape.json"
    bad_shape.write_text(json.dumps({"components": "IPMC.fmu"}))
    bad_fmu = tmp_path / "bad_fmu.json"
    bad_fmu.write_text(json.dumps({"components": [{"name": "ipmc", "fmu": str(notzip)}],
                                   "controller": {"inputs": {}, "output": "ipmc.V"}}))
    bad_guess = tmp_path / "guess.json"
    bad_guess.write_text(json.dumps({"parameters": {"r_0": -5}}))
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    return {"empty": empty, "header": header_only, "far": far, "bad_shape": bad_shape, "bad_fmu": bad_fmu,
            "guess": bad_guess, "file": a_file, "dir": tmp_path}


@pytest.mark.parametrize("value", ["inf", "1e9", "-1", "0", "nan"])
def test_simulate_duration_out_of_range(tmp_path, value):
    refused(*ipmc("simulate", "--bench", "step", "--duration", value, "--out", tmp_path / "o"),
            f"--duration = {float(value)!r} s is outside the allowed range (0, 3600] s")


@pytest.mark.parametrize("value", ["-2", "0"])
def test_sweep_workers_must_be_positive(tmp_path, value):
    refused(*ipmc("sweep", "--samples", "2", "--spread", "r_0=0.1", "--workers", value, "--out", tmp_path / "o"),
            f"--workers = {value} is outside the allowed range [1, 256]")


@pytest.mark.parametrize("value", ["0", "0.0005", "0.0015", "nan"])
def test_sample_time_must_be_a_multiple_of_the_communication_step(tmp_path, value):
    refused(*ipmc("control", "--sample-time", value, "--out", tmp_path / "o"), "--sample-time", "0.001 s")


def test_horizon_is_limited_before_any_allocation(tmp_path):
    refused(*ipmc("control", "--horizon", "100000", "--out", tmp_path / "o"),
            "--horizon = 100000 samples is outside the allowed range [1, 200]")


def test_empty_reference_and_identify_files(files, tmp_path):
    refused(*ipmc("control", "--scenario", "file", "--reference", files["empty"], "--out", tmp_path / "o"), "is empty")
    refused(*ipmc("identify", files["empty"], "--out", tmp_path / "p.json"), "is empty")
    refused(*ipmc("identify", files["header"], "--out", tmp_path / "p.json"), "no data rows")


def test_reference_too_long_and_reference_folder(files, tmp_path):
    refused(*ipmc("control", "--scenario", "file", "--reference", files["far"], "--out", tmp_path / "o"),
            "scenario's length = 1000000000.0 s is outside the allowed range (0, 3600] s")
    refused(*ipmc("control", "--scenario", "file", "--reference", files["dir"], "--out", tmp_path / "o"),
            "is a folder")


def test_out_that_cannot_be_written_is_refused_before_the_run(files, tmp_path):
    refused(*ipmc("control", "--out", files["file"]), "exists and is not a folder")
    rec = tmp_path / "rec.csv"
    rec.write_text("time,V,i\n0.001,0.1,0.001\n0.002,0.1,0.001\n")
    r, dt = ipmc("identify", rec, "--out", "/dev/full")
    refused(r, dt, "/dev/full exists and is not a regular file")
    assert Path("/dev/full").is_char_device()  # not replaced


def test_system_description_with_wrong_shapes(files, tmp_path, fmu_dir):
    refused(*ipmc("control", "--system", files["bad_shape"], "--out", tmp_path / "o"), "'components' list")
    refused(*ipmc("--dist", fmu_dir, "control", "--system", files["bad_fmu"], "--out", tmp_path / "o"),
            "is not an FMU (not a zip archive)")


@pytest.mark.slow
def test_unreachable_scheduler_is_reported_within_seconds(tmp_path, fmu_dir):
    r, dt = ipmc("--dist", fmu_dir, "sweep", "--samples", "2", "--spread", "r_0=0.1", "--scheduler",
                 "tcp://127.0.0.1:9", "--out", tmp_path / "o", "--no-progress")
    refused(r, dt, "no dask scheduler reachable")
    assert dt < 15


def test_guess_errors_exit_2(files, tmp_path):
    rec = tmp_path / "rec.csv"
    rec.write_text("time,V,i\n0.001,0.1,0.001\n0.002,0.1,0.001\n")
    refused(*ipmc("identify", rec, "--guess", files["guess"], "--out", tmp_path / "p.json"),
            "r_0 = -5.0 Ohm is outside the allowed range")


def test_repeated_flags_are_kept_and_a_name_twice_is_refused(tmp_path, fmu_dir):
    r, _ = ipmc("--dist", fmu_dir, "control", "--controller", "pid", "--duration", "0.2", "--no-progress",
                "--mismatch", "r_0=1.2", "--mismatch", "C_0=1.1", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    mismatch = json.loads((tmp_path / "o" / "summary.json").read_text())["mismatch"]
    assert set(mismatch) == {"r_0", "C_0"}
    refused(*ipmc("control", "--mismatch", "r_0=1.2", "--mismatch", "r_0=1.3", "--out", tmp_path / "p"),
            "r_0 is given twice")
    refused(*ipmc("sweep", "--samples", "2", "--spread", "r_0=0.1", "--spread", "r_0=0.2", "--out", tmp_path / "q"),
            "r_0 is given twice")


@pytest.mark.slow
def test_an_unreachable_reference_is_flagged_and_short_runs_have_metrics(tmp_path, fmu_dir):
    ref = tmp_path / "big.csv"
    ref.write_text("time,y_ref\n0,0.05\n2,0.05\n")  # 50 mm: beyond what 4 V can bend the strip
    r, _ = ipmc("--dist", fmu_dir, "control", "--scenario", "file", "--reference", ref, "--no-progress",
                "--out", tmp_path / "big")
    assert r.returncode == 0 and "out of reach" in r.stderr, r.stderr
    s = json.loads((tmp_path / "big" / "summary.json").read_text())
    assert s["reachable"] is False and "solver_failures" in s
    r, _ = ipmc("--dist", fmu_dir, "control", "--duration", "0.5", "--no-progress", "--out", tmp_path / "short")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "short" / "summary.json").read_text())
    assert s["rms_error_m"] is not None and np.isfinite(s["rms_error_m"]) and s["metrics_from_s"] == 0.25
    assert s["reachable"] is True


@pytest.mark.slow
def test_ctrl_c_prints_one_line(tmp_path, fmu_dir):
    p = subprocess.Popen([IPMC, "--dist", str(fmu_dir), "control", "--duration", "600", "--no-progress",
                          "--out", str(tmp_path / "o")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, (p.returncode, err[-2000:])
    assert err.strip().splitlines()[-1] == "ipmc: interrupted" and "Traceback" not in err


@pytest.mark.slow
def test_a_two_million_row_reference_runs_a_2_s_loop_fast(tmp_path, fmu_dir):
    t = np.linspace(0.0, 2.0, 2_000_000)
    ref = tmp_path / "long.csv"
    np.savetxt(ref, np.column_stack([t, 1e-3 * np.sin(2 * np.pi * 0.6 * t)]), delimiter=",", header="time,y_ref",
               comments="")
    r, dt = ipmc("--dist", fmu_dir, "control", "--controller", "pid", "--scenario", "file", "--reference", ref,
                 "--no-progress", "--out", tmp_path / "o", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["duration_s"] / s["realtime_factor"] < 5.0  # the 2 s closed-loop run itself
    assert dt < 15  # the whole command: start-up, reading 2e6 rows once, the run, the files and the plot
