"""FMI2_FUNCTION_PREFIX (FMI3_FUNCTION_PREFIX for IPMC3) over every external name of a native FMU's shipped sources.

front/fmi2_prefix.h renames the fmi2* functions and the front's and back ends' own names (fmi3Functions.h the
fmi3* ones).  An FMU's other external names (the casadi-generated functions such as `ipmcn_substep`, the
controller's `ipmcctl_*`, IPMC3's inner `ipmc2_*`) are listed in `fmi2_names.h` (`fmi3_names.h`), which this
module writes from the FMU's compiled linux64 objects and which every shipped .c file includes first.  Compiled
with -DFMI2_FUNCTION_PREFIX=p_ (-DFMI3_FUNCTION_PREFIX=p_), every external name of the sources starts with p_, so
that two copies of the same FMU link into one program (FMI 2.0, 2.1.2; FMI 3.0, 2.2.1).  Without the prefix the
header is empty.
"""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path
from typing import Dict, List, Sequence

from .front_tables import C, Tables, render
from .platforms import binaries, object_files
from .sources import FRONT

HEADERS = {"2": "fmi2_names.h", "3": "fmi3_names.h"}  # FMI version -> the header of the renames
IDENTIFIER = re.compile(r"[A-Za-z_]\w*")


def front_renamed() -> set:
    """The names front/fmi2_prefix.h renames itself (every fmi2* function, the front's and back ends' names)."""
    text = (FRONT / "fmi2_prefix.h").read_text(encoding="utf-8")
    return set(re.findall(r"^#define (\w+) FMI2_PREFIX_PASTE\(", text, re.M))


def _macro(fmi: str) -> str:
    return f"FMI{fmi}_FUNCTION_PREFIX"


def external_names(objects: Sequence[Path], fmi: str = "2") -> List[str]:
    """The external symbols the objects define (nm), but those the FMI headers and fmi2_prefix.h rename."""
    nm = shutil.which("nm")
    if nm is None:
        raise RuntimeError(f"nm not found: the native FMUs' {_macro(fmi)} table needs binutils "
                           "(apt-get install binutils)")
    out = subprocess.run([nm, "-g", "--defined-only", "-P", *map(str, objects)], check=True, capture_output=True,
                         text=True).stdout
    skip = front_renamed() if fmi == "2" else set()
    names = {line.split()[0] for line in out.splitlines() if len(line.split()) >= 2 and not line.endswith(":")}
    standard = re.compile(f"fmi{fmi}[A-Z]")  # the standard's functions: its header renames them
    return sorted(n for n in names if n not in skip and not standard.match(n) and IDENTIFIER.fullmatch(n))


def names_header(names: Sequence[str], fmi: str = "2") -> str:
    """fmi<fmi>_names.h: each name renamed to FMI<fmi>_FUNCTION_PREFIX<name> when the prefix is defined."""
    macro, paste = _macro(fmi), f"FMI{fmi}_NAMES_PASTE"
    return render(Tables(HEADERS[fmi], "fmu_src/build/function_prefix.py from the compiled sources",
                         defines=[(f"{paste}_(a, b)", C("a##b")), (f"{paste}(a, b)", C(f"{paste}_(a, b)")),
                                  *[(n, C(f"{paste}({macro}, {n})")) for n in names]],
                         condition=macro))


def prefixed_binaries(src: Path, work: Path, ident: str, levels: Dict[str, str], platforms: str = "host",
                      log=print, fmi: str = "2") -> Dict[str, Path]:
    """`platforms.binaries` of src, whose .c files include the renames first, written from the linux64 objects."""
    header = HEADERS[fmi]
    include = f'#include "{header}" /* {_macro(fmi)} for every external name (fmu_src/build/function_prefix.py) */\n'
    for c_file in sorted(src.glob("*.c")):
        text = c_file.read_text(encoding="utf-8")
        if not text.startswith(include):
            c_file.write_text(include + text, encoding="utf-8")
    (src / header).write_text(names_header([], fmi), encoding="utf-8")  # empty while compiling: no prefix there
    libs = binaries(src, work, ident, levels, platforms, log)
    (src / header).write_text(names_header(external_names(object_files(libs["linux64"], levels), fmi), fmi),
                              encoding="utf-8")
    return libs
