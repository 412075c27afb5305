"""The installed wheel, not the checkout: `ipmc demo` from an empty folder of a fresh virtual environment."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
@pytest.mark.network
def test_wheel_in_a_fresh_venv_builds_and_runs_from_an_empty_folder(tmp_path):
    wheels = tmp_path / "wheels"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(ROOT)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    wheel = next(wheels.glob("ipmc_fmu-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    r = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", str(wheel)],
                       capture_output=True, text=True, timeout=1500)
    assert r.returncode == 0, r.stderr[-3000:]
    work = tmp_path / "empty"
    work.mkdir()
    from ipmc_fmu.controller.compiled.cache import cache_dir

    # the outer compiler caches (objects, the controller's libraries): the same compilers, the same objects
    env = {"PATH": f"{venv / 'bin'}:/usr/bin:/bin", "HOME": str(tmp_path), "MPLBACKEND": "Agg",
           "IPMC_CACHE_DIR": str(cache_dir())}
    import zipfile

    tops = {n.split("/")[0] for n in zipfile.ZipFile(wheel).namelist() if ".dist-info/" not in n}
    assert tops == {"ipmc_fmu"}, tops  # one import name in site-packages
    where = subprocess.run([str(venv / "bin" / "python"), "-c", "import ipmc_fmu.controller, ipmc_fmu.fmu_src; "
                            "print(ipmc_fmu.controller.__file__)\ntry:\n    import models\nexcept ImportError:\n"
                            "    print('no bare models')"],
                           capture_output=True, text=True, cwd=work, env=env, timeout=120)
    assert str(venv) in where.stdout and "no bare models" in where.stdout, where  # the wheel's code, one name
    r = subprocess.run([str(venv / "bin" / "ipmc"), "demo", "--duration", "1.0", "--no-progress"],
                       capture_output=True, text=True, cwd=work, env=env, timeout=1500)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-3000:])
    assert "Traceback" not in r.stderr
    for name in ("IPMC.fmu", "IPMC_native.fmu", "VoltageDriver.fmu", "LaserSensor.fmu", "OpenLoopBench.ssp"):
        assert (work / "dist" / name).is_file(), name
    for name in ("results.csv", "summary.json", "control.png"):
        assert (work / "out" / "demo" / name).is_file(), name
    r = subprocess.run([str(venv / "bin" / "ipmc"), "control", "--scenario", "step", "--controller", "pid",
                        "--duration", "0.5", "--no-progress", "--out", "pid"], capture_output=True, text=True,
                       cwd=work, env=env, timeout=600)
    assert r.returncode == 0 and (work / "pid" / "results.csv").is_file(), r.stderr[-3000:]


def test_every_package_of_the_checkout_installs_under_the_one_name():
    """pyproject.toml lists each package folder as ipmc_fmu.<folder> and its data files exist."""
    tomllib = pytest.importorskip("tomllib", reason="tomllib is in the standard library from Python 3.11")

    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert conf["package-dir"] == {"ipmc_fmu": "."}
    found = {"ipmc_fmu"} | {"ipmc_fmu." + ".".join(p.parent.relative_to(ROOT).parts)
                            for d in ("models", "controller", "fmu_src") for p in (ROOT / d).rglob("__init__.py")}
    assert set(conf["packages"]) == found
    for package, patterns in conf["package-data"].items():
        folder = ROOT.joinpath(*package.split(".")[1:])
        for pattern in patterns:
            assert list(folder.glob(pattern)), f"{package}: {pattern} matches nothing"
    assert conf.get("py-modules") is None  # build_fmu.py installs as ipmc_fmu.build_fmu, not as a top-level name
