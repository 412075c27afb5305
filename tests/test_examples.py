"""The examples cannot rot: the notebook is executed (nbclient) and the script run, each from an empty folder that
they leave empty (they write into $IPMC_EXAMPLES_DIR, ~/ipmc-fmu-examples by default); the notebook is the script's."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture()
def workdir(tmp_path, fmu_dir, monkeypatch):
    """(an empty folder to run from, the examples' own folder holding the session's FMUs in dist/)."""
    own = tmp_path / "examples_out"
    shutil.copytree(fmu_dir, own / "dist")  # the examples build into their dist/ what is missing there
    monkeypatch.setenv("IPMC_EXAMPLES_DIR", str(own))
    (tmp_path / "cwd").mkdir()
    return tmp_path / "cwd", own


def test_the_notebook_is_the_scripts():
    """examples/quickstart.ipynb is examples/quickstart.py's cells (python examples/notebook.py writes it)."""
    import importlib.util
    import json

    spec = importlib.util.spec_from_file_location("notebook", ROOT / "examples" / "notebook.py")
    notebook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(notebook)
    script = (ROOT / "examples" / "quickstart.py").read_text(encoding="utf-8")
    shipped = json.loads((ROOT / "examples" / "quickstart.ipynb").read_text(encoding="utf-8"))
    assert shipped == notebook.notebook(script)
    assert sum(c["cell_type"] == "code" for c in shipped["cells"]) == script.count("# %%\n")


@pytest.mark.slow
def test_quickstart_notebook_executes(workdir):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    cwd, own = workdir
    nb = nbformat.read(ROOT / "examples" / "quickstart.ipynb", as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(cwd)}}).execute()
    text = "\n".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "tip after 20 s: 4.4" in text and "r_0: 1" in text and "RMS tracking error" in text
    assert "your strip: RMS tracking error" in text
    images = sum("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))
    assert images >= 3  # the plots are inline
    assert not list(cwd.iterdir()) and (own / "quickstart" / "params.json").is_file()


@pytest.mark.slow
def test_quickstart_script_runs_without_jupyter(workdir):
    cwd, own = workdir
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "quickstart.py")], capture_output=True, text=True,
                       cwd=cwd, timeout=600, env={"PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg",
                                                  "IPMC_EXAMPLES_DIR": str(own)})
    assert r.returncode == 0, r.stderr[-3000:]
    assert "C_0: 0.05" in r.stdout and (own / "quickstart" / "quickstart_1.png").is_file()
    assert not list(cwd.iterdir())  # nothing where it was started from
    assert "your strip: RMS tracking error" in r.stdout


def test_the_readme_interface_table_is_the_fmus_model_description(fmu_dir):
    import zipfile

    from ipmc_fmu.fmu_src.build.documentation import README_BEGIN, README_END, interface_markdown

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    shown = text.split(README_BEGIN, 1)[1].split(README_END, 1)[0].strip()
    for fmu in ("IPMC.fmu", "IPMC_native.fmu"):  # one interface (regenerate: python -m fmu_src.documentation)
        with zipfile.ZipFile(fmu_dir / fmu) as z:
            table = interface_markdown(z.read("modelDescription.xml"))
        # IPMC_native's Model Exchange states and derivatives follow: the README's Model Exchange paragraph
        rows = [r for r in table.splitlines() if not r.startswith(("| `x.", "| `der(x."))]
        assert shown == "\n".join(rows), fmu
    for name in ("x.q", "x.m_r", "x.m_c", "x.w", "x.eta", "x.eta_dot"):
        assert f"`{name}`" in text


def test_the_readme_fmpy_lines_write_a_result(fmu_dir, tmp_path):
    fmpy = Path(sys.executable).parent / "fmpy"
    if not fmpy.exists():
        print(f"SKIP reason: no fmpy console script beside {sys.executable}")
        pytest.skip("the fmpy console script is not installed beside this Python")
    out = tmp_path / "step.csv"
    r = subprocess.run([str(fmpy), "simulate", str(fmu_dir / "IPMC.fmu"), "--start-values", "V", "0.1714",
                        "--output-file", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = out.read_text().splitlines()
    assert rows[0].startswith('"time","i","y_tip"') and len(rows) > 100
    assert float(rows[-1].split(",")[2]) > 3e-3  # the 171.4 mV step bends the tip by millimetres within 10 s


@pytest.mark.slow
def test_the_example_files_of_the_readme_run(fmu_dir, tmp_path):
    import json

    from ipmc_fmu.controller.cli.main import main

    examples = ROOT / "examples"
    assert main(["identify", str(examples / "lab_record.csv"), "--out", str(tmp_path / "p.json")]) == 0
    fitted = json.loads((tmp_path / "p.json").read_text())["parameters"]
    lo, hi = fitted["r_0"]["ci95"]
    assert lo <= 105.0 <= hi and json.loads((tmp_path / "p.json").read_text())["converged"]  # the record's strip
    for extra in (["--system", str(examples / "system.json")], ["--reference", str(examples / "reference.csv")]):
        out = tmp_path / extra[0].strip("-")
        assert main(["--dist", str(fmu_dir), "control", *extra, "--duration", "1", "--no-progress",
                     "--out", str(out)]) == 0
        s = json.loads((out / "summary.json").read_text())
        assert s["completed"] and s["rms_error_m"] < 20e-6, s["rms_error_m"]
    assert json.loads((tmp_path / "system" / "summary.json").read_text())["fmus"]["ipmc"]["file"] == "IPMC_native.fmu"


def test_the_readme_python_imports_work():
    """The import lines the README gives for the one import name ipmc_fmu run as written."""
    import re

    readme = (ROOT / "README.md").read_text()
    lines = re.findall(r"`((?:from ipmc_fmu|import ipmc_fmu)[^`]*)`", readme)
    assert len(lines) >= 3, lines
    for line in lines:
        exec(compile(line, "README.md", "exec"), {})


def test_every_mark_of_the_readme_host_table_is_a_test_that_exists():
    """The README's table of hosts: each [n] is a note naming test functions of tests/, and each of those exists."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## Which host runs which FMU"):text.index("<!-- /hosts -->")]
    table = [line for line in section.splitlines() if line.startswith("| ") and "---" not in line][1:]
    notes = dict(re.findall(r"^(\d+)\. (.*(?:\n {3,}.*)*)", section.split("<!-- hosts")[1], flags=re.M))
    assert table and notes
    for row in table:
        for mark in re.findall(r"\[(\d+)\]", row):
            assert mark in notes, (row, mark)
    for n, note in notes.items():
        refs = re.findall(r"`(test_\w+\.py)::(test_\w+)`", note)
        refs += [(refs[0][0], f) for f in re.findall(r"`(test_\w+)`", note)] if refs else []
        assert refs, (n, note)
        for path, function in refs:
            source = (Path(__file__).parent / path).read_text(encoding="utf-8")
            assert f"def {function}(" in source, (n, path, function)
