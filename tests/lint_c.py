"""-Wall -Wextra -Werror over every C file the project writes (.ci/run runs it before the tests).

    python tests/lint_c.py

1. Every FMU is built with IPMC_STRICT_C=1 (fmu_src/build/object_cache.py): the fronts, the back ends and the
   controller's C, as they are compiled into each FMU, for Linux and (with MinGW-w64) win64, each file afresh.
   The objects stay in the build cache, so the test session's build after it compiles nothing again.
2. The C that is not inside an FMU: the master's loop (controller/cosim/fast_loop.c), the controller library's
   example (against dist/ipmc_controller/ and IPMC_native's sources), the C hosts of the tests and benchmarks.
Generated C (casadi's, the FMI 3.0 stubs) is not checked: its first lines say it is generated.
Exit status 1 with the compiler's messages on any warning.
"""
from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import List, Sequence

ROOT = Path(__file__).resolve().parent.parent
STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror"]


def build_strictly(dist: Path) -> None:
    """Every FMU of the project built with warnings as errors on its hand-written C."""
    from ipmc_fmu import build_fmu
    from ipmc_fmu.controller.experiments.closed_loop import controller_sources

    os.environ["IPMC_STRICT_C"] = "1"
    try:
        build_fmu.build_all(dist, controller=controller_sources, log=lambda *a: None)
    finally:
        del os.environ["IPMC_STRICT_C"]


def _minimal_native_sources(work: Path) -> Path:
    """benchmarks/bench_fmu.py's minimal native FMU's sources (its model header is generated)."""
    spec = importlib.util.spec_from_file_location("bench_fmu", ROOT / "benchmarks" / "bench_fmu.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    bench.minimal_native(work)
    return work / "minimal_src"


def standalone_checks(dist: Path, work: Path) -> List[Sequence[str]]:
    """The compile commands of the C outside the FMUs, each with the strict flags."""
    from ipmc_fmu.fmu_src.build.ipmc_native import fmi_header_dir

    plant = work / "plant"
    with zipfile.ZipFile(dist / "IPMC_native.fmu") as z:
        for name in z.namelist():
            if name.startswith("sources/"):
                z.extract(name, plant)
    lib, fmi = dist / "ipmc_controller", fmi_header_dir()
    minimal = _minimal_native_sources(work)
    cc = os.environ.get("CC", "cc")
    checks = [
        [cc, *STRICT, "-fPIC", "-c", str(ROOT / "controller/cosim/fast_loop.c")],
        [cc, *STRICT, "-DCASADI_SYMBOL_EXPORT=", f"-I{lib}", f"-I{plant / 'sources'}", "-c",
         str(lib / "example_closed_loop.c")],
        [cc, *STRICT, "-c", str(ROOT / "tests/c_host/host.c")],
        [cc, *STRICT, "-c", str(ROOT / "tests/c_host/host3.c")],
        [cc, *STRICT, "-c", str(ROOT / "tests/c_host/shared_host.c")],
        [cc, *STRICT, "-fPIC", f"-I{fmi}", "-c", str(ROOT / "tests/fmus/sine_source.c")],
        [cc, *STRICT, f"-I{fmi}", "-c", str(ROOT / "benchmarks/c/closed_loop_host.c")],
        [cc, *STRICT, "-DCASADI_SYMBOL_EXPORT=", f"-I{minimal}", "-c", str(ROOT / "benchmarks/minimal_native.c")],
    ]
    if shutil.which("x86_64-w64-mingw32-gcc"):  # the hosts the Wine tests build for Windows
        checks += [["x86_64-w64-mingw32-gcc", *STRICT, "-c", str(ROOT / f"tests/c_host/{h}")]
                   for h in ("host.c", "host3.c")]
    return checks


def main() -> int:
    """Build every FMU strictly, then compile the other C strictly; 1 on the first warning."""
    with tempfile.TemporaryDirectory(prefix="ipmc_lint_") as tmp:
        tmp = Path(tmp)
        try:
            build_strictly(tmp / "dist")
        except (RuntimeError, ValueError) as err:
            print(f"lint_c: an FMU's C has warnings:\n{err}", file=sys.stderr)
            return 1
        failed = 0
        for cmd in standalone_checks(tmp / "dist", tmp):
            r = subprocess.run([*cmd, "-o", os.devnull], capture_output=True, text=True)
            if r.returncode != 0:
                failed += 1
                print(f"lint_c: {' '.join(cmd)}\n{r.stderr}", file=sys.stderr)
        if failed:
            return 1
    print("lint_c: the project's C compiles without a warning (-Wall -Wextra -Werror)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
