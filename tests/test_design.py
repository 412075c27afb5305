"""`ipmc design`: the record it writes respects the limits, its predictions hold, and it pins the parameters down
better than a plain step and a random square wave (records made by IPMC.fmu, fitted by `ipmc identify`'s fit)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from lab_strip import STRIP, lab_columns

from ipmc_fmu.controller.cli.main import main
from ipmc_fmu.controller.identification.design import DesignLimits, design, plain_step, square_wave
from ipmc_fmu.controller.identification.fit import fit, load_record
from ipmc_fmu.controller.reporting.results import read_csv, write_csv
from ipmc_fmu.models import IPMCParams
from ipmc_fmu.models.trajectory import simulate_record

LOOSE = ("zeta", "E", "beta_r")  # what a plain step leaves loose


def test_the_written_record_keeps_every_limit_and_the_table_names_every_parameter(tmp_path, capsys):
    out = tmp_path / "exp.csv"
    assert main(["design", "--duration", "8", "--V-max", "0.25", "--rate", "500", "--slew", "20", "--y-max",
                 "0.004", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for name in ("R_p", "r_0", "r_1", "beta_r", "C_0", "c_1", "beta_c", "k_y", "E", "zeta"):
        assert any(line.split()[:1] == [name] and len(line.split()) == 4 for line in text.splitlines()), name
    data = read_csv(out)
    t, V = data["time"], data["V"]
    assert len(t) == 4000 and np.allclose(np.diff(t), 1 / 500)
    assert np.max(np.abs(V)) <= 0.25 and np.max(np.abs(np.diff(V))) <= 20 / 500 * (1 + 1e-9)
    assert np.max(np.abs(V)) > 0.1 and np.count_nonzero(np.diff(V)) > 20  # not a trivial record
    # the deflection the model predicts for the written file (Table 1) stays within --y-max
    assert np.max(np.abs(simulate_record(V, 1 / 500, IPMCParams())["y_tip"])) <= 0.004


@pytest.mark.parametrize("args,message", [
    (["--V-max", "5"], "V_max = 5.0 is outside the allowed range [1e-06, 4] (the strip's V_max)"),
    (["--rate", "nan"], "rate = nan is outside the allowed range [10, 100000]"),
    (["--duration", "0.5"], "duration = 0.5 is outside the allowed range [1, 3600]"),
    (["--noise-y", "-1"], "noise_y = -1.0 is outside the allowed range"),
])
def test_bad_limits_are_one_line_naming_the_value_and_the_limit(tmp_path, capsys, args, message):
    out = tmp_path / "exp.csv"
    assert main(["design", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not out.exists()


def test_the_predicted_half_widths_are_the_fit_s_on_the_guess_itself():
    """Data of the strip the design assumed, with the noise it assumed: the fit's intervals are the prediction."""
    limits = DesignLimits(duration=20.0)
    p = IPMCParams().replace(**STRIP)
    d = design(p, limits)
    rng = np.random.default_rng(5)
    sim = simulate_record(d.V, d.dt, p)
    from ipmc_fmu.controller.identification.fit import Record

    n = len(d.V)
    r = Record(Path("designed"), np.arange(1, n + 1) * d.dt, d.V, sim["i"] + rng.normal(0, limits.noise_i, n),
               sim["y_tip"] + rng.normal(0, limits.noise_y, n), d.dt)
    res = fit([r], p)
    for name, predicted in d.half_widths["designed"].items():
        e = res.estimates[name]
        fitted = (e.ci95[1] - e.ci95[0]) / 2 / e.value
        assert fitted == pytest.approx(predicted, rel=0.3), (name, fitted, predicted)


@pytest.mark.slow
def test_the_designed_record_pins_down_what_a_step_and_a_square_wave_leave_loose(ipmc_fmu, tmp_path, capsys):
    """Designed with a first fit's guess (every parameter 10-20 % off the strip), written by `ipmc design`, run
    on the strip by IPMC.fmu with the assumed sensor noise, fitted: narrower intervals on average over two noise
    seeds than the plain step's and the random square wave's of the same length, for zeta, E and beta_r."""
    guess = {k: v * f for (k, v), f in zip(STRIP.items(), (1.1, 0.85, 1.2, 1.15, 0.9, 1.2, 0.85, 1.1, 0.85, 1.1),
                                          strict=True)}
    (tmp_path / "guess.json").write_text(json.dumps({"parameters": guess}))
    limits = DesignLimits(duration=30.0)
    exp = tmp_path / "exp.csv"
    assert main(["design", "--duration", "30", "--params", str(tmp_path / "guess.json"), "--out", str(exp)]) == 0
    assert "square wave" in capsys.readouterr().out
    records = {"designed": read_csv(exp)["V"], "step": plain_step(limits), "square wave": square_wave(limits)}
    widths = {k: {n: [] for n in LOOSE} for k in records}
    for seed in (1, 2):
        for kind, V in records.items():
            r = load_record(write_csv(tmp_path / f"{kind}{seed}.csv",
                                      lab_columns(ipmc_fmu, V, 1e-3, seed, limits.noise_i, limits.noise_y)))
            res = fit([r])
            for n in LOOSE:
                e = res.estimates[n]
                widths[kind][n].append((e.ci95[1] - e.ci95[0]) / 2 / e.value)
    mean = {k: {n: float(np.mean(v)) for n, v in w.items()} for k, w in widths.items()}
    for n in LOOSE:
        assert mean["designed"][n] < mean["step"][n] and mean["designed"][n] < mean["square wave"][n], (n, mean)
