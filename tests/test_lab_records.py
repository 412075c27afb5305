"""The files labs write (issue #32 point 4): examples/ holds one record in each layout, each read to the same SI
numbers; a unit read wrongly, a malformed cell or a wrong column map is one line naming the file once, the row and
what to state."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from lab_strip import STRIP, lab_columns

from ipmc_fmu.controller.cli.main import main
from ipmc_fmu.controller.identification.fit import load_record

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
LAYOUTS = {  # file: (--columns, --units, what the reader says)
    "lab_record_units.csv": ({}, {}, "time is column 't [ms]', in ms (from the header)"),
    "lab_record_excel.csv": ({}, {}, "read with separator ';', decimal comma"),
    "lab_record_daq.tsv": ({"time": "t_s", "V": "u_cmd", "i": "I_shunt", "y_tip": "laser"}, {"y_tip": "mm"},
                           "y_tip is column 'laser', in mm (from --units)"),
}


@pytest.fixture(scope="module")
def plain():
    return load_record(EXAMPLES / "lab_record.csv")


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_every_layout_of_examples_reads_to_the_same_si_record(plain, name):
    columns, units, said = LAYOUTS[name]
    r = load_record(EXAMPLES / name, columns, units)
    assert any(said in note for note in r.notes), r.notes
    assert r.dt == pytest.approx(plain.dt, rel=1e-12) and len(r.t) == len(plain.t)
    for k in ("t", "V", "i", "y"):
        a, b = getattr(r, k), getattr(plain, k)
        assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b)), k


def test_ipmc_identify_states_how_it_read_the_file(tmp_path, capsys):
    out = tmp_path / "params.json"
    code = main(["identify", str(EXAMPLES / "lab_record_daq.tsv"), "--columns",
                 "time=t_s,V=u_cmd,i=I_shunt,y_tip=laser", "--units", "y_tip=mm", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 0 and out.is_file(), err
    assert "identify: lab_record_daq.tsv: read with separator tab, decimal point" in err
    assert "identify: lab_record_daq.tsv: V is column 'u_cmd'" in err


def _write(path: Path, header: str, rows) -> Path:
    path.write_text(header + "\n" + "".join(",".join(repr(float(v)) for v in r) + "\n" for r in rows), encoding="utf-8")
    return path


@pytest.mark.parametrize("scale,header,message", [
    ((1e3, 1, 1, 1), "time,V,i,y_tip", None),  # time in ms, 3000 rows: 100 minutes at 2 s is a possible record
    ((1, 1, 1e3, 1), "time,V,i,y_tip", "below any strip's (1 to 20000 Ohm): if i is in mA, say so (--units i=mA"),
    ((1, 1e3, 1, 1), "time,V,i,y_tip", "above any strip's (1 to 20000 Ohm): if V is in mV or i in uA"),
    ((1, 1, 1, 1e6), "time,V,i,y_tip", "more than a strip bends: if it is in um or mm, say so (--units y_tip=um"),
])
def test_a_unit_read_wrongly_is_caught_and_the_unit_to_state_named(tmp_path, plain, scale, header, message):
    rows = np.column_stack([np.r_[0.0, plain.t], np.r_[plain.V, plain.V[-1]], np.r_[0.0, plain.i],
                            np.r_[0.0, plain.y]]) * np.array(scale)
    path = _write(tmp_path / "rec.csv", header, rows)
    if message is None:
        load_record(path)
        return
    with pytest.raises(ValueError) as err:
        load_record(path)
    assert message in str(err.value) and str(err.value).count(str(path)) == 1, err.value


def test_a_long_record_with_its_time_in_ms_is_caught(tmp_path):
    n = 60_000
    t = np.arange(n) * 1.0  # 1 kHz, time in ms read as s: a 1 s step over 16.7 h
    V = np.where(t % 2000 < 1000, 0.2, -0.2)
    path = _write(tmp_path / "long.csv", "time,V,i", np.column_stack([t, V, V / 300.0]))
    with pytest.raises(ValueError, match=r"a sample step of 1 s over 60000 rows \(16.7 h\): if time is in ms, say "
                                         r"so \(--units time=ms"):
        load_record(path)


@pytest.mark.parametrize("text,columns,units,message", [
    ("time;V;i\n0;0,1;0,001\n0,002;0,1;abc\n", {}, {}, "data row 2: column i 'abc' is not a number"),
    ("time,V,i\n0,0,1,0,001\n", {}, {}, "decimal commas with ',' as separator?"),
    ("t,u,I_shunt\n0,0.1,0.001\n", {"i": "current"}, {}, "--columns i=current: the file has no column 'current' "
                                                         "(its columns: t, u, I_shunt)"),
    ("t [ms],V,i\n0,0.1,0.001\n", {}, {"time": "s"}, "--units time=s, but its column 't [ms]' says ms"),
    ("t [min],V,i\n0,0.1,0.001\n", {}, {}, "unit 'min' of time is not one of s, ms, us"),
    ("time,voltage,V,i\n0,0.1,0.1,0.001\n", {}, {}, "columns 'voltage' and 'V' are both V; name the one to use"),
    ("time,V\n0,0.1\n", {}, {}, "missing column(s) i (found: time, V)"),
])
def test_a_file_that_is_still_wrong_is_one_line_naming_it_once(tmp_path, text, columns, units, message):
    path = tmp_path / "bad.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError) as err:
        load_record(path, columns, units)
    said = str(err.value)
    assert message in said and said.count(str(path)) == 1 and "\n" not in said, said


def test_a_unit_stated_is_taken_as_it_is(tmp_path, plain):
    """A dry strip of 30 kOhm is no misread unit once the units are stated."""
    rows = np.column_stack([np.r_[0.0, plain.t], np.r_[plain.V, plain.V[-1]], np.r_[0.0, plain.i] / 1e3])
    path = _write(tmp_path / "dry.csv", "time,V,i", rows)
    with pytest.raises(ValueError, match="above any strip's"):
        load_record(path)
    assert load_record(path, units={"V": "V", "i": "A"}).i[-1] == pytest.approx(plain.i[-1] / 1e3)


def test_a_record_that_does_not_start_from_rest_is_refused_with_why(tmp_path):
    from ipmc_fmu.controller.reporting.results import read_csv, write_csv

    cols = read_csv(EXAMPLES / "lab_record.csv")
    keep = cols["time"] >= 2.0  # its first 2 s cut off: the strip is bent at the record's first sample
    cut = {k: v[keep] for k, v in cols.items()}
    cut["time"] = cut["time"] - cut["time"][0]
    path = write_csv(tmp_path / "cut.csv", cut)
    with pytest.raises(ValueError, match="the record does not start from rest: y_tip = .* m at t = 0 s"):
        load_record(path)


def test_the_mechanical_stage_never_skips_without_saying_so(tmp_path):
    from ipmc_fmu.controller.identification.fit import fit
    from ipmc_fmu.controller.reporting.results import read_csv, write_csv

    cols = read_csv(EXAMPLES / "lab_record.csv")
    del cols["y_tip"]
    bare = load_record(write_csv(tmp_path / "no_y.csv", cols))
    res = fit([load_record(EXAMPLES / "lab_record.csv"), bare])
    said = [w for w in res.warnings if w.startswith("the deflection was not fitted")]
    assert said and "no_y.csv has no y_tip column" in said[0] and "k_y, E and zeta keep" in said[0], res.warnings


@pytest.fixture(scope="module")
def clean_fit(plain):
    from ipmc_fmu.controller.identification.fit import fit

    return fit([plain])


def _fits_like_the_clean_record(clean, record):
    from ipmc_fmu.controller.identification.fit import fit

    res = fit([record])
    for name, e in clean.estimates.items():
        assert abs(res.estimates[name].value - e.value) < (e.ci95[1] - e.ci95[0]) / 2, (name, res.estimates[name], e)
    assert not res.warnings, res.warnings


def test_dropped_samples_fit_like_the_uniform_record(tmp_path, clean_fit):
    from ipmc_fmu.controller.reporting.results import read_csv, write_csv

    cols = read_csv(EXAMPLES / "lab_record.csv")
    drop = np.sort(np.random.default_rng(4).choice(np.arange(10, len(cols["time"]) - 10), 12, replace=False))
    keep = np.ones(len(cols["time"]), dtype=bool)
    keep[drop] = False
    r = load_record(write_csv(tmp_path / "dropped.csv", {k: v[keep] for k, v in cols.items()}))
    assert int(np.sum(~r.observed)) == 12 and any("12 dropped sample(s)" in n for n in r.notes), r.notes
    _fits_like_the_clean_record(clean_fit, r)


@pytest.mark.parametrize("jitter", [0.01, 0.04])
def test_a_jittered_clock_fits_like_the_uniform_record(tmp_path, clean_fit, jitter):
    from ipmc_fmu.controller.reporting.results import read_csv, write_csv

    cols = read_csv(EXAMPLES / "lab_record.csv")
    dt = float(cols["time"][1] - cols["time"][0])
    cols["time"] = cols["time"] + np.random.default_rng(5).uniform(-jitter, jitter, len(cols["time"])) * dt
    _fits_like_the_clean_record(clean_fit, load_record(write_csv(tmp_path / "jittered.csv", cols)))


def test_a_clock_off_its_grid_is_refused_with_where(tmp_path):
    from ipmc_fmu.controller.reporting.results import read_csv, write_csv

    cols = read_csv(EXAMPLES / "lab_record.csv")
    cols["time"][100] += 0.4 * (cols["time"][1] - cols["time"][0])
    with pytest.raises(ValueError, match=r"data row 101: sampling is not uniform .* more than 5% of it"):
        load_record(write_csv(tmp_path / "off.csv", cols))


def _cut(cols: dict, start: int) -> dict:
    cut = {k: v[start:] for k, v in cols.items()}
    cut["time"] = cut["time"] - cut["time"][0]
    return cut


@pytest.fixture(scope="module")
def held_then_stepped(ipmc_fmu):
    """15 s of 0.2 V from rest, then 25 s of steps within +-0.3 V, at 1 kHz."""
    from ipmc_fmu.controller.identification.fit import step_sequence

    return lab_columns(ipmc_fmu, np.r_[np.full(15000, 0.2), step_sequence(3, 25.0, 1e-3, 0.3)], 1e-3, 1)


def test_a_record_cut_inside_a_hold_is_fitted_with_its_initial_state(tmp_path, held_then_stepped, capsys):
    """Its first 10 s cut off: refused as not at rest, with the hint; with --initial-state fit, the 10 s of 0.2 V
    found within its interval and every parameter within 1.5 of its half-widths of the strip."""
    import json

    from ipmc_fmu.controller.reporting.results import write_csv

    path = write_csv(tmp_path / "cut.csv", _cut(held_then_stepped, 10000))
    with pytest.raises(ValueError, match=r"does not start from rest.*\(--initial-state fit\)"):
        load_record(path)
    out = tmp_path / "params.json"
    assert main(["identify", str(path), "--initial-state", "fit", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "initial state of cut.csv: as after 0.2 V held from rest for " in text, text
    doc = json.loads(out.read_text())
    held = doc["initial_state"]["cut.csv"]
    assert held["held_V"] == 0.2 and held["held_s"]["ci95"][0] <= 10.0 <= held["held_s"]["ci95"][1], held
    for name, truth in STRIP.items():
        e = doc["parameters"][name]
        assert abs(e["value"] - truth) <= 1.5 * (e["ci95"][1] - e["ci95"][0]) / 2, (name, e, truth)
    assert not doc["warnings"], doc["warnings"]


def test_a_record_from_rest_keeps_its_fit_with_initial_state_fit(tmp_path, held_then_stepped):
    from ipmc_fmu.controller.identification.fit import fit
    from ipmc_fmu.controller.reporting.results import write_csv

    r = load_record(write_csv(tmp_path / "full.csv", held_then_stepped))
    at_rest, fitted = fit([r]), fit([r], initial_state="fit")
    (volts, held), = fitted.initial_state.values()
    assert held.ci95[0] == 0.0 and held.value < 0.01, held
    for name, e in at_rest.estimates.items():
        assert abs(fitted.estimates[name].value - e.value) < 0.2 * (e.ci95[1] - e.ci95[0]) / 2, name


def test_a_start_outside_the_family_is_named_not_fitted_silently(tmp_path, held_then_stepped):
    """Cut inside the steps, the state is no hold's: the fit says so and what to do."""
    from ipmc_fmu.controller.identification.fit import NOT_A_HOLD, fit
    from ipmc_fmu.controller.reporting.results import write_csv

    r = load_record(write_csv(tmp_path / "steps.csv", _cut(held_then_stepped, 25000)), initial_state="fit")
    res = fit([r], initial_state="fit")
    assert any(NOT_A_HOLD in w for w in res.warnings), res.warnings


