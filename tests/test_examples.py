"""The examples cannot rot: the notebook is executed (nbclient) and the script run, each in an empty folder."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture()
def workdir(tmp_path, fmu_dir):
    shutil.copytree(fmu_dir, tmp_path / "dist")  # the examples build into ./dist when it is missing
    return tmp_path


@pytest.mark.slow
def test_quickstart_notebook_executes(workdir):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(ROOT / "examples" / "quickstart.ipynb", as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(workdir)}}).execute()
    text = "\n".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "tip after 20 s: 4.4" in text and "r_0: 1" in text and "RMS tracking error" in text
    images = sum("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))
    assert images >= 3  # the plots are inline


@pytest.mark.slow
def test_quickstart_script_runs_without_jupyter(workdir):
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "quickstart.py")], capture_output=True, text=True,
                       cwd=workdir, timeout=600, env={"PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"})
    assert r.returncode == 0, r.stderr[-3000:]
    assert "C_0: 0.05" in r.stdout and (workdir / "quickstart_1.png").is_file()
