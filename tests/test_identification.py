"""Identification from synthetic records made by IPMC.fmu: recovery, intervals, round trip, bad data."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from lab_strip import STRIP, drive

from ipmc_fmu.controller.cosim.fmu_instance import FMUInstance
from ipmc_fmu.controller.identification.fit import ELECTRICAL, fit, load_record, step_sequence
from ipmc_fmu.controller.reporting.results import write_csv
from ipmc_fmu.models import IPMCParams

TABLE_1 = dict(R_p=351.0, r_0=91.3, r_1=0.1, beta_r=0.9, C_0=0.044, c_1=0.1, beta_c=0.6, k_y=IPMCParams().k_y,
               zeta=0.1, E=249e6)
SET_2 = STRIP
SET_3 = dict(R_p=250.0, r_0=60.0, r_1=0.05, beta_r=1.5, C_0=0.08, c_1=0.2, beta_c=0.3, k_y=3.0, zeta=0.2,
             E=150e6)
FITTED = ELECTRICAL + ("k_y", "zeta", "E")


def make_record(fmu: Path, truth: dict, seed: int, path: Path, T: float = 40.0, dt: float = 1e-3,
                noise: float = 0.01) -> Path:
    """A 1 kHz record through the FMU: voltage steps every 0.05-0.5 s within +-1 V (they excite the bending
    mode, so its frequency and damping are identifiable), 1 % Gaussian noise (of the RMS) on i and y."""
    rng = np.random.default_rng(seed + 1000)
    V = step_sequence(seed, T, dt)
    n = len(V)
    out = drive(fmu, truth, V, dt, f"gen{seed}")
    i = out[:, 0] + rng.normal(0, noise * np.sqrt(np.mean(out[:, 0] ** 2)), n)
    y = out[:, 1] + rng.normal(0, noise * np.sqrt(np.mean(out[:, 1] ** 2)), n)
    return write_csv(path, {"time": np.arange(n) * dt, "V": V, "i": i, "y_tip": y})


def off_by_half(truth: dict) -> IPMCParams:
    """Initial guess with every fitted parameter 50 % off (alternately low and high)."""
    return IPMCParams().replace(**{k: v * (0.5 if j % 2 else 1.5) for j, (k, v) in enumerate(truth.items())})


@pytest.mark.slow
@pytest.mark.parametrize("truth", [TABLE_1, SET_2, SET_3], ids=["table1", "set2", "set3"])
def test_every_parameter_is_recovered_within_2_percent(ipmc_fmu, tmp_path, truth):
    rec = load_record(make_record(ipmc_fmu, truth, 11, tmp_path / "rec.csv"))
    res = fit([rec], off_by_half(truth))
    for name in FITTED:
        assert res.estimates[name].value == pytest.approx(truth[name], rel=0.02), name
    assert not res.warnings


@pytest.mark.slow
def test_intervals_cover_the_truth_in_most_seeds(ipmc_fmu, tmp_path):
    covered = {n: 0 for n in FITTED}
    seeds = range(5)
    for seed in seeds:
        rec = load_record(make_record(ipmc_fmu, TABLE_1, 100 + seed, tmp_path / f"r{seed}.csv"))
        res = fit([rec], off_by_half(TABLE_1))
        for n in FITTED:
            lo, hi = res.estimates[n].ci95
            covered[n] += lo <= TABLE_1[n] <= hi
    assert all(c >= 3 for c in covered.values()), covered
    assert sum(covered.values()) >= 0.8 * len(FITTED) * len(seeds), covered


def test_short_record_of_the_current_warns_that_beta_c_is_not_identifiable(ipmc_fmu, tmp_path):
    import dataclasses

    rec = load_record(make_record(ipmc_fmu, TABLE_1, 5, tmp_path / "short.csv", T=2.0))
    res = fit([dataclasses.replace(rec, y=None)], IPMCParams())  # the current alone (the thesis's way)
    assert any(w.startswith("beta_c is not identifiable") for w in res.warnings)


@pytest.mark.slow
def test_round_trip_identify_build_simulate(ipmc_fmu, tmp_path):
    from ipmc_fmu.controller.cli.main import main

    data = make_record(ipmc_fmu, SET_2, 21, tmp_path / "lab.csv")
    out = tmp_path / "params.json"
    assert main(["identify", str(data), "--out", str(out), "--plot", str(tmp_path / "fit.png")]) == 0
    params = json.loads(out.read_text())["parameters"]
    assert set(FITTED) <= set(params) and all(len(v["ci95"]) == 2 for v in params.values())
    assert (tmp_path / "fit.png").stat().st_size > 10000
    dist = tmp_path / "dist"
    assert main(["--dist", str(dist), "build", "--params", str(out)]) == 0
    import zipfile

    with zipfile.ZipFile(dist / "IPMC.fmu") as z:
        assert "params.json" in z.read("documentation/index.html").decode()
    # the new FMU, with no parameters set, reproduces the lab record within its noise
    rec = load_record(data)
    s = FMUInstance(dist / "IPMC.fmu", "fitted")
    s.initialize(start_values={"V": rec.V[0]})
    vr_in, vr_out = s.vr(["V"]), s.vr(["i", "y_tip"])
    sim = []
    for v in rec.V:
        s.set_real_vr(vr_in, [v])
        s.step(rec.dt)
        sim.append(s.get_real_vr(vr_out))
    s.close()
    sim = np.array(sim)
    for col, meas in ((0, rec.i), (1, rec.y)):
        noise = 0.01 * np.sqrt(np.mean(meas**2))
        assert np.sqrt(np.mean((sim[:, col] - meas) ** 2)) < 1.1 * noise


@pytest.mark.parametrize("text,message", [
    ("time,V\n0,1\n", "missing column(s) i"),
    ("time,V,i\n" + "".join(f"{k * 1e-3},0.1,0.001\n" for k in range(60)).replace("0.001\n", "nan\n", 1),
     "data row 1: column i is not a finite number"),
    ("time,V,i\n" + "".join(f"{k * 1e-3},0.1,0.001\n" for k in range(30)) + "0.01,0.1,0.001\n"
     + "".join(f"{(k + 31) * 1e-3},0.1,0.001\n" for k in range(30)), "data row 31: time 0.01 s does not increase"),
    ("time,V,i\n" + "".join(f"{k * 1e-3},0.1,0.001\n" for k in range(10)), "at least 50 samples"),
    ("time,V,i\n" + "".join(f"{k * 1e-3},0,0.001\n" for k in range(60)), "zero throughout"),
])
def test_bad_data_names_the_file_and_row(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        load_record(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_a_csv_with_a_byte_order_mark_is_read(tmp_path):
    path = tmp_path / "excel.csv"
    rows = "".join(f"{k * 1e-3},0.1,{0.001 + 1e-6 * k}\n" for k in range(60))
    path.write_bytes(b"\xef\xbb\xbf" + f"time,V,i\n{rows}".encode())  # Excel's "CSV UTF-8"
    rec = load_record(path)
    assert rec.dt == pytest.approx(1e-3) and rec.i[0] == pytest.approx(0.001001)


def test_identify_cli_reports_bad_files_without_a_traceback(tmp_path, capsys):
    from ipmc_fmu.controller.cli.main import main

    path = tmp_path / "bad.csv"
    path.write_text("time,V\n0,1\n")
    assert main(["identify", str(path), "--out", str(tmp_path / "p.json")]) == 2
    assert "missing column(s) i" in capsys.readouterr().err
    assert not (tmp_path / "p.json").exists()


@pytest.mark.slow
def test_fifty_joined_experiments_are_reported_as_not_one_trajectory(tmp_path):
    from ipmc_fmu.controller.identification.fit import Record, fit
    from ipmc_fmu.models.trajectory import simulate_record

    p, dt = IPMCParams(), 1e-3
    one = simulate_record(np.full(4000, 0.1714), dt, p)  # a 4 s step from rest ...
    rng = np.random.default_rng(3)
    i = np.tile(one["i"], 50)  # ... fifty times, each from rest again, joined end to end
    i = i + 0.01 * np.max(i) * rng.normal(size=i.size)
    rec = Record(tmp_path / "joined.csv", np.arange(1, i.size + 1) * dt, np.full(i.size, 0.1714), i,
                 np.tile(one["y_tip"], 50), dt)
    result = fit([rec])
    broken = [w for w in result.warnings if "does not follow one trajectory" in w]
    assert broken and "breaks near t = 4" in broken[0] and "its own file" in broken[0], result.warnings


# ---- the fit's machinery: exact Jacobian, the same discretisation as the FMU, determinism, honest intervals ----

def _coordinates_of(p: IPMCParams, omega: float) -> np.ndarray:
    from ipmc_fmu.models.trajectory import JACOBIAN_COORDINATES

    return np.array([p.k_y if n == "k_y" else np.log(omega if n == "omega" else getattr(p, n))
                     for n in JACOBIAN_COORDINATES])


def test_record_jacobian_matches_central_differences_of_the_simulation():
    from ipmc_fmu.models.mechanical import mode_frequency
    from ipmc_fmu.models.trajectory import (
        JACOBIAN_COORDINATES,
        beam_response,
        simulate_record,
        simulate_record_jacobian,
    )

    p = IPMCParams().replace(r_1=0.3, c_1=0.2, zeta=0.08)
    dt, V = 1e-3, step_sequence(3, 4.0, 1e-3)
    om = float(mode_frequency(p.E, p.rho, p.L, p.h))
    out, Ji, Jy = simulate_record_jacobian(V, dt, p, om)
    ref = simulate_record(V, dt, p)
    assert np.array_equal(out["i"], ref["i"]) and np.array_equal(out["y_tip"], ref["y_tip"])

    def sim(theta):
        vals = {n: (v if n == "k_y" else float(np.exp(v))) for n, v in zip(JACOBIAN_COORDINATES, theta, strict=True)}
        omega = vals.pop("omega")
        q = p.replace(**vals)
        e = simulate_record(V, dt, q.replace(beam=False))
        return e["i"], beam_response(e["y_qs"], dt, q, omega=omega)

    theta = _coordinates_of(p, om)
    for j, name in enumerate(JACOBIAN_COORDINATES):
        h = 1e-6 * max(1.0, abs(theta[j]))
        up, down = theta.copy(), theta.copy()
        up[j] += h
        down[j] -= h
        (i1, y1), (i0, y0) = sim(up), sim(down)
        for analytic, numeric in ((Ji[j], (i1 - i0) / (2 * h)), (Jy[j], (y1 - y0) / (2 * h))):
            scale = max(float(np.max(np.abs(numeric))), 1e-30)
            assert np.max(np.abs(analytic - numeric)) <= 1e-5 * scale, name


def test_the_fmu_steps_exactly_what_the_fit_simulates(ipmc_fmu):
    from ipmc_fmu.models.trajectory import simulate_record

    V = step_sequence(4, 3.0, 1e-3)
    s = FMUInstance(ipmc_fmu, "same")
    s.initialize(start_values={**SET_3, "V": V[0]})
    vin, vout = s.vr(["V"]), s.vr(["i", "y_tip"])
    got = []
    for v in V:
        s.set_real_vr(vin, [v])
        s.step(1e-3)
        got.append(s.get_real_vr(vout))
    s.close()
    got = np.array(got)
    ref = simulate_record(V, 1e-3, IPMCParams().replace(**SET_3))
    for col, name in ((0, "i"), (1, "y_tip")):
        assert np.max(np.abs(got[:, col] - ref[name])) <= 1e-12 * np.max(np.abs(ref[name])), name


def _fit_in_child(path: str, queue) -> None:
    from ipmc_fmu.controller.identification.fit import fit, load_record

    res = fit([load_record(Path(path))])
    queue.put({n: e.value for n, e in res.estimates.items()} | {"evaluations": res.evaluations})


@pytest.mark.slow
def test_identical_estimates_on_an_idle_and_a_busy_machine(ipmc_fmu, tmp_path):
    """The fit counts model evaluations, never seconds: CPU hogs beside it change nothing, to the last bit."""
    import multiprocessing as mp

    data = make_record(ipmc_fmu, SET_2, 31, tmp_path / "lab.csv", T=10.0)
    ctx = mp.get_context("spawn")

    def run() -> dict:
        q = ctx.Queue()
        child = ctx.Process(target=_fit_in_child, args=(str(data), q))
        child.start()
        out = q.get(timeout=600)
        child.join()
        return out

    idle = run()
    hogs = [ctx.Process(target=_hog) for _ in range(3)]
    for h in hogs:
        h.start()
    try:
        busy = run()
    finally:
        for h in hogs:
            h.terminate()
            h.join()
    assert busy == idle  # floats compared exactly


def _hog() -> None:
    while True:
        pass


def test_a_fit_that_does_not_converge_says_so_and_writes_nothing(ipmc_fmu, tmp_path, capsys):
    from ipmc_fmu.controller.cli.main import main

    data = make_record(ipmc_fmu, SET_2, 41, tmp_path / "lab.csv", T=2.0)
    out = tmp_path / "params.json"
    assert main(["identify", str(data), "--out", str(out), "--max-evaluations", "3"]) == 1
    assert "did not converge within 3 model evaluations" in capsys.readouterr().err and not out.exists()
    assert main(["identify", str(data), "--out", str(out), "--max-evaluations", "3", "--keep-partial"]) == 0
    doc = json.loads(out.read_text())
    assert doc["converged"] is False and doc["model_evaluations"] <= 3 * 3
    assert any("did not converge" in w for w in doc["warnings"])


# The range within which identification is tested (docs/model.md, "Identification"): each parameter of a truth
# drawn log-uniformly within 0.5x-2x of Table 1 (R_p, r_0, C_0, beta_r, beta_c, k_y, E), r_1 and c_1 uniformly
# in [0.05, 0.5], zeta in [0.03, 0.3]; Table 1 is the initial guess.
def draw_truth(rng: np.random.Generator) -> dict:
    """A random strip within the tested ranges."""
    p0 = IPMCParams()
    lu = {n: getattr(p0, n) * float(np.exp(rng.uniform(np.log(0.5), np.log(2.0))))
          for n in ("R_p", "r_0", "C_0", "beta_r", "beta_c", "k_y", "E")}
    return {**lu, "r_1": float(rng.uniform(0.05, 0.5)), "c_1": float(rng.uniform(0.05, 0.5)),
            "zeta": float(rng.uniform(0.03, 0.3))}


def _lowpass(x: np.ndarray, dt: float, tau: float) -> np.ndarray:
    from scipy.signal import lfilter

    a = np.exp(-dt / tau)
    return lfilter([1 - a], [1, -a], x)


def _lab_noise(x: np.ndarray, kind: str, channel: str, rng: np.random.Generator, dt: float) -> np.ndarray:
    """x read as a lab reads it, 1 % of its RMS: white; relative to the signal (an amplifier's gain noise);
    low-passed at 2 ms (a laser's lag); low-passed at 20 ms with a 50 Hz tone of 0.5 % (a filter, mains hum);
    white then quantised (a 16-bit ADC over the current's range, 10 um steps of the deflection)."""
    s, n = float(np.sqrt(np.mean(x**2))), len(x)
    if kind == "relative":
        return x * (1.0 + rng.normal(0, 0.01, n))
    if kind.startswith("lowpass"):
        w = _lowpass(rng.normal(0, 1, n), dt, 2e-3 if kind == "lowpass 2 ms" else 20e-3)
        hum = 0.0 if kind == "lowpass 2 ms" else 0.005 * s * np.sin(2 * np.pi * 50 * np.arange(n) * dt
                                                                     + rng.uniform(0, 2 * np.pi))
        return x + 0.01 * s * w / np.std(w) + hum
    noisy = x + rng.normal(0, 0.01 * s, n)
    if kind == "quantised":
        q = 2 * float(np.max(np.abs(x))) / 2**16 if channel == "i" else 10e-6
        return np.round(noisy / q) * q
    return noisy


NOISE = ("white", "relative", "lowpass 2 ms", "lowpass 20 ms + 50 Hz", "quantised")


@pytest.mark.slow
@pytest.mark.parametrize("kind", NOISE)
def test_intervals_under_lab_noise(ipmc_fmu, kind):
    """40 seeded strips (draw_truth), each a 20 s record through IPMC.fmu read with 1 % noise of one kind: every
    parameter's 95 % interval holds the truth in at least 36 of the 40 fits (issue 32's 90 %), the errors scatter
    around zero in units of their reported standard deviation, and under correlated noise the fit finds far fewer
    independent samples than it has (docs/model.md I4).  Measured: 36-40 of 40 in every class and parameter."""
    from ipmc_fmu.controller.identification.fit import Record

    dt, covered, z, effective = 1e-3, {n: 0 for n in FITTED}, {n: [] for n in FITTED}, []
    for j in range(40):
        truth, V = draw_truth(np.random.default_rng(500 + j)), step_sequence(700 + j, 20.0, dt)
        clean, rng = drive(ipmc_fmu, truth, V, dt, f"cov{j}"), np.random.default_rng(900 + j)
        i, y = (_lab_noise(clean[:, c], kind, ch, rng, dt) for c, ch in ((0, "i"), (1, "y")))
        # row k + 1 is the response to V[k] held (the CSV convention); a Record pairs them
        res = fit([Record(Path(f"r{j}.csv"), np.arange(1, len(V)) * dt, V[:-1], i[1:], y[1:], dt)])
        assert res.converged, (j, res.warnings)
        for n in FITTED:
            e = res.estimates[n]
            covered[n] += e.ci95[0] <= truth[n] <= e.ci95[1]
            if 0 < e.ci95[0] < e.ci95[1] < np.inf:  # not an interval the fit calls unidentifiable (0 .. inf)
                z[n].append(np.log(e.value / truth[n]) / (np.log(e.ci95[1] / e.ci95[0]) / (2 * 1.96)))
        effective.append(res.effective_samples / (2 * len(V)))  # two channels
    assert all(c >= 36 for c in covered.values()), covered
    assert all(abs(np.mean(v)) < 0.5 for v in z.values()), {n: np.mean(v) for n, v in z.items()}
    low, high = {"lowpass 2 ms": (0.1, 0.6), "lowpass 20 ms + 50 Hz": (0.0, 0.1)}.get(kind, (0.5, 2.0))
    assert low < np.median(effective) < high, np.median(effective)


def test_the_model_check_passes_the_models_own_record():
    """examples/lab_record.csv is the model's response with white noise: both channels' residuals are white."""
    res = fit([load_record(Path(__file__).resolve().parent.parent / "examples" / "lab_record.csv")])
    assert [(w.channel, w.white) for w in res.model_check] == [("i", True), ("y_tip", True)], res.model_check
    assert not [w for w in res.warnings if w.startswith("model check")]
    doc = res.to_json([])
    assert doc["model_check"][1]["channel"] == "y_tip" and doc["model_check"][1]["lags"] == 20


@pytest.mark.slow
def test_the_model_check_warns_on_a_strip_the_model_cannot_describe(ipmc_fmu, tmp_path):
    """The physics model's record with a slow back-relaxation of the tip that the test adds (the deflection creeps
    back by 30 % with a 5 s time constant): the deflection's residuals are not white, and the fit says so."""
    from ipmc_fmu.controller.reporting.results import read_csv

    path = make_record(ipmc_fmu, TABLE_1, 5, tmp_path / "rec.csv")
    cols = read_csv(path)
    cols["y_tip"] = cols["y_tip"] - 0.3 * _lowpass(cols["y_tip"], 1e-3, 5.0)
    res = fit([load_record(write_csv(tmp_path / "relaxing.csv", cols))])
    # the joint fit bends the electrical parameters towards the creep too: both channels fail
    assert [w.channel for w in res.model_check if not w.white] == ["i", "y_tip"], res.model_check
    said = [w for w in res.warnings if w.startswith("model check: the y_tip residuals of relaxing.csv are not white")]
    assert said and "a process of the strip the model lacks" in said[0], res.warnings


@pytest.mark.slow
def test_the_model_check_warns_on_coloured_sensor_noise(ipmc_fmu, tmp_path):
    """The model's own record, its deflection noise low-passed by a 2 ms sensor: coloured, and said to be."""
    from ipmc_fmu.controller.reporting.results import read_csv

    path = make_record(ipmc_fmu, TABLE_1, 6, tmp_path / "rec.csv", noise=0.0)
    cols = read_csv(path)
    rng = np.random.default_rng(3)
    noise = rng.normal(0, 0.01 * np.sqrt(np.mean(cols["y_tip"] ** 2)), len(cols["y_tip"]))
    cols["y_tip"] = cols["y_tip"] + _lowpass(noise, 1e-3, 2e-3) * 2.0
    cols["i"] = cols["i"] + rng.normal(0, 0.01 * np.sqrt(np.mean(cols["i"] ** 2)), len(cols["i"]))
    res = fit([load_record(write_csv(tmp_path / "lagged.csv", cols))])
    assert [w.channel for w in res.model_check if not w.white] == ["y_tip"], res.model_check
    assert any("coloured measurement noise" in w for w in res.warnings), res.warnings


def test_a_readings_offset_is_fitted_without_bias_when_asked_and_named_when_not(tmp_path):
    """examples/lab_record.csv with the laser reading 30 um high and the current 0.1 mA high."""
    from ipmc_fmu.controller.reporting.results import read_csv

    clean_path = Path(__file__).resolve().parent.parent / "examples" / "lab_record.csv"
    cols = read_csv(clean_path)
    cols["y_tip"], cols["i"] = cols["y_tip"] + 30e-6, cols["i"] + 1e-4
    path = write_csv(tmp_path / "offset.csv", cols)
    clean = fit([load_record(clean_path)])
    asked = fit([load_record(path)], fit_offsets=True)
    for name, e in clean.estimates.items():  # the same strip as from the clean record, within its intervals
        half = (e.ci95[1] - e.ci95[0]) / 2
        assert abs(asked.estimates[name].value - e.value) < half, (name, asked.estimates[name], e)
    got = asked.offsets["offset.csv"]
    assert got["y_tip_m"].ci95[0] <= 30e-6 <= got["y_tip_m"].ci95[1], got
    assert got["i_A"].ci95[0] <= 1e-4 <= got["i_A"].ci95[1], got
    assert all(w.white for w in asked.model_check) and not asked.warnings, asked.warnings
    assert asked.to_json([])["offsets"]["offset.csv"]["y_tip_m"]["value"] == got["y_tip_m"].value
    unasked = fit([load_record(path)])
    assert any("an offset of the reading (fit it with --fit-offsets)" in w for w in unasked.warnings), unasked.warnings


def test_a_sensor_delay_is_fitted_without_bias_when_asked(tmp_path):
    """examples/lab_record.csv with its deflection read 4 ms late (two samples): --fit-delay finds the delay within
    its interval and the clean record's parameters within theirs; without it the model check points to a lag."""
    from ipmc_fmu.controller.reporting.results import read_csv

    clean_path = Path(__file__).resolve().parent.parent / "examples" / "lab_record.csv"
    cols = read_csv(clean_path)
    cols["y_tip"] = np.r_[0.0, 0.0, cols["y_tip"][:-2]]  # whole samples: the noise stays white
    path = write_csv(tmp_path / "late.csv", cols)
    clean = fit([load_record(clean_path)])
    asked = fit([load_record(path)], fit_delay=True)
    assert asked.delay.ci95[0] <= 4e-3 <= asked.delay.ci95[1], asked.delay
    for name, e in clean.estimates.items():
        half = (e.ci95[1] - e.ci95[0]) / 2
        assert abs(asked.estimates[name].value - e.value) < half, (name, asked.estimates[name], e)
    # (c_1's interval widens a little with the delay free: it may be said to be loose, at the limit)
    assert not [w for w in asked.warnings if w.startswith("model check") or "delay" in w], asked.warnings
    assert asked.to_json([])["channel_delay_s"]["value"] == asked.delay.value
    unasked = fit([load_record(path)])
    assert any("fit it with --fit-delay" in w for w in unasked.warnings), unasked.warnings


