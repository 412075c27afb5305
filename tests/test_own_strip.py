"""One parameter set through every command: the FMUs, the MPC and the EKF of the strip; builds that never surprise."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_build

from ipmc_fmu.controller.cli.main import main
from ipmc_fmu.fmu_src.build import ALL_FILES, ensure_built
from ipmc_fmu.fmu_src.build.manifest import file_sha256, read_manifest
from ipmc_fmu.models import IPMCParams
from ipmc_fmu.models.params_file import parameter_set

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow  # two full builds (~40 s each)
STRIP = {"R_p": 420.0, "r_0": 118.0, "C_0": 0.034, "beta_c": 0.45, "k_y": 2.7, "E": 310e6}


@pytest.fixture(scope="module")
def strip_params(tmp_path_factory) -> Path:
    """A params.json in the layout `ipmc identify` writes (values with intervals)."""
    path = tmp_path_factory.mktemp("strip") / "params.json"
    path.write_text(json.dumps({"parameters": {k: {"value": v, "ci95": [0.99 * v, 1.01 * v]}
                                               for k, v in STRIP.items()}, "converged": True}))
    return path


@pytest.fixture(scope="module")
def strip_dist(tmp_path_factory, fmu_dir, strip_params) -> Path:
    """A dist holding the Table 1 FMUs and, after `ipmc build --params`, the strip's."""
    def make(dist: Path) -> None:
        shutil.copytree(fmu_dir, dist, dirs_exist_ok=True)
        assert main(["--dist", str(dist), "build", "--params", str(strip_params)]) == 0

    return shared_build(tmp_path_factory, "strip_dist", make)  # once for every worker of the run; tests only read it


def _ipmc_default(fmu: Path, name: str) -> float:
    import re

    xml = zipfile.ZipFile(fmu).read("modelDescription.xml").decode()
    return float(re.search(rf'name="{name}"[^>]*>\s*<Real[^>]*start="([^"]+)"', xml).group(1))


def test_the_manifest_names_the_parameters_and_every_file(fmu_dir, strip_dist, strip_params):
    table, strip = read_manifest(fmu_dir), read_manifest(strip_dist)
    assert table["parameters"]["sha256"] == parameter_set().sha256
    assert strip["parameters"]["sha256"] == parameter_set(strip_params).sha256 != parameter_set().sha256
    assert strip["parameters"]["values"]["r_0"] == 118.0 and strip["parameters"]["values"]["L"] == IPMCParams().L
    for name in ALL_FILES:
        assert strip["files"][name]["sha256"] == file_sha256(strip_dist / name), name
    assert strip["files"]["IPMC.fmu"]["guid"] and strip["files"]["OpenLoopBench.ssp"]["guid"] is None
    assert _ipmc_default(strip_dist / "IPMC.fmu", "r_0") == 118.0 and _ipmc_default(fmu_dir / "IPMC.fmu", "r_0") == 91.3


def test_a_current_folder_is_not_rebuilt_and_a_missing_file_is_rebuilt_alone(strip_dist, strip_params, tmp_path):
    dist = tmp_path / "dist"
    shutil.copytree(strip_dist, dist)
    before = {n: file_sha256(dist / n) for n in ALL_FILES}
    written = {n: (dist / n).stat().st_mtime_ns for n in ALL_FILES}
    logged = []
    assert ensure_built(dist, strip_params, log=logged.append) == dist and not logged
    (dist / "LaserSensor.fmu").unlink()
    assert ensure_built(dist, strip_params, log=logged.append) == dist
    rebuilt = sorted(n for n in ALL_FILES if (dist / n).stat().st_mtime_ns != written[n])
    # built again, it is the same bytes: the SSPs that hold a copy of it are current and stay as they were
    assert rebuilt == ["LaserSensor.fmu"], rebuilt
    assert {n: file_sha256(dist / n) for n in ALL_FILES} == before


