"""What goes into the ledloc bundle: its name and version, the modules, the Qt parts kept.

Imported by ledloc.spec at build time and by tests/test_installers.py, so the rules the
build follows are tested without building. Standard library only: it runs in the
build environment and in the test environment alike.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path, PurePosixPath

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "ledloc_gui"          # the import package
DISTRIBUTION = "ledloc"         # the distribution whose metadata carries the entry points

# The two executables of the bundle: (name, launcher script in installers/, console?)
EXECUTABLES = (
    ("ledloc-gui", "launch_gui.py", False),
    ("ledloc", "launch_cli.py", True),
)

# Qt modules the application uses: ledloc_gui imports QtCore, QtGui, QtWidgets; pyqtgraph
# imports QtOpenGL, QtOpenGLWidgets, QtSvg and QtTest when it is imported. Every other
# PySide6 module is excluded (tests/test_installers.py checks that nothing else is used).
QT_MODULES = ("QtCore", "QtGui", "QtWidgets", "QtOpenGL", "QtOpenGLWidgets", "QtSvg", "QtTest")

# Python packages that optional imports could pull in and the application never uses.
EXCLUDED_PACKAGES = (
    "tkinter", "_tkinter", "PyQt5", "PyQt6", "PySide2", "IPython", "matplotlib", "pytest",
    "pytestqt", "hypothesis", "setuptools", "pkg_resources", "pip", "OpenGL", "cupy", "numba",
)

# Qt platform plugins kept: on screen (xcb, wayland on Linux; windows; cocoa), offscreen
# (smoke tests, headless runs) and minimal. The framebuffer, VNC, EGLFS and Vulkan-display
# plugins are for embedded devices, not station PCs.
QT_PLATFORMS_KEPT = ("xcb", "wayland", "wayland-egl", "wayland-generic", "windows", "cocoa", "offscreen",
                     "minimal")

# Plugin folders of no use to a widgets application without a network or a printer, or
# for embedded devices (EGLFS device integrations, evdev/TUIO input: "generic").
QT_PLUGIN_DIRS_DROPPED = ("egldeviceintegrations", "generic", "networkinformation", "tls", "qmltooling",
                          "sqldrivers", "printsupport", "multimedia", "position", "webview", "designer")

# Single plugins dropped: the GTK 3 platform theme pulls the build machine's whole GTK
# stack (GTK, GDK, ATK, cairo, pango: about 20 MB) into the bundle, and a station PC's own
# GTK may differ from it; without it Qt draws with its Fusion style.
QT_PLUGINS_DROPPED = ("qgtk3",)


def project_version() -> str:
    """The version in pyproject.toml, the one source of the bundle's version."""
    data = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    return data["project"]["version"]


def package_version() -> str:
    """ledloc_gui.__version__, read from the source without importing the package."""
    text = (ROOT / PACKAGE / "__init__.py").read_text(encoding="utf-8")
    m = re.search(r'^__version__\s*=\s*["\']([^"\']+)["\']', text, re.M)
    if not m:
        raise RuntimeError(f"{PACKAGE}/__init__.py defines no __version__")
    return m.group(1)


def version() -> str:
    """The version, after checking that pyproject.toml and the package agree."""
    v, pv = project_version(), package_version()
    if v != pv:
        raise RuntimeError(f"pyproject.toml says version {v} but {PACKAGE}.__version__ is {pv}")
    return v


def bundle_name(v: str | None = None) -> str:
    """The bundle's folder under dist/, e.g. ledloc-0.1.0."""
    return f"{DISTRIBUTION}-{v or version()}"


def numeric_version(v: str | None = None) -> tuple[int, int, int, int]:
    """The release numbers of a version as four integers (Windows version resources):
    0.1.0 -> (0, 1, 0, 0); 1.2rc1 -> (1, 2, 0, 0)."""
    v = v or version()
    m = re.match(r"^\d+(?:\.\d+)*", v)
    if not m:
        raise ValueError(f"version {v!r} does not start with a number")
    nums = [int(x) for x in m.group(0).split(".")][:4]
    return tuple(nums + [0] * (4 - len(nums)))  # type: ignore[return-value]


def package_modules(package_dir: Path | None = None) -> list[str]:
    """Every module of the package, by walking its files.

    Walking the tree (rather than importing) also finds modules in folders without an
    __init__.py and modules that nothing imports statically: sub-commands found with
    pkgutil, pyserial URL handlers (``protocol_<scheme>``) found by name at run time."""
    package_dir = Path(package_dir or ROOT / PACKAGE)
    names = set()
    for path in package_dir.rglob("*.py"):
        rel = path.relative_to(package_dir.parent).with_suffix("")
        parts = rel.parts
        if any(not p.isidentifier() for p in parts) or "__pycache__" in parts:
            continue
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names.add(".".join(parts))
        # every folder on the way is a package (regular or namespace)
        for i in range(1, len(parts)):
            names.add(".".join(parts[:i]))
    return sorted(names)


def excluded_qt_modules(pyside_dir: Path) -> list[str]:
    """``PySide6.X`` for every Qt module in the installed PySide6 that the app does not use."""
    found = set()
    for path in pyside_dir.iterdir():
        m = re.match(r"^(Qt\w+)\.(?:.*\.)?(?:so|pyd)$", path.name)
        if m:
            found.add(m.group(1))
    return sorted(f"PySide6.{name}" for name in found - set(QT_MODULES))


def keep_collected(dest: str) -> bool:
    """Whether a collected file (its path inside the bundle) is kept.

    Drops Qt translations (the application loads none), the platform plugins of
    embedded devices and the plugin folders of Qt modules the app does not use."""
    p = PurePosixPath(dest.replace("\\", "/"))
    parts = p.parts
    if "PySide6" not in parts:
        return True
    if "translations" in parts:
        return False
    if "plugins" in parts:
        i = parts.index("plugins")
        if len(parts) > i + 1:
            folder = parts[i + 1]
            if folder in QT_PLUGIN_DIRS_DROPPED:
                return False
            if len(parts) > i + 2 and _plugin_stem(parts[i + 2]) in QT_PLUGINS_DROPPED:
                return False
            if folder == "platforms" and len(parts) > i + 2:
                stem = _plugin_stem(parts[i + 2]).removeprefix("q")
                return stem in QT_PLATFORMS_KEPT or stem.removesuffix("d") in QT_PLATFORMS_KEPT
    return True


def _plugin_stem(filename: str) -> str:
    """libqxcb.so -> qxcb, qwindows.dll -> qwindows."""
    return filename.split(".")[0].removeprefix("lib")


if __name__ == "__main__":  # used by build.sh and make_tarball.sh
    arg = sys.argv[1] if len(sys.argv) > 1 else "version"
    print({"version": version, "bundle-name": bundle_name,
           "numeric-version": lambda: ".".join(map(str, numeric_version()))}[arg]())
