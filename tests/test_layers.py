"""core/ and hardware/ never import Qt: checked in the source and at run time."""

import ast
import pkgutil
import subprocess
import sys
from pathlib import Path

import ledloc_gui

PKG = Path(ledloc_gui.__file__).parent
QT = ("PySide6", "PyQt5", "PyQt6", "pyqtgraph", "qtpy", "shiboken6")


def _imports(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


def test_no_qt_import_in_core_or_hardware_sources():
    offenders = []
    for layer in ("core", "hardware"):
        for f in (PKG / layer).rglob("*.py"):
            offenders += [f"{f.relative_to(PKG)}: {m}" for m in _imports(f) if m.split(".")[0] in QT]
    assert offenders == []


def test_importing_every_core_and_hardware_module_loads_no_qt():
    mods = [m.name for layer in ("core", "hardware")
            for m in pkgutil.walk_packages([str(PKG / layer)], f"ledloc_gui.{layer}.")]
    assert len(mods) > 5
    code = ("import importlib, sys\n"
            f"for m in {mods!r}: importlib.import_module(m)\n"
            f"bad = [q for q in {QT!r} if q in sys.modules]\n"
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""


def test_gui_layer_is_the_only_one_that_imports_qt():
    uses_qt = {f.relative_to(PKG).parts[0] for f in PKG.rglob("*.py")
               if any(m.split(".")[0] in QT for m in _imports(f))}
    assert uses_qt <= {"gui", "app.py"}
