# -*- mode: python ; coding: utf-8 -*-
# PyInstaller spec: one folder, dist/ledloc-<version>/, with two executables sharing one
# set of libraries: ledloc-gui (windowed) and ledloc (console).
#
#   pyinstaller --noconfirm --distpath dist --workpath build/pyinstaller installers/ledloc.spec
#
# Run it from an environment where ledloc is installed (not in editable mode), so that its
# metadata, and with it the entry points of the device plugins, can be bundled;
# installers/build.sh does all of that. The rules (version, modules, Qt parts kept) live
# in installers/bundle_config.py, where tests/test_installers.py checks them.

import os
import sys
from pathlib import Path

from PyInstaller.utils.hooks import collect_submodules, copy_metadata, get_package_paths

sys.path.insert(0, SPECPATH)
import bundle_config as cfg  # noqa: E402

VERSION = cfg.version()
NAME = cfg.bundle_name(VERSION)
ROOT = cfg.ROOT
HERE = Path(SPECPATH)

# Every module of ledloc_gui: sub-commands (found with pkgutil), device plugins (found
# through entry points) and pyserial URL handlers (imported by name) are not reached by
# static imports. Both lists, so that a folder without __init__.py is not missed either.
_, package_dir = get_package_paths(cfg.PACKAGE)
hidden = sorted(set(collect_submodules(cfg.PACKAGE)) | set(cfg.package_modules(Path(package_dir))))

_, pyside_dir = get_package_paths("PySide6")
excludes = cfg.excluded_qt_modules(Path(pyside_dir)) + list(cfg.EXCLUDED_PACKAGES)

# The distribution's metadata carries the entry points ledloc.cameras / ledloc.stages:
# without it the registry finds no devices at all.
datas = copy_metadata(cfg.DISTRIBUTION)
if (ROOT / "resources").is_dir() and any((ROOT / "resources").iterdir()):
    datas.append((str(ROOT / "resources"), "resources"))

# Qt plugins are chosen before the dependency analysis, so that the libraries only a
# dropped plugin needs (GTK for the GTK theme, QtNetwork for TUIO input, EGLFS support)
# are not collected either. The filter after the analysis below stays as a backstop.
try:
    from PyInstaller.utils.hooks.qt import QtLibraryInfo

    _collect_plugins = QtLibraryInfo.collect_plugins

    def _collect_kept_plugins(self, plugin_type):
        return [(src, dst) for src, dst in _collect_plugins(self, plugin_type)
                if cfg.keep_collected(os.path.join(dst, os.path.basename(src)))]

    QtLibraryInfo.collect_plugins = _collect_kept_plugins
except (ImportError, AttributeError) as exc:
    print(f"ledloc.spec: warning: Qt plugins are filtered after the analysis only ({exc})")

a = Analysis(
    [str(HERE / script) for _, script, _ in cfg.EXECUTABLES],
    pathex=[],
    binaries=[],
    datas=datas,
    hiddenimports=hidden,
    hookspath=[],
    hooksconfig={},
    runtime_hooks=[],
    excludes=excludes,
    noarchive=False,
    optimize=0,
)

# Lean: drop Qt translations, the platform plugins of embedded devices, unused plugin kinds.
a.binaries = [entry for entry in a.binaries if cfg.keep_collected(entry[0])]
a.datas = [entry for entry in a.datas if cfg.keep_collected(entry[0])]

pyz = PYZ(a.pure)

# a.scripts holds the runtime hooks, then both launchers; each executable runs its own.
launchers = {Path(script).stem for _, script, _ in cfg.EXECUTABLES}

icon = None
if sys.platform == "win32":
    icon = str(ROOT / "resources" / "ledloc.ico")


def version_resource(exe_name):
    """The Windows version resource (the Details tab of the file's properties)."""
    if sys.platform != "win32":
        return None
    from PyInstaller.utils.win32 import versioninfo as vi

    nums = cfg.numeric_version(VERSION)
    strings = [
        vi.StringStruct("CompanyName", "ledloc"),
        vi.StringStruct("FileDescription", "ledloc station software" if exe_name == "ledloc-gui"
                        else "ledloc command line"),
        vi.StringStruct("FileVersion", VERSION),
        vi.StringStruct("InternalName", exe_name),
        vi.StringStruct("OriginalFilename", exe_name + ".exe"),
        vi.StringStruct("ProductName", "ledloc"),
        vi.StringStruct("ProductVersion", VERSION),
    ]
    return vi.VSVersionInfo(
        ffi=vi.FixedFileInfo(filevers=nums, prodvers=nums),
        kids=[vi.StringFileInfo([vi.StringTable("040904B0", strings)]),
              vi.VarFileInfo([vi.VarStruct("Translation", [0x0409, 1200])])],
    )


exes = []
for exe_name, script, console in cfg.EXECUTABLES:
    own = Path(script).stem
    scripts = [s for s in a.scripts if s[0] not in launchers or s[0] == own]
    exes.append(EXE(
        pyz,
        scripts,
        [],
        exclude_binaries=True,
        name=exe_name,
        debug=False,
        bootloader_ignore_signals=False,
        strip=False,
        upx=False,
        console=console,
        disable_windowed_traceback=False,
        icon=icon,
        version=version_resource(exe_name),
    ))

coll = COLLECT(
    *exes,
    a.binaries,
    a.datas,
    strip=False,
    upx=False,
    name=NAME,
)
