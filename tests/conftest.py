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


# The longest tests (or modules whose tests share one long fixture), with their cold-cache seconds on a 2-core
# machine: started first, spread over the workers, so that none of them is the last thing a worker runs.
HEAVY = {
    "tests/test_platforms.py": 230,  # the five-platform build (zig), then its tests, on one worker
    "tests/test_packaging.py::test_wheel_in_a_fresh_venv": 120,
    "tests/test_own_strip.py": 110,  # the strip's build, then its tests
    "tests/test_identification.py::test_intervals_under_lab_noise[white]": 60,
    "tests/test_identification.py::test_intervals_under_lab_noise[relative]": 60,
    "tests/test_identification.py::test_intervals_under_lab_noise[lowpass 2 ms]": 60,
    "tests/test_identification.py::test_intervals_under_lab_noise[lowpass 20 ms + 50 Hz]": 60,
    "tests/test_identification.py::test_intervals_under_lab_noise[quantised]": 60,
    "tests/test_bench_native.py::test_two_copies_of_every_native_fmu": 53,
    "tests/test_controller_c.py::test_the_library_example": 50,
    "tests/test_fmu_fuzz.py": 200,
    "tests/test_fmi3.py::test_two_copies_of_ipmc3": 36,
    "tests/test_fmu.py::test_runs_in_a_fresh_venv": 30,
    "tests/test_fmu_python.py::test_a_python_host_of_another_minor_version": 29,
    "tests/test_identification.py::test_round_trip": 26,
    "tests/test_examples.py": 40,
    "tests/test_fmu_leaks.py": 60,
    "tests/test_fmu_isolation.py": 50,
}


def pytest_collection_modifyitems(config, items) -> None:
    """With parallel workers, order the run so that each worker's first share starts with long tests of its own."""
    workers = config.getoption("numprocesses", None) if config.pluginmanager.has_plugin("xdist") else None
    if not workers or str(workers) in ("0", "None") or config.getoption("markexpr", ""):
        return  # one process, or a selection (the inner loop leaves the long tests out): collection order
    try:
        k = max(2, int(workers))
    except (TypeError, ValueError):  # "auto", "logical": one per core, as xdist counts them
        import os

        k = max(2, len(os.sched_getaffinity(0)))
    groups = {key: [it for it in items if it.nodeid.startswith(key)] for key in HEAVY}
    taken = {id(it) for g in groups.values() for it in g}
    buckets, load = [[] for _ in range(k)], [0.0] * k
    for key in sorted(HEAVY, key=HEAVY.get, reverse=True):  # longest first, each to the least loaded worker
        b = load.index(min(load))
        buckets[b] += groups[key]
        load[b] += HEAVY[key]
    rest = [it for it in items if id(it) not in taken]
    size = -(-len(items) // k)
    for bucket in buckets:  # then the rest, in collection order, to even the initial shares' lengths
        need = max(0, size - len(bucket))
        bucket += rest[:need]
        del rest[:need]
    buckets[-1] += rest
    items[:] = [it for bucket in buckets for it in bucket]
