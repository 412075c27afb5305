"""A lab's record in SI units: columns found by name or by a map (`--columns time=t,V=u_cmd`), units read from the
header (`time_ms`, `t [ms]`, `i (mA)`) or given (`--units i=mA`), and checks that catch a unit read wrongly and say
which one to state."""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

from ipmc_fmu.controller.reporting.lab_csv import read_table

# the record's quantities, their SI unit and the units a lab may write them in (factor to SI)
UNITS: Dict[str, Dict[str, float]] = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
    "V": {"V": 1.0, "mV": 1e-3},
    "i": {"A": 1.0, "mA": 1e-3, "uA": 1e-6},
    "y_tip": {"m": 1.0, "mm": 1e-3, "um": 1e-6},
}
QUANTITIES = tuple(UNITS)
ALIASES = {"t": "time", "time": "time", "v": "V", "u": "V", "i": "i", "current": "i", "y": "y_tip",
           "y_tip": "y_tip", "voltage": "V", "deflection": "y_tip"}
BRACKETED = re.compile(r"^(?P<name>.*?)\s*[\[(]\s*(?P<unit>[^\])]*?)\s*[\])]\s*$")
SUFFIXED = re.compile(r"^(?P<name>.+?)_(?P<unit>s|ms|us|V|mV|A|mA|uA|m|mm|um)$")
SPELLED = {"µs": "us", "μs": "us", "µA": "uA", "μA": "uA", "µm": "um", "μm": "um", "sec": "s"}
# what any strip of this kind shows: V/i between these (its R_p and r_0 are tens to thousands of Ohm)
RESISTANCE = (1.0, 2e4)
LONGEST_RECORD = 4 * 3600.0  # s: a record longer than this, sampled coarser than 0.1 s, has its time in ms


@dataclass
class LabRecord:
    """A record's quantities in SI units, and what was read how (for the command's output)."""

    columns: Dict[str, np.ndarray]
    notes: List[str] = field(default_factory=list)
    text: Dict[str, tuple] = field(default_factory=dict)
    stated: set = field(default_factory=set)  # quantities whose unit the header or --units gave


def parse_assignments(items: Optional[str], what: str, allowed: Dict[str, object]) -> Dict[str, str]:
    """`a=b,c=d` (as --columns and --units take it) as a dict; ValueError naming the item and what is allowed."""
    out: Dict[str, str] = {}
    for item in (items or "").split(","):
        if not item.strip():
            continue
        key, eq, value = (s.strip() for s in item.partition("="))
        if not eq or not value:
            raise ValueError(f"{what} {item!r}: write QUANTITY=VALUE, e.g. time=ms")
        if key not in allowed:
            raise ValueError(f"{what} {item!r}: {key!r} is not one of {', '.join(allowed)}")
        out[key] = value
    return out


def _header_unit(name: str) -> Tuple[str, Optional[str]]:
    """(base name, unit or None) of a header cell: `t [ms]`, `i (mA)`, `time_ms`."""
    m = BRACKETED.match(name)
    if m:
        return m.group("name").strip(), SPELLED.get(m.group("unit"), m.group("unit"))
    m = SUFFIXED.match(name)
    if m and m.group("name").lower() in ALIASES:
        return m.group("name"), m.group("unit")
    return name, None