def test_fmus_of_other_parameters_are_never_replaced_but_built_beside(strip_dist, tmp_path):
    dist = tmp_path / "dist"
    shutil.copytree(strip_dist, dist)
    before = file_sha256(dist / "IPMC.fmu")
    logged = []
    folder = ensure_built(dist, None, log=logged.append)  # Table 1, as `ipmc demo` asks
    assert folder == dist / f"params-{parameter_set().sha256[:12]}" and file_sha256(dist / "IPMC.fmu") == before
    assert any("holds the FMUs of" in m and "beside them" in m for m in logged), logged
    assert read_manifest(folder)["parameters"]["sha256"] == parameter_set().sha256
    assert ensure_built(dist, None, log=logged.append) == folder  # found again, not rebuilt


def test_control_with_params_runs_the_strip_and_records_what_ran(strip_dist, strip_params, tmp_path):
    out = tmp_path / "run"
    assert main(["--dist", str(strip_dist), "control", "--params", str(strip_params), "--scenario", "sine",
                 "--duration", "1.5", "--mismatch", "r_0=1.1", "--no-progress", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["parameters"]["sha256"] == parameter_set(strip_params).sha256
    assert s["parameters"]["values"]["r_0"] == 118.0 and s["mismatch"] == {"r_0": pytest.approx(1.1 * 118.0)}
    manifest = read_manifest(strip_dist)["files"]
    assert set(s["fmus"]) == {"driver", "ipmc", "sensor"}
    for entry in s["fmus"].values():
        assert manifest[entry["file"]]["sha256"] == entry["sha256"] and manifest[entry["file"]]["guid"] == entry["guid"]


def test_the_controller_uses_the_strip_not_table_1(strip_dist, strip_params, fmu_dir):
    """On the strip's plant, the strip's MPC tracks as the nominal bench does; Table 1's controller does not."""
    from ipmc_fmu.controller.experiments.closed_loop import RunSettings, run

    strip = run(strip_dist, RunSettings(duration=4.0, params=parameter_set(strip_params)))
    # Table 1's controller on the same plant: the Table 1 bench with the strip's values as the plant's start values
    table = run(fmu_dir, RunSettings(duration=4.0, mismatch=dict(STRIP)))
    assert strip.summary["rms_error_m"] < 4e-6, strip.summary["rms_error_m"]
    assert table.summary["rms_error_m"] > 2 * strip.summary["rms_error_m"], table.summary["rms_error_m"]


def test_demo_does_not_replace_a_params_build(strip_dist, tmp_path):
    dist = tmp_path / "dist"
    shutil.copytree(strip_dist, dist)
    before = file_sha256(dist / "IPMC.fmu")
    assert main(["--dist", str(dist), "demo", "--duration", "1.2", "--no-progress", "--out", str(tmp_path / "d")]) == 0
    assert file_sha256(dist / "IPMC.fmu") == before and _ipmc_default(dist / "IPMC.fmu", "r_0") == 118.0
    s = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert s["parameters"]["sha256"] == parameter_set().sha256


@pytest.mark.slow
def test_simulate_with_params_runs_the_strips_ssp(strip_dist, strip_params, fmu_dir, tmp_path):
    tips = {}
    for label, extra, dist in (("strip", ["--params", str(strip_params)], strip_dist), ("table", [], fmu_dir)):
        out = tmp_path / label
        assert main(["--dist", str(dist), "simulate", "--bench", "step", "--duration", "3", *extra,
                     "--out", str(out)]) == 0
        s = json.loads((out / "summary.json").read_text())
        tips[label] = s["y_tip_final_m"]
        assert s["fmus"]["resources/IPMC.fmu"]["sha256"] == read_manifest(dist)["files"]["IPMC.fmu"]["sha256"]
    # the settled tip scales as k_y / R_s(0) (section 5.5): the strip's own FMU ran
    p, q = IPMCParams().replace(**STRIP), IPMCParams()
    expected = (p.k_y * (1 + p.r_1) / p.r_0) / (q.k_y * (1 + q.r_1) / q.r_0)
    assert tips["strip"] / tips["table"] == pytest.approx(expected, rel=0.05)


@pytest.mark.slow
@pytest.mark.cluster
def test_a_sweep_refuses_to_resume_on_other_fmus_or_parameters(strip_dist, strip_params, fmu_dir, tmp_path):
    pytest.importorskip("dask.distributed")
    args = ["sweep", "--scenario", "sine", "--samples", "2", "--spread", "r_0=0.1", "--duration", "1.1",
            "--workers", "1", "--no-progress", "--out", str(tmp_path / "sw")]
    assert main(["--dist", str(strip_dist), *args, "--params", str(strip_params)]) == 0
    stored = json.loads((tmp_path / "sw" / "campaign.json").read_text())
    assert stored["parameters"]["sha256"] == parameter_set(strip_params).sha256
    recorded = read_manifest(strip_dist)["files"]["IPMC.fmu"]
    assert stored["fmus"]["IPMC.fmu"] == {k: recorded[k] for k in ("sha256", "guid")}
    rows = [json.loads(f.read_text()) for f in sorted((tmp_path / "sw" / "samples").glob("*.json"))]
    assert all(abs(r["r_0"] / 118.0 - 1) <= 0.1 for r in rows)  # the spread is around the strip
    assert main(["--dist", str(fmu_dir), *args[:4], "4", *args[5:]]) == 2  # Table 1 FMUs and parameters: refused
    assert len(list((tmp_path / "sw" / "samples").glob("*.json"))) == 2


@pytest.mark.slow
def test_own_strip_example_identifies_builds_and_controls_the_strip(tmp_path, fmu_dir):
    """examples/own_strip.py end to end: tracking within 1.5x of the nominal bench, the summary names what ran."""
    own, cwd = tmp_path / "examples_out", tmp_path / "cwd"
    shutil.copytree(fmu_dir, own / "dist")
    cwd.mkdir()
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "own_strip.py")], capture_output=True, text=True,
                       cwd=cwd, timeout=1200, env={"PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg",
                                                   "PYTHONPATH": str(ROOT), "HOME": str(Path.home()),
                                                   "IPMC_EXAMPLES_DIR": str(own)})
    assert r.returncode == 0, r.stderr[-3000:]
    assert not list(cwd.iterdir())  # nothing where it was started from
    out = own / "own_strip"
    mine = json.loads((out / "control" / "summary.json").read_text())
    nominal = json.loads((out / "control_nominal" / "summary.json").read_text())
    assert mine["rms_error_m"] <= 1.5 * nominal["rms_error_m"], (mine["rms_error_m"], nominal["rms_error_m"])
    assert mine["parameters"]["sha256"] == parameter_set(out / "params.json").sha256
    assert mine["parameters"]["source"].endswith("params.json")
    manifest = read_manifest(out / "dist")
    assert mine["fmus"]["ipmc"]["sha256"] == manifest["files"]["IPMC.fmu"]["sha256"]
    assert manifest["parameters"]["sha256"] == mine["parameters"]["sha256"]
    true_strip = json.loads((out / "control_true_strip" / "summary.json").read_text())
    # the identification's remaining error (zeta 1.9 %, E 0.4 %) as a plant mismatch: below 1 um (it was 1.75 um
    # with the RK4 prediction; the nominal bench's 0.26 um is now too tight a yardstick for a mismatched plant)
    assert true_strip["rms_error_m"] < 1e-6, true_strip["rms_error_m"]
    assert np.isfinite(mine["rms_error_m"])


def test_a_fits_parameters_go_straight_into_a_run(strip_dist, strip_params):
    """RunSettings(params=fit(...).params): model parameters (or a dict, or a params.json path) are the strip."""
    from ipmc_fmu.controller.experiments.closed_loop import RunSettings, run

    want = parameter_set(strip_params).sha256
    for given in (IPMCParams().replace(**STRIP), dict(STRIP), strip_params):
        assert RunSettings(params=given).strip().sha256 == want, given
    result = run(strip_dist, RunSettings(duration=0.5, params=IPMCParams().replace(**STRIP)))
    assert result.summary["parameters"]["sha256"] == want
    with pytest.raises(TypeError, match="fit\\(...\\).params"):
        RunSettings(params=42)
