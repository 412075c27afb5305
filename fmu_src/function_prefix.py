"""FMI2_FUNCTION_PREFIX over every external name of a native FMU's shipped sources.

front/fmi2_prefix.h renames the fmi2* functions and the front's and back ends' own names.  An FMU's other external
names (the casadi-generated functions such as `ipmcn_substep`, the controller's `ipmcctl_*`) are listed in
`fmi2_names.h`, which this module writes from the FMU's compiled linux64 objects and which every shipped .c file
includes first.  Compiled with -DFMI2_FUNCTION_PREFIX=p_, every external name of the sources starts with p_, so
that two copies of the same FMU link into one program (FMI 2.0, 2.1.2).  Without the prefix the header is empty.
"""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path
from typing import Dict, List, Sequence

from .front_tables import C, Tables, render
from .platforms import binaries, object_files

HERE = Path(__file__).resolve().parent
NAMES_HEADER = "fmi2_names.h"
INCLUDE = f'#include "{NAMES_HEADER}" /* FMI2_FUNCTION_PREFIX for every external name (fmu_src/function_prefix.py) */\n'
IDENTIFIER = re.compile(r"[A-Za-z_]\w*")


def front_renamed() -> set:
    """The names front/fmi2_prefix.h renames itself (every fmi2* function, the front's and back ends' names)."""
    text = (HERE / "front" / "fmi2_prefix.h").read_text(encoding="utf-8")
    return set(re.findall(r"^#define (\w+) FMI2_PREFIX_PASTE\(", text, re.M))


def external_names(objects: Sequence[Path]) -> List[str]:
    """The external symbols the objects define (nm), but those fmi2_prefix.h renames."""
    nm = shutil.which("nm")
    if nm is None:
        raise RuntimeError("nm not found: the native FMUs' FMI2_FUNCTION_PREFIX table needs binutils "
                           "(apt-get install binutils)")
    out = subprocess.run([nm, "-g", "--defined-only", "-P", *map(str, objects)], check=True, capture_output=True,
                         text=True).stdout
    skip = front_renamed()
    names = {line.split()[0] for line in out.splitlines() if len(line.split()) >= 2 and not line.endswith(":")}
    return sorted(n for n in names if n not in skip and not n.startswith("fmi2") and IDENTIFIER.fullmatch(n))


def names_header(names: Sequence[str]) -> str:
    """fmi2_names.h: each name renamed to FMI2_FUNCTION_PREFIX<name> when the prefix is defined."""
    return render(Tables(NAMES_HEADER, "fmu_src/function_prefix.py from the compiled sources",
                         defines=[("FMI2_NAMES_PASTE_(a, b)", C("a##b")),
                                  ("FMI2_NAMES_PASTE(a, b)", C("FMI2_NAMES_PASTE_(a, b)")),
                                  *[(n, C(f"FMI2_NAMES_PASTE(FMI2_FUNCTION_PREFIX, {n})")) for n in names]],
                         condition="FMI2_FUNCTION_PREFIX"))


def prefixed_binaries(src: Path, work: Path, ident: str, levels: Dict[str, str], platforms: str = "host",
                      log=print) -> Dict[str, Path]:
    """`platforms.binaries` of src, whose .c files include fmi2_names.h first, written from the linux64 objects."""
    for c_file in sorted(src.glob("*.c")):
        text = c_file.read_text(encoding="utf-8")
        if not text.startswith(INCLUDE):
            c_file.write_text(INCLUDE + text, encoding="utf-8")
    (src / NAMES_HEADER).write_text(names_header([]), encoding="utf-8")  # empty while compiling: no prefix there
    libs = binaries(src, work, ident, levels, platforms, log)
    (src / NAMES_HEADER).write_text(names_header(external_names(object_files(libs["linux64"], levels))),
                                    encoding="utf-8")
    return libs
