"""The Python FMUs (IPMC, LaserSensor, VoltageDriver) choose their Python: built in one venv that is then deleted, it
runs in a C host against a second venv
named by IPMC_PYTHON (numpy loaded from there); a venv without numpy, a missing path or a Python without libpython
give NULL with a message naming what is missing, the interpreter and the paths it tried."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy
import numpy as np
import pytest
from hosts import c_host, host_rows, unpack

ROOT = Path(__file__).resolve().parent.parent
KINDS = {"IPMC": ("V", "0.1714", "y_tip"), "LaserSensor": ("y", "0.001", "y_meas"),
         "VoltageDriver": ("V_cmd", "0.5", "V")}


def _venv(path: Path, *flags: str) -> Path:
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", *flags, str(path)], check=True, timeout=120)
    return path


def _site(venv: Path) -> Path:
    out = subprocess.run([str(venv / "bin" / "python"), "-c",
                          "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                         capture_output=True, text=True, check=True)
    return Path(out.stdout.strip())


@pytest.mark.slow
def test_ipmc_python_selects_the_interpreter_and_missing_pieces_are_named(tmp_path):
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        pytest.skip("this Python has no libpython shared library; the C host cannot embed it")
    build_venv = _venv(tmp_path / "build-venv")
    # the build venv sees this environment's packages (pythonfmu, casadi, ...), whether it is a venv or the base:
    # the sys.path of a fresh interpreter, not this process's, where the Python FMUs run in-process by earlier
    # tests put their resources/ (with pythonfmu copies lacking the builder's binaries) first
    fresh = subprocess.run([sys.executable, "-c", "import json, sys; print(json.dumps(sys.path))"],
                           capture_output=True, text=True, check=True, cwd=tmp_path)
    outer = [p for p in json.loads(fresh.stdout) if p and Path(p).is_dir() and Path(p).resolve() != ROOT]
    # as site directories, so that their own .pth files (an editable install's finder of ipmc_fmu) take effect
    (_site(build_venv) / "outer_environment.pth").write_text(f"import site; list(map(site.addsitedir, {outer!r}))\n")
    dist = tmp_path / "dist"
    built = subprocess.run([str(build_venv / "bin" / "python"), "-c",
                            f"from pathlib import Path; "
                            f"from ipmc_fmu.fmu_src import build; d = Path({str(dist)!r}); build.build_ipmc(d); "
                            f"build.build_sensor(d); build.build_driver(d)"],
                           capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stdout[-2000:] + built.stderr[-4000:]
    shutil.rmtree(build_venv)  # the build's own venv is gone
    exe = c_host(tmp_path)
    with_numpy = _venv(tmp_path / "venv-with-numpy")
    np_dir = Path(numpy.__file__).parent
    for d in (np_dir, np_dir.parent / "numpy.libs"):
        if d.exists():
            shutil.copytree(d, _site(with_numpy) / d.name, symlinks=True)
    bare = _venv(tmp_path / "venv-bare")
    fake = tmp_path / "fake-prefix"
    (fake / "bin").mkdir(parents=True)
    (fake / "bin" / "python3").write_text("")

    for kind, (inp, value, out) in KINDS.items():
        folder = tmp_path / kind
        guid, vrs = unpack(dist / f"{kind}.fmu", folder)

        def host(python: str, folder=folder, kind=kind, guid=guid, vrs=vrs, inp=inp, value=value, out=out):
            env = {"PATH": "/usr/bin:/bin", "HOST_PRINT_MAPS": "multiarray",
                   **({"IPMC_PYTHON": python} if python else {})}
            return subprocess.run([str(exe), str(folder), kind, guid, vrs[inp], value, "0.001", "200", vrs[out]],
                                  capture_output=True, text=True, env=env, timeout=300)

        reference = host("")
        assert reference.returncode == 0, (kind, reference.stderr[-3000:])
        r = host(str(with_numpy / "bin" / "python"))
        assert r.returncode == 0, (kind, r.stderr[-3000:])
        np.testing.assert_array_equal(host_rows(r.stdout), host_rows(reference.stdout))
        mapped = [ln for ln in r.stderr.splitlines() if ln.startswith("mapped")]
        assert mapped and all(str(with_numpy) in ln for ln in mapped), (kind, mapped)  # numpy from the named venv
        assert host(str(with_numpy)).returncode == 0  # its prefix works as well as its interpreter

        r = host(str(bare / "bin" / "python"))
        assert r.returncode == 4 and "instantiate failed" in r.stderr, (kind, r.stderr[-3000:])
        assert "numpy cannot be imported" in r.stderr and str(bare) in r.stderr and "sys.path" in r.stderr, r.stderr
        assert "IPMC_PYTHON" in r.stderr

        r = host(str(tmp_path / "no-such-python"))
        assert r.returncode == 4 and "no such file or folder" in r.stderr, (kind, r.stderr)
        r = host(str(fake))
        assert r.returncode == 4 and "no libpython" in r.stderr, (kind, r.stderr)



def _other_pythons() -> list:
    """CPython interpreters of another minor version than this one (PATH, pyenv), one per version."""
    import glob

    found = {}
    for minor in range(10, 15):
        if minor == sys.version_info.minor:
            continue
        names = sorted(glob.glob(str(Path.home() / f".pyenv/versions/3.{minor}.*/bin/python3.{minor}")))
        names += [shutil.which(f"python3.{minor}") or ""]
        for exe in filter(None, names):  # a pyenv shim on PATH may name no installed version: it must run
            r = subprocess.run([exe, "-c", "import venv"], capture_output=True, timeout=60)
            if r.returncode == 0:
                found[minor] = exe
                break
    return list(found.values())


@pytest.mark.slow
@pytest.mark.network
def test_a_python_host_of_another_minor_version_runs_the_python_fmus(ipmc_fmu, tmp_path):
    """Built on this Python, IPMC.fmu runs in fmpy on another CPython >= 3.10 (the README's table says so)."""
    others = _other_pythons()
    if not others:
        print("SKIP reason: no CPython of another minor version (python3.1X on PATH or in ~/.pyenv)")
        pytest.skip("no CPython of another minor version on this machine")
    code = ("import sys; from fmpy import simulate_fmu; r = simulate_fmu(sys.argv[1], stop_time=2.0, "
            "start_values={'V': 0.1714}); print('TIP', repr(float(r['y_tip'][-1])))")
    from fmpy import simulate_fmu

    here = float(simulate_fmu(str(ipmc_fmu), stop_time=2.0, start_values={"V": 0.1714})["y_tip"][-1])
    for exe in others[-1:]:  # the newest other version: each costs a venv with numpy and fmpy from PyPI
        venv = tmp_path / Path(exe).name
        subprocess.run([exe, "-m", "venv", str(venv)], check=True, timeout=300)
        r = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "numpy", "fmpy"],
                           capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, r.stderr[-2000:]
        r = subprocess.run([str(venv / "bin" / "python"), "-c", code, str(ipmc_fmu)], capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, (exe, r.stderr[-3000:])
        tip = float(r.stdout.split("TIP")[1])
        print(f"{exe}: y_tip(2 s) = {tip!r}, here {here!r}")
        assert tip == pytest.approx(here, rel=1e-12) and tip > 1e-3, exe
