"""Names of its own for the Python a Python FMU carries, so that FMUs and their host share one interpreter safely.

Every Python FMU of a process runs in the one embedded (or host) interpreter, whose `sys.modules` is keyed by
module name.  Were the resources' packages called `ipmc_fmu` and `pythonfmu`, the first FMU loaded would serve
its modules to every later one (another parameter set, another version of the code), to the host (which may
have imported the installed `ipmc_fmu` or `pythonfmu` itself), and would leave them behind when freed.  So the
build renames them `ipmc_fmu_<tag>` and `pythonfmu_<tag>`, and the slave module `<stem>_<tag>`, with the tag a
hash of everything the resources hold: two FMUs share modules only when they carry the same bytes.  The Python
back end's loader (fmu_src/c/python/python_slave.c) removes a freed FMU's modules and sys.path entry.
"""
from __future__ import annotations

import hashlib
import re
from typing import Dict

RENAMED = ("ipmc_fmu", "pythonfmu")  # the top-level packages an FMU's resources/ carry
# an import statement whose first dotted name is one of them (`from X...`, `import X...`, indented or not)
_IMPORT = re.compile(r"(?m)^(?P<lead>[ \t]*(?:from|import)[ \t]+)(?P<top>" + "|".join(RENAMED) + r")\b(?!_)")
_LEFT = re.compile(r"(?m)^[ \t]*(?:from|import)[ \t]+[^\n#]*\b(?:" + "|".join(RENAMED) + r")\b(?!_)")


def content_tag(members: Dict[str, bytes]) -> str:
    """A hash of every file under resources/: the same for two builds that carry the same bytes."""
    h = hashlib.sha256()
    for name in sorted(m for m in members if m.startswith("resources/")):
        h.update(name.encode() + b"\0" + members[name] + b"\0")
    return h.hexdigest()[:12]


def _renamed_path(name: str, tag: str, slave: str) -> str:
    """An archive member's name after the renaming."""
    for top in RENAMED:
        if name.startswith(f"resources/{top}/"):
            return f"resources/{top}_{tag}/" + name[len(f"resources/{top}/"):]
    if name == f"resources/{slave}.py":
        return f"resources/{_slave_name(slave, tag)}.py"
    return name


def _slave_name(slave: str, tag: str) -> str:
    """The slave module's name: its script's stem and the content tag."""
    return f"{slave.rsplit('_', 1)[0]}_{tag}"


def _renamed_source(text: str, tag: str, where: str) -> str:
    """Python source with its imports of the renamed packages pointed at their tagged names."""
    out = _IMPORT.sub(lambda m: f"{m['lead']}{m['top']}_{tag}", text)
    left = _LEFT.search(out)
    if left:  # `import os, pythonfmu` and the like: the build must not ship an import that escapes the renaming
        raise ValueError(f"{where}: the import '{left.group(0).strip()}' names {'/'.join(RENAMED)} in a form the "
                         "FMU build cannot rename; import each package on a line of its own")
    return out


def isolate(members: Dict[str, bytes]) -> Dict[str, bytes]:
    """The raw FMU's members with the resources' packages and slave module renamed to tagged names."""
    slave = members["resources/slavemodule.txt"].decode("utf-8").strip()
    tag = content_tag(members)
    out: Dict[str, bytes] = {}
    for name, data in members.items():
        if name.startswith("resources/") and name.endswith(".py"):
            data = _renamed_source(data.decode("utf-8"), tag, name).encode("utf-8")
        out[_renamed_path(name, tag, slave)] = data
    out["resources/slavemodule.txt"] = (_slave_name(slave, tag) + "\n").encode("utf-8")
    return out
