"""The import rule of docs/architecture.md, checked on every module (lazy imports included)."""
from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROJECT = ("models", "controller", "fmu_src", "build_fmu")
NAMESPACE = "ipmc_fmu"  # the one top-level import name of the installed project (pyproject.toml)

# package -> project packages it may import (prefix match on the absolute module name)
ALLOWED = {
    "models": ("models",),
    "fmu_src.slaves": ("models", "fmu_src.slaves"),  # they travel inside the FMUs: never the build
    "fmu_src.build": ("models", "fmu_src.build", "fmu_src.slaves"),
    "fmu_src": ("fmu_src",),
    "build_fmu": ("fmu_src", "controller.experiments.closed_loop"),  # composition: the controller's C sources
    "controller.reporting": ("controller.reporting",),
    "controller.compiled": ("controller.compiled",),
    "controller.cosim": ("controller.cosim", "controller.compiled"),
    "controller.control": ("models", "controller.control", "controller.reporting", "controller.compiled"),
    "controller.identification": ("models", "controller.identification", "controller.reporting"),
    "controller.experiments": ("models", "controller.control", "controller.cosim", "controller.experiments",
                               "controller.reporting"),
    "controller.cli": ("models", "controller", "fmu_src.build"),
    "controller": ("controller",),
}


def _package(path: Path) -> str:
    rel = path.relative_to(ROOT)
    if rel.parts[0] == "fmu_src" and len(rel.parts) > 2:
        return f"fmu_src.{rel.parts[1]}"
    if rel.name == "build_fmu.py":
        return "build_fmu"
    if rel.parts[0] == "controller" and len(rel.parts) > 2:
        return f"controller.{rel.parts[1]}"
    return rel.parts[0]


def _absolute_imports(path: Path, text: str = None):
    """Every module a file imports (from-imports as module.name), relative imports resolved."""
    module = ".".join((NAMESPACE,) + path.relative_to(ROOT).with_suffix("").parts)
    for node in ast.walk(ast.parse(path.read_text() if text is None else text)):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the importing module's package
                base = module.split(".")[: -node.level] if not path.name == "__init__.py" else \
                    module.split(".")[: len(module.split(".")) - node.level]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            yield from (f"{source}.{a.name}" for a in node.names)  # the package's own __init__ counts as its name


def _imports(path: Path, text: str = None):
    """The project modules a file imports, without the namespace (models..., controller..., fmu_src...)."""
    for mod in _absolute_imports(path, text):
        if mod and mod.startswith(NAMESPACE + "."):
            yield mod[len(NAMESPACE) + 1:]


def test_every_module_follows_the_import_rule():
    files = [p for d in ("models", "controller", "fmu_src") for p in (ROOT / d).rglob("*.py")] + [ROOT / "build_fmu.py"]
    broken = []
    for path in files:
        pkg = _package(path)
        for mod in _imports(path):
            if mod and mod.split(".")[0] in PROJECT and not mod.startswith(ALLOWED[pkg]):
                broken.append(f"{path.relative_to(ROOT)} ({pkg}) imports {mod}")
    assert not broken, "\n".join(broken)
    assert len(files) > 40


def test_the_project_is_imported_through_its_one_namespace_only():
    """No module, test, benchmark or example imports models, controller, fmu_src or build_fmu by the bare name."""
    files = [p for d in ("models", "controller", "fmu_src", "tests", "benchmarks", "examples")
             for p in (ROOT / d).rglob("*.py")] + [ROOT / "build_fmu.py"]
    bare = [f"{p.relative_to(ROOT)} imports {m}" for p in files for m in _absolute_imports(p)
            if m and m.split(".")[0] in PROJECT + ("guarded_slave",)]
    assert not bare, "\n".join(bare)
    assert len(files) > 80


def test_the_rule_catches_a_violation():
    bad = ROOT / "controller" / "cosim" / "_a_violation.py"  # checked as if it were there: nothing is written
    pkg = _package(bad)
    assert pkg == "controller.cosim"
    text = "from ipmc_fmu.controller.control.mpc import MPC\n"
    assert not all(m.startswith(ALLOWED[pkg]) for m in _imports(bad, text))


def test_every_c_table_of_the_fmus_comes_from_one_generator():
    """Only fmu_src/build/front_tables.py writes C defines and tables: the builders describe theirs as Python values."""
    writers = []
    for path in sorted((ROOT / "fmu_src").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                text = node.value
                if "static const " in text or text.lstrip().startswith("#define "):
                    writers.append(f"{path.relative_to(ROOT)}:{node.lineno}: {text.strip()[:60]!r}")
    assert writers and all(w.startswith("fmu_src/build/front_tables.py:") for w in writers), "\n".join(writers)


WINGS = {"slaves": ".py", "c": (".c", ".h"), "build": ".py"}


def test_fmu_src_is_three_wings_and_nothing_else():
    """fmu_src/: slaves/ (the Python an FMU carries), c/ (the C a host loads: front/, python/, native/) and build/."""
    loose = [p.name for p in (ROOT / "fmu_src").iterdir() if p.name not in (*WINGS, "__init__.py", "__pycache__")]
    assert not loose, loose
    assert sorted(p.name for p in (ROOT / "fmu_src" / "c").iterdir()) == ["front", "native", "python"]
    for wing, suffixes in WINGS.items():
        files = [p for p in (ROOT / "fmu_src" / wing).rglob("*") if p.is_file() and "__pycache__" not in p.parts]
        assert files and all(p.name.endswith(suffixes) for p in files), (wing, files)
    assert (ROOT / "fmu_src" / "c" / "front" / "fmi2_front.c").is_file()
    assert (ROOT / "fmu_src" / "c" / "front" / "fmi3_front.c").is_file()
    assert {p.name for p in (ROOT / "fmu_src" / "c" / "python").glob("*.c")} == {
        "python_backend.c", "python_slave.c", "python_loader.c"}


def test_nothing_the_fmus_carry_or_load_uses_the_build():
    """slaves/ imports models and slaves only; no C file of c/ includes a file of build/ or names a builder."""
    for path in (ROOT / "fmu_src" / "slaves").rglob("*.py"):
        assert all(not m.startswith("fmu_src.build") for m in _imports(path)), path
    builders = {p.stem for p in (ROOT / "fmu_src" / "build").glob("*.py")}
    for path in (ROOT / "fmu_src" / "c").rglob("*"):
        if path.suffix in (".c", ".h"):
            includes = re.findall(r'#include\s+"([^"]+)"', path.read_text())
            assert not [i for i in includes if "/" in i or Path(i).stem in builders], (path, includes)


def test_the_rule_catches_a_slave_that_imports_the_build():
    bad = ROOT / "fmu_src" / "slaves" / "_a_violation.py"
    pkg = _package(bad)
    assert pkg == "fmu_src.slaves"
    text = "from ipmc_fmu.fmu_src.build.dist import build_all\n"
    assert not all(m.startswith(ALLOWED[pkg]) for m in _imports(bad, text))
