"""The shape of the code: every function of the project, Python or C, at most 60 lines (generated code is never
committed, so every file checked here is written by hand)."""
from __future__ import annotations

import ast
import re
import subprocess
from pathlib import Path
from typing import Iterator, Tuple

ROOT = Path(__file__).resolve().parent.parent
MAX_LINES = 60


def _tracked(*suffixes: str) -> list:
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    return [ROOT / f for f in files if f.endswith(suffixes) and (ROOT / f).is_file()]


def python_functions(text: str) -> Iterator[Tuple[str, int, int]]:
    """(name, first line, number of lines) of every function and method of a Python source."""
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            first = min([node.lineno] + [d.lineno for d in node.decorator_list])
            yield node.name, first, node.end_lineno - first + 1


def _blank_comments_and_strings(text: str) -> str:
    """The C text with comments, string and character literals and preprocessor lines blanked (newlines kept)."""
    def blank(m: re.Match) -> str:
        return re.sub(r"[^\n]", " ", m.group(0))

    text = re.sub(r'/\*.*?\*/|//[^\n]*|"(?:\\.|[^"\\\n])*"|\'(?:\\.|[^\'\\\n])*\'', blank, text, flags=re.S)
    return re.sub(r"^[ \t]*#(?:[^\n]*\\\n)*[^\n]*", blank, text, flags=re.M)


def c_functions(text: str) -> Iterator[Tuple[str, int, int]]:
    """(name, first line, number of lines) of every C function definition: a body opened at file level after ')'."""
    code = _blank_comments_and_strings(text)
    depth, start = 0, None
    for m in re.finditer(r"[{}]", code):
        if m.group(0) == "{":
            if depth == 0 and code[:m.start()].rstrip().endswith(")"):
                head = code[:m.start()]
                name = re.findall(r"(\w+)\s*\(", head[head.rfind(";") + 1:] if ";" in head else head)
                sig = head.rfind("\n", 0, head.rstrip().rfind(name[0]) if name else len(head))
                start = (name[0] if name else "?", code.count("\n", 0, sig + 1) + 1)
            depth += 1
        else:
            depth -= 1
            if depth == 0 and start is not None:
                yield start[0], start[1], code.count("\n", 0, m.start()) + 1 - start[1] + 1
                start = None


def test_every_python_function_is_at_most_60_lines():
    files = _tracked(".py")
    long = [f"{p.relative_to(ROOT)}:{line} {name} ({n} lines)" for p in files
            for name, line, n in python_functions(p.read_text(encoding="utf-8")) if n > MAX_LINES]
    assert len(files) > 100
    assert not long, "\n".join(long)


def test_every_c_function_is_at_most_60_lines():
    files = _tracked(".c", ".h")
    found = {p: list(c_functions(p.read_text(encoding="utf-8"))) for p in files}
    long = [f"{p.relative_to(ROOT)}:{line} {name} ({n} lines)" for p, fns in found.items() for name, line, n in fns
            if n > MAX_LINES]
    assert len(files) > 20 and sum(map(len, found.values())) > 300  # the scanner sees the project's functions
    assert not long, "\n".join(long)


def test_the_checks_measure_functions_as_written():
    body = "\n".join(f"    x += {k};" for k in range(70))
    c = f"/* {{ not code */\nstatic const char* s = \"}}\";\nint f(int x)\n{{\n{body}\n    return x;\n}}\n" \
        "static int g(void) { return 1; }\n"
    assert list(c_functions(c)) == [("f", 3, 74), ("g", 77, 1)]
    py = "def f():\n" + "\n".join(f"    x = {k}" for k in range(70)) + "\n\n\n@staticmethod\ndef g():\n    pass\n"
    assert list(python_functions(py)) == [("f", 1, 71), ("g", 74, 3)]  # the decorator counts
