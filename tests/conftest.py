"""Shared fixtures: the FMUs are built once per test session into a temporary directory."""
from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """Directory holding freshly built FMUs of this checkout."""
    from ipmc_fmu import build_fmu
    from ipmc_fmu.controller.experiments.closed_loop import controller_sources

    out = tmp_path_factory.mktemp("dist")
    build_fmu.build_all(out, controller=controller_sources)
    return out


@pytest.fixture(scope="session")
def lowpass_fmu(fmu_dir) -> Path:
    """A third-party-style FMU (tests/fmus/lowpass_fmu.py) packaged like the project's."""
    from ipmc_fmu.fmu_src.build.documentation import documentation_html
    from ipmc_fmu.fmu_src.build.python_fmu import package_fmu

    return package_fmu(Path(__file__).resolve().parent / "fmus" / "lowpass_fmu.py", "LowPass",
                       lambda meta: documentation_html("LowPass", "test FMU", meta, []), fmu_dir)


@pytest.fixture(scope="session")
def ipmc_fmu(fmu_dir) -> Path:
    """Path of a freshly built IPMC.fmu."""
    return fmu_dir / "IPMC.fmu"
