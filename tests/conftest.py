"""Shared fixtures: the FMUs are built once per test run into a temporary directory, which the parallel workers
(pytest-xdist, pyproject.toml's addopts) share: the first to need it builds it, the others wait for it."""
from __future__ import annotations

import fcntl
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import pytest

ROOT = Path(__file__).resolve().parent.parent


@contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive lock on path, held by one process of the run at a time."""
    with open(path, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def shared_build(tmp_path_factory, name: str, build: Callable[[Path], None]) -> Path:
    """A folder of the whole run (every worker's), made once by build(folder) under a lock."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if base.name.startswith("popen-gw") else base  # xdist: each worker's basetemp is below
    out, done = root / f"shared-{name}", root / f"shared-{name}.done"
    with _locked(root / f"shared-{name}.lock"):
        if not done.exists():
            out.mkdir(exist_ok=True)
            build(out)
            done.touch()
    return out


def _build_dist(out: Path) -> None:
    from ipmc_fmu import build_fmu
    from ipmc_fmu.controller.experiments.closed_loop import controller_sources
    from ipmc_fmu.fmu_src.build.documentation import documentation_html
    from ipmc_fmu.fmu_src.build.python_fmu import package_fmu

    build_fmu.build_all(out, controller=controller_sources)
    # a third-party-style FMU (tests/fmus/lowpass_fmu.py) packaged like the project's, beside them
    package_fmu(ROOT / "tests" / "fmus" / "lowpass_fmu.py", "LowPass",
                lambda meta: documentation_html("LowPass", "test FMU", meta, []), out)


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """Directory holding freshly built FMUs of this checkout (and LowPass.fmu); tests only read it."""
    return shared_build(tmp_path_factory, "dist", _build_dist)


@pytest.fixture(scope="session")
def lowpass_fmu(fmu_dir) -> Path:
    """A third-party-style FMU (tests/fmus/lowpass_fmu.py) packaged like the project's."""
    return fmu_dir / "LowPass.fmu"


@pytest.fixture(scope="session")
def ipmc_fmu(fmu_dir) -> Path:
    """Path of a freshly built IPMC.fmu."""
    return fmu_dir / "IPMC.fmu"
