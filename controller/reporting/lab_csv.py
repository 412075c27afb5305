"""Reading the CSV files people and labs write: the separator (`,` `;` tab or blanks) and the decimal comma of a
German or French spreadsheet are detected and stated; every error is one line naming the file once, the row and
what is wrong."""
from __future__ import annotations

import io
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List

import numpy as np

SEPARATORS = (",", ";", "\t")


@dataclass
class Table:
    """The numeric columns of a CSV file by header name, and how the file was read."""

    columns: Dict[str, np.ndarray]
    separator: str
    decimal: str
    notes: List[str] = field(default_factory=list)
    text: Dict[str, tuple] = field(default_factory=dict)  # column -> (data row, cell) of its first cell of text

    def dialect(self) -> str:
        """How the file was read, in words (for the command's output)."""
        return dialect(self.separator, self.decimal)


def dialect(separator: str, decimal: str) -> str:
    """A separator and a decimal mark in words."""
    sep = {",": "','", ";": "';'", "\t": "tab", " ": "blanks"}[separator]
    return f"separator {sep}, decimal {'comma' if decimal == ',' else 'point'}"


def _split(line: str, sep: str) -> List[str]:
    cells = line.split() if sep == " " else line.split(sep)
    return [c.strip().strip('"').strip() for c in cells]


def _sniff(path: Path, header: str, sample: List[str]) -> tuple:
    """(separator, decimal): the separator that splits the header and the first data lines into the same number
    of cells (the most, of two or more), and a decimal comma where it is not the separator and numbers hold one."""
    best = None
    for sep in (*SEPARATORS, " "):
        n = len(_split(header, sep))
        if n >= 2 and all(len(_split(line, sep)) == n for line in sample) and (best is None or n > best[1]):
            best = (sep, n)
    if best is None:
        counts = {len(_split(line, ",")) for line in sample}
        if "," in header and min(counts) > len(_split(header, ",")):
            raise ValueError(f"{path}: the data rows hold more ','-separated cells than the header names columns "
                             f"(decimal commas with ',' as separator?); save the file with ';' as separator or "
                             f"with decimal points")
        return ",", "."
    sep = best[0]
    cells = [c for line in sample for c in _split(line, sep)]
    comma = sep != "," and any(re.match(r"^[+-]?\d*,\d+([eE][+-]?\d+)?$", c) for c in cells)
    return sep, "," if comma else "."


def read_table(path: Path) -> Table:
    """The numeric columns of a CSV with a header row; ValueError (one line, the file named once) otherwise."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path} is a folder, not a CSV file")
    with open(path, encoding="utf-8-sig", errors="replace") as fh:  # -sig: Excel's "CSV UTF-8" starts with a BOM
        text = fh.read()
    lines = text.splitlines()
    first = next((k for k, line in enumerate(lines) if line.strip()), None)
    if first is None:
        raise ValueError(f"{path} is empty: a header row (e.g. time,V,i) and data rows are needed")
    header, body = lines[first], [ln for ln in lines[first + 1:] if ln.strip()]
    if not body:
        raise ValueError(f"{path} has a header but no data rows")
    sep, decimal = _sniff(path, header, body[:20])
    names = _split(header, sep)
    if not any(names):
        raise ValueError(f"{path} is empty: a header row (e.g. time,V,i) and data rows are needed")
    data = None
    if sep == "," and decimal == ".":
        try:  # the plain layout: numpy's fast parser (2 million rows in seconds)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                data = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", ndmin=2, dtype=float)
        except ValueError:
            data = None
    table_text: Dict[str, tuple] = {}
    if data is None:
        rows = []
        for k, line in enumerate(body, start=1):
            cells = _split(line, sep)
            if len(cells) != len(names):
                raise ValueError(f"{path}, data row {k}: {len(cells)} cells, but the header names {len(names)} "
                                 f"columns ({', '.join(names)}; {dialect(sep, decimal)})")
            row = []
            for name, cell in zip(names, cells, strict=True):
                value = cell.replace(",", ".") if decimal == "," else cell
                try:
                    row.append(float(value) if value else float("nan"))
                except ValueError:  # text: NaN, as a reader of the numbers sees it (it says where, if it needs it)
                    row.append(float("nan"))
                    table_text.setdefault(name, (k, cell))
            rows.append(row)
        data = np.array(rows, dtype=float).reshape(len(rows), len(names))
    if data.shape[1] != len(names):
        raise ValueError(f"{path}: {len(names)} column names but {data.shape[1]} columns of data")
    table = Table({n: data[:, k] for k, n in enumerate(names)}, sep, decimal, text=table_text)
    if (sep, decimal) != (",", "."):
        table.notes.append(f"{path.name}: read with {table.dialect()}")
    return table