def read_lab_record(path: Path, columns: Optional[Dict[str, str]] = None,
                    units: Optional[Dict[str, str]] = None) -> LabRecord:
    """The record's time, V, i (and y_tip) in SI units; ValueError, one line naming the file, otherwise."""
    path = Path(path)
    table = read_table(path)
    columns, units = dict(columns or {}), dict(units or {})
    notes = list(table.notes)
    found: Dict[str, Tuple[str, Optional[str]]] = {}  # quantity -> (header name, unit in the header)
    for header in table.columns:
        base, unit = _header_unit(header)
        mapped = [q for q, col in columns.items() if col in (header, base)]
        quantity = mapped[0] if mapped else ALIASES.get(base.lower()) if base.lower() in ALIASES else None
        if quantity is None or (quantity in columns and not mapped):
            continue
        if quantity in found:
            raise ValueError(f"{path}: columns {found[quantity][0]!r} and {header!r} are both {quantity}; name the "
                             f"one to use with --columns {quantity}=NAME")
        found[quantity] = (header, unit)
    for quantity, col in columns.items():
        if quantity not in found:
            raise ValueError(f"{path}: --columns {quantity}={col}: the file has no column {col!r} (its columns: "
                             f"{', '.join(table.columns)})")
    missing = [q for q in ("time", "V", "i") if q not in found]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)} (found: {', '.join(table.columns)}); "
                         f"required: time, V, i, optional y_tip, in SI units or with the unit in the header "
                         f"(e.g. time_ms, i [mA]); other names: --columns time=t,V=u_cmd,i=I_shunt,y_tip=laser")
    out: Dict[str, np.ndarray] = {}
    for quantity, (header, unit) in found.items():
        given = units.get(quantity)
        if given is not None and unit is not None and given != unit:
            raise ValueError(f"{path}: --units {quantity}={given}, but its column {header!r} says {unit}")
        unit = given or unit
        if unit is not None and unit not in UNITS[quantity]:
            raise ValueError(f"{path}: column {header!r}: unit {unit!r} of {quantity} is not one of "
                             f"{', '.join(UNITS[quantity])}")
        out[quantity] = table.columns[header] * UNITS[quantity][unit or next(iter(UNITS[quantity]))]
        scaled = unit is not None and UNITS[quantity][unit] != 1.0
        if scaled or header != quantity:
            said = f", in {unit} (from {'--units' if given else 'the header'})" if scaled else ""
            notes.append(f"{path.name}: {quantity} is column {header!r}{said}")
    for quantity in units:
        if quantity not in found:
            raise ValueError(f"{path}: --units {quantity}=...: the record has no {quantity} column")
    text = {q: table.text[h] for q, (h, _) in found.items() if h in table.text}
    stated = {q for q, (_, unit) in found.items() if unit is not None} | set(units)
    return LabRecord(out, notes, text, stated)


def check_units(path: Path, t: np.ndarray, V: np.ndarray, i: np.ndarray, y: Optional[np.ndarray],
                stated: frozenset = frozenset()) -> None:
    """ValueError when a quantity whose unit was not stated was evidently read wrongly, naming the unit to state
    (a unit the header or --units states is taken as it is)."""
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    if "time" not in stated and dt >= 0.1 and t[-1] - t[0] > LONGEST_RECORD:
        raise ValueError(f"{path}: a sample step of {dt:g} s over {len(t)} rows ({(t[-1] - t[0]) / 3600:.1f} h): if "
                         f"time is in ms, say so (--units time=ms, or a column named time_ms)")
    big = np.abs(V) > 0.1 * np.max(np.abs(V))
    ok = big & (np.abs(i) > 0)
    if not {"V", "i"} <= stated and np.count_nonzero(ok) >= 10:
        R = float(np.median(np.abs(V[ok]) / np.abs(i[ok])))
        if R < RESISTANCE[0]:
            raise ValueError(f"{path}: V / i is {R:.3g} Ohm, below any strip's ({RESISTANCE[0]:g} to "
                             f"{RESISTANCE[1]:g} Ohm): if i is in mA, say so (--units i=mA, or a column named "
                             f"i [mA]); if they are V and A, state it (--units V=V,i=A)")
        if R > RESISTANCE[1]:
            raise ValueError(f"{path}: V / i is {R:.3g} Ohm, above any strip's ({RESISTANCE[0]:g} to "
                             f"{RESISTANCE[1]:g} Ohm): if V is in mV or i in uA, say so (--units V=mV or "
                             f"--units i=uA); if they are V and A, state it (--units V=V,i=A)")
    if "y_tip" not in stated and y is not None and np.max(np.abs(y)) > 1.0:  # a strip is centimetres long
        raise ValueError(f"{path}: y_tip reaches {np.max(np.abs(y)):.3g} m, more than a strip bends: if it is in "
                         f"um or mm, say so (--units y_tip=um, or a column named y_tip [um])")
