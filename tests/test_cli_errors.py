"""A user's mistakes on the command line: `ipmc: error: ...` naming the value and the limit, exit 2, before any work.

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
    return subprocess.run([IPMC, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=timeout)


def refused(r, *fragments):
    assert r.returncode == 2, (r.returncode, r.stdout[-1500:], r.stderr[-1500:])
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr[-3000:]
    assert r.stderr.startswith("ipmc: error: ") and len(r.stderr.strip().splitlines()) == 1, r.stderr
    for f in fragments:
        assert f in r.stderr, (f, r.stderr)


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
    refused(ipmc("simulate", "--bench", "step", "--duration", value, "--out", tmp_path / "o"),
            f"--duration = {float(value)!r} s is outside the allowed range (0, 3600] s")


@pytest.mark.parametrize("value", ["-2", "0"])
def test_sweep_workers_must_be_positive(tmp_path, value):
    refused(ipmc("sweep", "--samples", "2", "--spread", "r_0=0.1", "--workers", value, "--out", tmp_path / "o"),
            f"--workers = {value} is outside the allowed range [1, 256]")


@pytest.mark.parametrize("value", ["0", "0.0005", "0.0015", "nan"])
def test_sample_time_must_be_a_multiple_of_the_communication_step(tmp_path, value):
    refused(ipmc("control", "--sample-time", value, "--out", tmp_path / "o"), "--sample-time", "0.001 s")


def test_horizon_is_limited_before_any_allocation(tmp_path):
    refused(ipmc("control", "--horizon", "100000", "--out", tmp_path / "o"),
            "--horizon = 100000 samples is outside the allowed range [1, 200]")


def test_empty_reference_and_identify_files(files, tmp_path):
    refused(ipmc("control", "--scenario", "file", "--reference", files["empty"], "--out", tmp_path / "o"), "is empty")
    refused(ipmc("identify", files["empty"], "--out", tmp_path / "p.json"), "is empty")
    refused(ipmc("identify", files["header"], "--out", tmp_path / "p.json"), "no data rows")


def test_reference_too_long_and_reference_folder(files, tmp_path):
    refused(ipmc("control", "--scenario", "file", "--reference", files["far"], "--out", tmp_path / "o"),
            "scenario's length = 1000000000.0 s is outside the allowed range (0, 3600] s")
    refused(ipmc("control", "--scenario", "file", "--reference", files["dir"], "--out", tmp_path / "o"),
            "is a folder")


def test_out_that_cannot_be_written_is_refused_before_the_run(files, tmp_path):
    refused(ipmc("control", "--out", files["file"]), "exists and is not a folder")
    rec = tmp_path / "rec.csv"
    rec.write_text("time,V,i\n0.001,0.1,0.001\n0.002,0.1,0.001\n")
    r = ipmc("identify", rec, "--out", "/dev/full")
    refused(r, "/dev/full exists and is not a regular file")
    assert Path("/dev/full").is_char_device()  # not replaced


def test_system_description_with_wrong_shapes(files, tmp_path, fmu_dir):
    refused(ipmc("control", "--system", files["bad_shape"], "--out", tmp_path / "o"), "'components' list")
    refused(ipmc("--dist", fmu_dir, "control", "--system", files["bad_fmu"], "--out", tmp_path / "o"),
            "is not an FMU (not a zip archive)")


@pytest.mark.slow
def test_unreachable_scheduler_is_reported_within_seconds(tmp_path, fmu_dir):
    r = ipmc("--dist", fmu_dir, "sweep", "--samples", "2", "--spread", "r_0=0.1", "--scheduler",
                 "tcp://127.0.0.1:9", "--out", tmp_path / "o", "--no-progress")
    refused(r, "no dask scheduler reachable")


def test_guess_errors_exit_2(files, tmp_path):
    rec = tmp_path / "rec.csv"
    rec.write_text("time,V,i\n0.001,0.1,0.001\n0.002,0.1,0.001\n")
    refused(ipmc("identify", rec, "--guess", files["guess"], "--out", tmp_path / "p.json"),
            "r_0 = -5.0 Ohm is outside the allowed range")


@pytest.mark.slow  # ~3-6 s: the full suite's
def test_repeated_flags_are_kept_and_a_name_twice_is_refused(tmp_path, fmu_dir):
    r = ipmc("--dist", fmu_dir, "control", "--controller", "pid", "--duration", "0.2", "--no-progress",
                "--mismatch", "r_0=1.2", "--mismatch", "C_0=1.1", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    mismatch = json.loads((tmp_path / "o" / "summary.json").read_text())["mismatch"]
    assert set(mismatch) == {"r_0", "C_0"}
    refused(ipmc("control", "--mismatch", "r_0=1.2", "--mismatch", "r_0=1.3", "--out", tmp_path / "p"),
            "r_0 is given twice")
    refused(ipmc("sweep", "--samples", "2", "--spread", "r_0=0.1", "--spread", "r_0=0.2", "--out", tmp_path / "q"),
            "r_0 is given twice")


@pytest.mark.slow
def test_an_unreachable_reference_is_flagged_and_short_runs_have_metrics(tmp_path, fmu_dir):
    ref = tmp_path / "big.csv"
    ref.write_text("time,y_ref\n0,0.05\n2,0.05\n")  # 50 mm: beyond what 4 V can bend the strip
    r = ipmc("--dist", fmu_dir, "control", "--scenario", "file", "--reference", ref, "--no-progress",
                "--out", tmp_path / "big")
    assert r.returncode == 0 and "out of reach" in r.stderr, r.stderr
    s = json.loads((tmp_path / "big" / "summary.json").read_text())
    assert s["reachable"] is False and "solver_failures" in s
    r = ipmc("--dist", fmu_dir, "control", "--duration", "0.5", "--no-progress", "--out", tmp_path / "short")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "short" / "summary.json").read_text())
    assert s["rms_error_m"] is not None and np.isfinite(s["rms_error_m"]) and s["metrics_from_s"] == 0.25
    assert s["reachable"] is True


@pytest.mark.slow
def test_ctrl_c_keeps_what_ran_marked_incomplete_and_prints_one_line(tmp_path, fmu_dir):
    """Ctrl-C during a 600 s run, once the loop has started (its progress bar says so, no clock decides)."""
    p = subprocess.Popen([IPMC, "--dist", str(fmu_dir), "control", "--duration", "600", "--out", str(tmp_path / "o")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = ""
    while "mpc sine [" not in seen and p.poll() is None:
        seen += p.stderr.read(1)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, (p.returncode, (seen + err)[-2000:])
    last = err.strip().splitlines()[-1]
    assert last.startswith("ipmc: interrupted: interrupted (Ctrl-C) at t = ") and "Traceback" not in err, err[-2000:]
    assert "results.csv, summary.json, control.png" in last and "completed false" in last
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["completed"] is False and s["interrupted"] is True and 0 < s["duration_s"] < 600
    rows = (tmp_path / "o" / "results.csv").read_text().strip().splitlines()
    assert len(rows) - 1 == round(s["duration_s"] / 1e-3)  # every step that ran, and only those
    assert float(rows[-1].split(",")[0]) == pytest.approx(s["duration_s"])


@pytest.mark.slow
def test_a_two_million_row_reference_runs_a_2_s_loop_fast(tmp_path, fmu_dir):
    t = np.linspace(0.0, 2.0, 2_000_000)
    ref = tmp_path / "long.csv"
    np.savetxt(ref, np.column_stack([t, 1e-3 * np.sin(2 * np.pi * 0.6 * t)]), delimiter=",", header="time,y_ref",
               comments="")
    r = ipmc("--dist", fmu_dir, "control", "--controller", "pid", "--scenario", "file", "--reference", ref,
                 "--no-progress", "--out", tmp_path / "o", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["duration_s"] == pytest.approx(2.0) and np.isfinite(s["rms_error_m"])  # (its speed: bench_control.py)


# ---- a CLI without surprises: the same options everywhere, nothing that does not apply, nothing left behind ----

def test_global_options_before_or_after_the_subcommand(tmp_path):
    for args in (("--dist", tmp_path / "d", "control"), ("control", "--dist", tmp_path / "d")):
        refused(ipmc(*args, "--duration", "0.004", "--out", tmp_path / "o"),
                "--duration = 0.004 s is shorter than one controller sample (0.01 s)")
    refused(ipmc("control", "--dist", ""), "--dist is empty")
    refused(ipmc("control", "--out", ""), "--out is empty")
    assert not (tmp_path / "d").exists() and not (tmp_path / "o").exists()  # a refused command leaves nothing


def test_the_same_options_have_the_same_defaults_in_every_subcommand():
    from ipmc_fmu.controller.cli.main import check_arguments, parser

    runs = {name: parser().parse_args([name] + (["--samples", "1", "--spread", "r_0=0.1"] if name == "sweep" else []))
            for name in ("control", "demo", "sweep")}
    for args in runs.values():
        check_arguments(args)
    assert {a.out for a in runs.values()} == {"out/control", "out/demo", "out/sweep"}
    for option in ("seed", "duration", "params", "realistic", "no_progress", "dist"):
        assert len({str(getattr(a, option)) for a in runs.values()}) == 1, option
    assert runs["control"].scenario == runs["sweep"].scenario == "sine"
    assert runs["control"].controller == runs["sweep"].controller == "mpc"
    assert parser().parse_args(["simulate", "--bench", "step"]).out == "out/simulate"
    assert parser().parse_args(["identify", "a.csv"]).out == "params.json"


@pytest.mark.parametrize("args,message", [
    (("--reference", "ref.csv", "--scenario", "step"), "--reference ref.csv replaces --scenario step"),
    (("--controller", "pid", "--horizon", "10"), "--horizon applies to --controller mpc only, not pid"),
    (("--controller", "open-loop", "--prediction-model", "xiao"), "--prediction-model applies to --controller mpc"),
    (("--system", "s.json", "--plant", "native"), "--plant apply to the built-in bench only"),
    (("--system", "s.json", "--mismatch", "r_0=1.2"), "--mismatch apply to the built-in bench only"),
    (("--system", "s.json", "--realistic"), "--realistic apply to the built-in bench only"),
    (("--system", "s.json", "--coupling", "jacobi"), "--coupling apply to the built-in bench only"),
    (("--compare", "--controller", "pid"), "--compare runs mpc, pid and open-loop; --controller pid does not apply"),
    (("--seed", str(2**70)), f"--seed = {2**70} is outside the allowed range [0, 2147483647]"),
    (("--seed", "-1"), "--seed = -1 is outside the allowed range"),
    (("--duration", "0.009"), "shorter than one controller sample"),
])
def test_options_that_do_not_apply_and_values_out_of_range_are_refused(tmp_path, args, message):
    refused(ipmc("--dist", tmp_path / "d", "control", *args, "--out", tmp_path / "o", cwd=tmp_path), message)
    assert not (tmp_path / "d").exists() and not (tmp_path / "o").exists()


def test_demo_with_a_bad_option_builds_nothing(tmp_path):
    refused(ipmc("--dist", tmp_path / "d", "demo", "--horizon", "0", "--out", tmp_path / "o"),
            "--horizon = 0 samples is outside the allowed range [1, 200]")
    refused(ipmc("--dist", tmp_path / "d", "demo", "--seed", "-3"), "--seed = -3")
    assert not (tmp_path / "d").exists()


def test_an_output_file_that_is_a_folder_is_found_before_the_build(tmp_path):
    (tmp_path / "o" / "results.csv").mkdir(parents=True)
    refused(ipmc("--dist", tmp_path / "d", "control", "--out", tmp_path / "o"),
            f"output {tmp_path / 'o' / 'results.csv'} exists and is not a regular file")
    (tmp_path / "c" / "pid" / "summary.json").mkdir(parents=True)
    refused(ipmc("--dist", tmp_path / "d", "control", "--compare", "--out", tmp_path / "c"), "summary.json exists")
    (tmp_path / "s" / "sweep.png").mkdir(parents=True)
    refused(ipmc("--dist", tmp_path / "d", "sweep", "--samples", "1", "--spread", "r_0=0.1", "--out", tmp_path / "s"),
            "sweep.png exists and is not a regular file")
    assert not (tmp_path / "d").exists()


def test_a_malformed_csv_is_one_line_naming_the_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("time,V,i\n0,0.1,0.001\n0.001,0.1\n0.002,0.1,0.001\n")
    refused(ipmc("identify", bad, "--out", tmp_path / "p.json"), "bad.csv, data row 2: 2 cells, but the header names 3 "
            "columns (time, V, i")


def test_version_and_help_with_defaults_and_units():
    r = ipmc("--version")
    assert r.returncode == 0 and r.stdout.startswith("ipmc ")
    r = ipmc("control", "--help")
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    for fragment in ("(default: out/control)", "run length in s", "(default: 20)", "(default: 1)", "y_ref (m)",
                     "(default: sine)"):
        assert fragment in text, fragment


def test_a_stale_campaign_file_without_samples_refuses_nothing(tmp_path):
    from ipmc_fmu.controller.experiments.sweep import CAMPAIGN_FILE, CampaignSettings, _resume

    (tmp_path / CAMPAIGN_FILE).write_text(json.dumps({"seed": 99, "left": "by a refused command"}))
    done = _resume(tmp_path, CampaignSettings(2, {"r_0": 0.1}, 1), {"IPMC.fmu": {"sha256": "x", "guid": "g"}},
                   False, print)
    assert done == {} and json.loads((tmp_path / CAMPAIGN_FILE).read_text())["seed"] == 1


@pytest.mark.slow
@pytest.mark.cluster
def test_ctrl_c_in_a_sweep_prints_one_line(tmp_path, fmu_dir):
    p = subprocess.Popen([IPMC, "--dist", str(fmu_dir), "sweep", "--samples", "50", "--spread", "r_0=0.1",
                          "--workers", "1", "--no-progress", "--out", str(tmp_path / "o")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # until a sample is done (the campaign runs) or the command ended on its own: no clock decides
    while not list((tmp_path / "o" / "samples").glob("*.json")) and p.poll() is None:
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, (p.returncode, err[-2000:])
    assert "Traceback" not in err and "CancelledError" not in err, err[-3000:]
    assert [ln for ln in err.strip().splitlines() if ln.startswith("ipmc:")][-1] == "ipmc: interrupted"


def test_build_for_every_platform_without_zig_says_how_to_get_it_and_builds_nothing(tmp_path):
    code = ("import sys; import ipmc_fmu.fmu_src.build.platforms as pl; pl.zig = lambda: None; "
            "from ipmc_fmu.controller.cli.main import main; "
            f"sys.exit(main(['--dist', {str(tmp_path / 'd')!r}, 'build', '--platforms', 'all']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip() == ("ipmc: error: --platforms all cross-compiles with zig: install it with "
                                "`pip install ziglang` (or `pip install ipmc-fmu[platforms]`)")
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("args,fragments", [
    (("control", "--duration", "10s"), ["argument --duration: invalid float value: '10s'", "--duration 10"]),
    (("control", "--sample-time", "10ms"), ["'10ms'", "plain numbers in s: --sample-time 0.01"]),
    (("control", "--scenario", "ramp"), ["invalid choice: 'ramp'", "'step', 'sine', 'file'"]),
    (("control", "--scenario", "sin"), ["invalid choice: 'sin'", "did you mean sine?"]),
    (("sweep", "--samples", "2"), ["sweep: the following arguments are required: --spread"]),
    (("sweep", "--samples", "2", "--sprad", "r_0=0.1"), ["did you mean --spread (for --sprad)?"]),
    (("control", "--horizn", "5"), ["control: unrecognized arguments: --horizn 5", "did you mean --horizon?"]),
    (("control", "--seed", "x"), ["invalid int value: 'x'", "whole number"]),
    (("contrl",), ["invalid choice: 'contrl'", "did you mean control?"]),
])
def test_a_usage_mistake_is_one_line_that_says_what_was_meant(tmp_path, args, fragments):
    """argparse's own errors (a number with a unit, an unknown choice or option, a missing one), as one line."""
    r = ipmc(*args, cwd=tmp_path)
    refused(r, *fragments)
    assert "usage:" not in r.stderr and not list(tmp_path.iterdir())  # nothing built, run or written
