"""Write examples/quickstart.ipynb from examples/quickstart.py, the one source of both: `python examples/notebook.py`.

The script's cells are separated by `# %%` lines (`# %% [markdown]` for text, each line of it a comment), as
Jupytext's percent format has them; tests/test_examples.py checks that the notebook is the script's.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import List

HERE = Path(__file__).resolve().parent


def cells(script: str) -> List[dict]:
    """The notebook cells of a percent-format script, in order."""
    out, kind, lines = [], None, []

    def close() -> None:
        text = "\n".join(lines).strip("\n")
        if kind is not None and text:
            source = "\n".join(ln[2:] if ln.startswith("# ") else ln.lstrip("#") for ln in text.split("\n")) \
                if kind == "markdown" else text
            cell = {"cell_type": kind, "id": f"cell-{len(out)}", "metadata": {}, "source": source.splitlines(True)}
            if kind == "code":
                cell.update(execution_count=None, outputs=[])
            out.append(cell)

    for line in script.splitlines():
        if line.startswith("# %%"):
            close()
            kind, lines = ("markdown" if "[markdown]" in line else "code"), []
        else:
            lines.append(line)
    close()
    return out


def notebook(script: str) -> dict:
    """The whole notebook of the script."""
    return {"cells": cells(script), "nbformat": 4, "nbformat_minor": 5,
            "metadata": {"kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"}}}


def main() -> int:
    """Write quickstart.ipynb beside this file."""
    text = json.dumps(notebook((HERE / "quickstart.py").read_text(encoding="utf-8")), indent=1, ensure_ascii=False)
    (HERE / "quickstart.ipynb").write_text(text + "\n", encoding="utf-8")
    print(f"wrote {HERE / 'quickstart.ipynb'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
