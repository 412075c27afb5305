"""Where the builders find what goes into an FMU: the C a host loads (fmu_src/c/) and the Python an FMU carries
(fmu_src/slaves/)."""
from __future__ import annotations

from pathlib import Path

FMU_SRC = Path(__file__).resolve().parent.parent
FRONT = FMU_SRC / "c" / "front"  # the FMI 2.0 and FMI 3.0 fronts, their headers, the prefix machinery
PYTHON = FMU_SRC / "c" / "python"  # the Python FMUs' back end, slave object and libpython loader
NATIVE = FMU_SRC / "c" / "native"  # every native back end
SLAVES = FMU_SRC / "slaves"  # what travels in a Python FMU's resources/
