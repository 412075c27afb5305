"""Identification from synthetic records made by IPMC.fmu: recovery, intervals, round trip, bad data."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from controller.cosim.fmu_instance import FMUInstance
from controller.identification.fit import ELECTRICAL, fit, load_record, step_sequence
from controller.reporting.results import write_csv
from models import IPMCParams

TABLE_1 = dict(R_p=351.0, r_0=91.3, r_1=0.1, beta_r=0.9, C_0=0.044, c_1=0.1, beta_c=0.6, k_y=IPMCParams().k_y,
               zeta=0.1, E=249e6)
SET_2 = dict(R_p=500.0, r_0=120.0, r_1=0.25, beta_r=0.5, C_0=0.02, c_1=0.3, beta_c=1.2, k_y=1.5, zeta=0.05,
             E=400e6)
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
    s = FMUInstance(fmu, f"gen{seed}")
    s.initialize(start_values={**truth, "V": V[0]})
    vin, vout = s.vr(["V"]), s.vr(["i", "y_tip"])
    out = np.zeros((n, 2))
    out[0] = s.get_real_vr(vout)
    for j in range(n - 1):
        s.set_real_vr(vin, [V[j]])
        s.step(dt)
        out[j + 1] = s.get_real_vr(vout)
    s.close()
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


def test_short_record_warns_that_beta_c_is_not_identifiable(ipmc_fmu, tmp_path):
    rec = load_record(make_record(ipmc_fmu, TABLE_1, 5, tmp_path / "short.csv", T=2.0))
    res = fit([rec], IPMCParams())
    assert any(w.startswith("beta_c is not identifiable") for w in res.warnings)


@pytest.mark.slow
def test_round_trip_identify_build_simulate(ipmc_fmu, tmp_path):
    from controller.cli.main import main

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


def test_identify_cli_reports_bad_files_without_a_traceback(tmp_path, capsys):
    from controller.cli.main import main

    path = tmp_path / "bad.csv"
    path.write_text("time,V\n0,1\n")
    assert main(["identify", str(path), "--out", str(tmp_path / "p.json")]) == 2
    assert "missing column(s) i" in capsys.readouterr().err
    assert not (tmp_path / "p.json").exists()


@pytest.mark.slow
def test_fifty_joined_experiments_are_reported_within_20_s_as_not_one_trajectory(tmp_path):
    import time

    from controller.identification.fit import Record, fit
    from models.trajectory import simulate_record

    p, dt = IPMCParams(), 1e-3
    one = simulate_record(np.full(4000, 0.1714), dt, p)  # a 4 s step from rest ...
    rng = np.random.default_rng(3)
    i = np.tile(one["i"], 50)  # ... fifty times, each from rest again, joined end to end
    i = i + 0.01 * np.max(i) * rng.normal(size=i.size)
    rec = Record(tmp_path / "joined.csv", np.arange(1, i.size + 1) * dt, np.full(i.size, 0.1714), i,
                 np.tile(one["y_tip"], 50), dt)
    t0 = time.perf_counter()
    result = fit([rec])
    assert time.perf_counter() - t0 < 20
    broken = [w for w in result.warnings if "does not follow one trajectory" in w]
    assert broken and "breaks near t = 4" in broken[0] and "its own file" in broken[0], result.warnings