@pytest.mark.slow
def test_a_10_khz_record_is_decimated_by_the_stated_rule_only_when_asked(ipmc_fmu, tmp_path):
    """A 10 kHz record of steps held over whole 1 ms steps: fitted as it is (the note names --decimate), or decimated
    by 10 when asked, which fits like the same experiment recorded at 1 kHz, within its intervals."""
    from ipmc_fmu.controller.identification.fit import fit, step_sequence
    from ipmc_fmu.controller.reporting.results import write_csv

    V = step_sequence(8, 12.0, 1e-3, 0.3)
    path = write_csv(tmp_path / "fast.csv", lab_columns(ipmc_fmu, np.repeat(V, 10), 1e-4, 2))
    fast = load_record(path)
    assert fast.dt == pytest.approx(1e-4) and any("--decimate 10 fits it at about 1 kHz" in n for n in fast.notes)
    slow = load_record(path, decimate=10)
    said = [n for n in slow.notes if "decimated by 10 as asked" in n]
    assert said and "V the mean over each new step" in said[0] and "within 0 of" in said[0], slow.notes
    assert slow.dt == pytest.approx(1e-3) and len(slow.i) == len(V) - 1
    reference = fit([load_record(write_csv(tmp_path / "khz.csv", lab_columns(ipmc_fmu, V, 1e-3, 3)))])
    res = fit([slow])
    for name, e in reference.estimates.items():
        assert e.ci95[0] - (e.ci95[1] - e.ci95[0]) / 2 <= res.estimates[name].value <= e.ci95[1] + (
            e.ci95[1] - e.ci95[0]) / 2, (name, res.estimates[name], e)
