"""The installers: bundle rules, spec, icons, desktop entry, Linux tarball, Inno Setup script.

Everything here runs without building, except the last test, which builds the bundle and
runs its smoke test when asked to (LEDLOC_BUILD_BUNDLE=1, about four minutes) or smoke-tests
a bundle already built (LEDLOC_BUNDLE=dist/ledloc-<version>).
"""

from __future__ import annotations

import ast
import configparser
import importlib.util
import os
import re
import shutil
import struct
import subprocess
import sys
import tarfile
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import ledloc_gui

ROOT = Path(__file__).resolve().parent.parent
INSTALLERS = ROOT / "installers"
RESOURCES = ROOT / "resources"


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


cfg = _load("bundle_config", INSTALLERS / "bundle_config.py")
smoke = _load("ledloc_smoke_test", INSTALLERS / "smoke_test.py")


# --- version and name -------------------------------------------------------------------

def test_the_bundle_is_named_after_the_one_version():
    assert cfg.project_version() == ledloc_gui.__version__ == cfg.version()
    assert cfg.bundle_name() == f"ledloc-{ledloc_gui.__version__}"


def test_version_mismatch_stops_the_build(tmp_path, monkeypatch):
    (tmp_path / "ledloc_gui").mkdir()
    (tmp_path / "ledloc_gui" / "__init__.py").write_text('__version__ = "0.2.0"\n')
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "ledloc"\nversion = "0.1.0"\n')
    monkeypatch.setattr(cfg, "ROOT", tmp_path)
    with pytest.raises(RuntimeError, match="0.1.0.*0.2.0"):
        cfg.version()


@pytest.mark.parametrize("version, numbers", [
    ("0.1.0", (0, 1, 0, 0)), ("1.2", (1, 2, 0, 0)), ("2.0.1rc1", (2, 0, 1, 0)), ("1.2.3.4.5", (1, 2, 3, 4)),
])
def test_numeric_version_for_windows_resources(version, numbers):
    assert cfg.numeric_version(version) == numbers


def test_numeric_version_needs_a_number():
    with pytest.raises(ValueError):
        cfg.numeric_version("dev")


# --- modules --------------------------------------------------------------------------

def test_every_module_is_listed_also_without_init_and_never_imported(tmp_path):
    pkg = tmp_path / "ledloc_gui"
    for rel in ("__init__.py", "cli.py", "commands/__init__.py", "commands/simulate.py", "commands/_io.py",
                "hardware/grbl/driver.py", "hardware/sim/__init__.py", "hardware/sim/protocol_simgrbl.py",
                "hardware/sim/__pycache__/x.py", "not-a-module.py"):
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text("")
    assert cfg.package_modules(pkg) == [
        "ledloc_gui", "ledloc_gui.cli", "ledloc_gui.commands", "ledloc_gui.commands._io",
        "ledloc_gui.commands.simulate", "ledloc_gui.hardware", "ledloc_gui.hardware.grbl",
        "ledloc_gui.hardware.grbl.driver", "ledloc_gui.hardware.sim", "ledloc_gui.hardware.sim.protocol_simgrbl",
    ]


def test_the_real_package_lists_its_plugins_commands_and_url_handlers():
    mods = set(cfg.package_modules())
    files = [p for p in (ROOT / "ledloc_gui").rglob("*.py") if "__pycache__" not in p.parts]
    assert len(mods) >= len(files)
    for name in ("ledloc_gui.app", "ledloc_gui.cli", "ledloc_gui.hardware.sim.camera",
                 "ledloc_gui.hardware.sim.stage", "ledloc_gui.hardware.sim.protocol_simgrbl"):
        assert name in mods
    for cmd in (ROOT / "ledloc_gui" / "commands").glob("*.py"):
        if cmd.stem != "__init__":
            assert f"ledloc_gui.commands.{cmd.stem}" in mods


# --- Qt: what is kept ------------------------------------------------------------------

def _qt_modules_named_in(source: str) -> set[str]:
    found = set(re.findall(r"PySide6\.(Qt\w+)", source))
    for listed in re.findall(r"^\s*from\s+PySide6\s+import\s+(\([^)]*\)|[^\n]+)", source, re.M):
        found.update(n for n in re.findall(r"\w+", listed.split("#")[0]) if n.startswith("Qt"))
    return found


def test_the_app_uses_only_the_qt_modules_the_bundle_keeps():
    named = set()
    for path in (ROOT / "ledloc_gui").rglob("*.py"):
        named |= _qt_modules_named_in(path.read_text(encoding="utf-8"))
    assert named, "no PySide6 import found: the scan is broken"
    assert named <= set(cfg.QT_MODULES), f"used but excluded from the bundle: {sorted(named - set(cfg.QT_MODULES))}"
    # what pyqtgraph and the GUI modules import when loaded
    code = ("import importlib, sys, pkgutil\n"
            "import pyqtgraph, ledloc_gui.gui\n"
            "for m in pkgutil.walk_packages(ledloc_gui.gui.__path__, 'ledloc_gui.gui.'):\n"
            "    importlib.import_module(m.name)\n"
            "print(' '.join(sorted({n.split('.')[1] for n in sys.modules if n.startswith('PySide6.Qt')})))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "QT_QPA_PLATFORM": "offscreen"})
    assert out.returncode == 0, out.stderr
    loaded = set(out.stdout.split())
    assert {"QtCore", "QtGui", "QtWidgets"} <= loaded
    assert loaded <= set(cfg.QT_MODULES), f"loaded but excluded from the bundle: {sorted(loaded - set(cfg.QT_MODULES))}"


def test_qt_modules_not_used_are_excluded(tmp_path):
    for name in ("QtCore.abi3.so", "QtNetwork.abi3.so", "QtQml.pyd", "Qt3DCore.cpython-311-x86_64-linux-gnu.so",
                 "QtWidgets.abi3.so", "QtCore.pyi", "Qt", "__init__.py"):
        (tmp_path / name).mkdir() if name == "Qt" else (tmp_path / name).write_text("")
    assert cfg.excluded_qt_modules(tmp_path) == ["PySide6.Qt3DCore", "PySide6.QtNetwork", "PySide6.QtQml"]
    import PySide6

    real = cfg.excluded_qt_modules(Path(PySide6.__file__).parent)
    assert "PySide6.QtNetwork" in real and "PySide6.QtQml" in real
    assert not set(real) & {f"PySide6.{m}" for m in cfg.QT_MODULES}


@pytest.mark.parametrize("dest, kept", [
    ("PySide6/Qt/plugins/platforms/libqxcb.so", True),
    ("PySide6/Qt/plugins/platforms/libqoffscreen.so", True),
    ("PySide6/Qt/plugins/platforms/libqwayland.so", True),
    ("PySide6/Qt/plugins/platforms/libqminimal.so", True),
    ("PySide6\\plugins\\platforms\\qwindows.dll", True),
    ("PySide6/Qt/plugins/platforms/libqvnc.so", False),
    ("PySide6/Qt/plugins/platforms/libqlinuxfb.so", False),
    ("PySide6/Qt/plugins/platforms/libqeglfs.so", False),
    ("PySide6/Qt/plugins/platforms/libqvkkhrdisplay.so", False),
    ("PySide6/Qt/plugins/platformthemes/libqgtk3.so", False),
    ("PySide6/Qt/plugins/platformthemes/libqxdgdesktopportal.so", True),
    ("PySide6/Qt/plugins/egldeviceintegrations/libqeglfs-kms-integration.so", False),
    ("PySide6/Qt/plugins/generic/libqtuiotouchplugin.so", False),
    ("PySide6/Qt/plugins/tls/libqopensslbackend.so", False),
    ("PySide6/Qt/plugins/imageformats/libqsvg.so", True),
    ("PySide6/Qt/plugins/xcbglintegrations/libqxcb-glx-integration.so", True),
    ("PySide6/Qt/translations/qtbase_de.qm", False),
    ("PySide6/Qt/lib/libQt6Core.so.6", True),
    ("cv2/cv2.abi3.so", True),
    ("plugins/platforms/libqvnc.so", True),  # not Qt's: left alone
])
def test_which_collected_files_are_kept(dest, kept):
    assert cfg.keep_collected(dest) is kept


# --- the spec, run against stand-ins for PyInstaller's build classes --------------------

class _Target:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _run_spec(monkeypatch, tmp_path):
    calls = {}

    class Analysis(_Target):
        def __init__(self, scripts, **kwargs):
            super().__init__(scripts, **kwargs)
            calls["analysis"] = self
            self.scripts = [("pyiboot01_bootstrap", "/x/pyiboot01_bootstrap.py", "PYSOURCE"),
                            ("pyi_rth_pkgutil", "/x/pyi_rth_pkgutil.py", "PYSOURCE")]
            self.scripts += [(Path(s).stem, s, "PYSOURCE") for s in scripts]
            self.binaries = [("PySide6/Qt/plugins/platforms/libqvnc.so", "/s/libqvnc.so", "BINARY"),
                             ("PySide6/Qt/plugins/platforms/libqxcb.so", "/s/libqxcb.so", "BINARY")]
            self.datas = [("PySide6/Qt/translations/qtbase_de.qm", "/s/qtbase_de.qm", "DATA")]
            self.pure = []

    class EXE(_Target):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            calls.setdefault("exes", []).append(self)

    class COLLECT(_Target):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            calls["collect"] = self

    import PySide6

    hooks = types.ModuleType("PyInstaller.utils.hooks")
    hooks.collect_submodules = lambda pkg: [pkg, f"{pkg}.cli"]
    hooks.copy_metadata = lambda dist: [(f"/site/{dist}-{cfg.version()}.dist-info", f"{dist}-{cfg.version()}.dist-info")]
    paths = {"ledloc_gui": ROOT / "ledloc_gui", "PySide6": Path(PySide6.__file__).parent}
    hooks.get_package_paths = lambda pkg: (str(paths[pkg].parent), str(paths[pkg]))
    for name in ("PyInstaller", "PyInstaller.utils"):
        monkeypatch.setitem(sys.modules, name, types.ModuleType(name))
    monkeypatch.setitem(sys.modules, "PyInstaller.utils.hooks", hooks)
    monkeypatch.setitem(sys.modules, "PyInstaller.utils.hooks.qt", None)  # ImportError: the backstop filter only
    monkeypatch.setitem(sys.modules, "bundle_config", cfg)
    monkeypatch.setattr(sys, "path", list(sys.path))
    spec_globals = {"SPECPATH": str(INSTALLERS), "Analysis": Analysis, "PYZ": _Target, "EXE": EXE,
                    "COLLECT": COLLECT, "__file__": str(INSTALLERS / "ledloc.spec")}
    exec(compile((INSTALLERS / "ledloc.spec").read_text(), "ledloc.spec", "exec"), spec_globals)
    return calls


def test_the_spec_builds_two_executables_in_one_folder(monkeypatch, tmp_path):
    calls = _run_spec(monkeypatch, tmp_path)
    a = calls["analysis"]
    hidden = a.kwargs["hiddenimports"]
    assert "ledloc_gui.hardware.sim.protocol_simgrbl" in hidden and "ledloc_gui.commands.simulate" in hidden
    assert set(cfg.package_modules()) <= set(hidden)
    datas = a.kwargs["datas"]
    assert any(dest == f"ledloc-{cfg.version()}.dist-info" for _, dest in datas), "entry points not bundled"
    assert (str(RESOURCES), "resources") in datas
    assert "PySide6.QtNetwork" in a.kwargs["excludes"] and "tkinter" in a.kwargs["excludes"]
    assert [b[0] for b in a.binaries] == ["PySide6/Qt/plugins/platforms/libqxcb.so"]
    assert a.datas == []

    exes = {e.kwargs["name"]: e for e in calls["exes"]}
    assert set(exes) == {"ledloc-gui", "ledloc"}
    assert exes["ledloc-gui"].kwargs["console"] is False and exes["ledloc"].kwargs["console"] is True
    for name, own in (("ledloc-gui", "launch_gui"), ("ledloc", "launch_cli")):
        exe = exes[name]
        assert exe.kwargs["exclude_binaries"] is True
        names = [s[0] for s in exe.args[1]]
        assert names[-1] == own and "pyi_rth_pkgutil" in names
        assert {"launch_gui", "launch_cli"} - {own} & set(names) == set()
    coll = calls["collect"]
    assert coll.kwargs["name"] == cfg.bundle_name()
    assert all(e in coll.args for e in calls["exes"])


def test_the_launchers_call_the_entry_points():
    for exe, script, _ in cfg.EXECUTABLES:
        tree = ast.parse((INSTALLERS / script).read_text())
        imports = {(n.module, a.name) for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
        target = {"ledloc-gui": ("ledloc_gui.app", "main"), "ledloc": ("ledloc_gui.cli", "main")}[exe]
        assert target in imports
    # the same entry points pip installs
    text = (ROOT / "pyproject.toml").read_text()
    assert 'ledloc-gui = "ledloc_gui.app:main"' in text and 'ledloc = "ledloc_gui.cli:main"' in text


# --- icons -----------------------------------------------------------------------------

def _ico_entries(data: bytes):
    reserved, kind, count = struct.unpack_from("<HHH", data)
    assert (reserved, kind) == (0, 1)
    out = []
    for i in range(count):
        w, h, _, _, planes, bits, size, offset = struct.unpack_from("<BBBBHHII", data, 6 + 16 * i)
        assert offset + size <= len(data)
        out.append((w or 256, h or 256, bits, data[offset:offset + size]))
    return out


def _check_icons(folder: Path):
    svg = ET.parse(folder / "ledloc.svg").getroot() if (folder / "ledloc.svg").exists() else None
    png = (folder / "ledloc.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height, depth, colour = struct.unpack(">IIBB", png[16:26])
    assert (width, height, depth, colour) == (256, 256, 8, 6)  # 8-bit RGBA
    entries = _ico_entries((folder / "ledloc.ico").read_bytes())
    assert sorted(e[0] for e in entries) == [16, 24, 32, 48, 64, 128, 256]
    for w, h, bits, blob in entries:
        assert w == h and bits == 32
        if w == 256:
            assert blob[:8] == b"\x89PNG\r\n\x1a\n"
        else:
            size, bw, bh = struct.unpack_from("<Iii", blob)
            assert (size, bw, bh) == (40, w, 2 * w)
            assert len(blob) == 40 + 4 * w * w + ((w + 31) // 32) * 4 * w
    return svg


def test_the_committed_icons():
    svg = _check_icons(RESOURCES)
    assert svg.tag.endswith("svg") and svg.get("viewBox") == "0 0 256 256"


def test_make_icons_renders_them(tmp_path):
    out = subprocess.run([sys.executable, str(INSTALLERS / "make_icons.py"), "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=120, env={**os.environ, "QT_QPA_PLATFORM": "offscreen"})
    assert out.returncode == 0, out.stderr
    _check_icons(tmp_path)
    w, h, rows = smoke.read_png(tmp_path / "ledloc.png")
    mid = rows[128][3 * 128:3 * 128 + 3]
    corner = rows[0][0:3]
    assert mid != corner  # the mark is drawn, not an empty canvas


# --- the smoke test's own screenshot check ----------------------------------------------

def _qt_png(path: Path, noisy: bool):
    from PySide6 import QtGui

    app = QtGui.QGuiApplication.instance() or QtGui.QGuiApplication([])  # noqa: F841
    img = QtGui.QImage(800, 600, QtGui.QImage.Format.Format_RGB32)
    img.fill(QtGui.QColor("#1e1e1e"))
    if noisy:
        for y in range(0, 600, 2):
            for x in range(0, 800, 3):
                img.setPixelColor(x, y, QtGui.QColor((x * 7 + y * 3) % 256, (x + y) % 256, (x * y) % 256))
    assert img.save(str(path))


def test_screenshot_check_tells_an_image_from_a_blank_window(tmp_path):
    _qt_png(tmp_path / "image.png", noisy=True)
    _qt_png(tmp_path / "blank.png", noisy=False)
    assert "800x600" in smoke.check_screenshot(tmp_path / "image.png")
    with pytest.raises(AssertionError, match="colours"):
        smoke.check_screenshot(tmp_path / "blank.png")
    with pytest.raises(AssertionError, match="no screenshot"):
        smoke.check_screenshot(tmp_path / "missing.png")


# --- Linux: desktop entry and tarball -------------------------------------------------------

def _desktop_entry(path: Path) -> dict[str, str]:
    parser = configparser.ConfigParser(interpolation=None, delimiters=("=",))
    parser.optionxform = str
    parser.read(path, encoding="utf-8")
    return dict(parser["Desktop Entry"])


def _validate_desktop(path: Path):
    tool = shutil.which("desktop-file-validate")
    if tool:
        out = subprocess.run([tool, str(path)], capture_output=True, text=True)
        assert out.returncode == 0 and "error" not in out.stdout, out.stdout + out.stderr


def test_the_desktop_entry():
    path = INSTALLERS / "linux" / "ledloc.desktop"
    entry = _desktop_entry(path)
    assert entry["Type"] == "Application" and entry["Name"] == "ledloc"
    assert entry["Exec"] == "ledloc-gui" and entry["Icon"] == "ledloc" and entry["Terminal"] == "false"
    assert "Science" in entry["Categories"].split(";")
    _validate_desktop(path)


def _fake_bundle(parent: Path, version: str) -> Path:
    bundle = parent / f"ledloc-{version}"
    (bundle / "_internal").mkdir(parents=True)
    (bundle / "_internal" / "libfake.so").write_text("x")
    for exe in ("ledloc", "ledloc-gui"):
        (bundle / exe).write_text(f'#!/bin/sh\necho "{exe} {version} $*"\n')
        (bundle / exe).chmod(0o755)
    return bundle


def _tarball(bundle: Path, out: Path) -> Path:
    proc = subprocess.run(["bash", str(INSTALLERS / "linux" / "make_tarball.sh"), str(bundle), str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    (tarball,) = out.glob(f"{bundle.name}-linux-*.tar.gz")
    return tarball


def _unpack_and_run(tarball: Path, where: Path, env: dict, *args: str) -> subprocess.CompletedProcess:
    with tarfile.open(tarball) as tar:
        tar.extractall(where, filter="data")
    name = tarball.name.split("-linux-")[0]
    return subprocess.run([str(where / name / "install.sh"), *args], env=env, capture_output=True, text=True,
                          timeout=60)


def test_the_tarball_installs_into_the_users_applications_and_uninstalls(tmp_path):
    home = tmp_path / "station home"  # a space, to check the menu entry's quoting
    home.mkdir()
    env = {"HOME": str(home), "PATH": "/usr/bin:/bin"}
    tarball = _tarball(_fake_bundle(tmp_path / "dist", "9.9.9"), tmp_path / "out")
    with tarfile.open(tarball) as tar:
        names = set(tar.getnames())
    for member in ("ledloc", "ledloc-gui", "_internal/libfake.so", "install.sh", "VERSION",
                   "share/applications/ledloc.desktop", "share/icons/hicolor/256x256/apps/ledloc.png",
                   "share/icons/hicolor/scalable/apps/ledloc.svg"):
        assert f"ledloc-9.9.9/{member}" in names

    proc = _unpack_and_run(tarball, tmp_path / "unpack", env)
    assert proc.returncode == 0, proc.stderr
    app = home / ".local" / "lib" / "ledloc-9.9.9"
    run = subprocess.run([str(home / ".local" / "bin" / "ledloc-gui"), "--sim"], capture_output=True, text=True)
    assert run.stdout.strip() == "ledloc-gui 9.9.9 --sim"
    assert (home / ".local" / "bin" / "ledloc").resolve() == (app / "ledloc").resolve()
    desktop = home / ".local" / "share" / "applications" / "ledloc.desktop"
    entry = _desktop_entry(desktop)
    assert entry["Exec"] == f'"{app}/ledloc-gui"' and entry["TryExec"] == f"{app}/ledloc-gui"
    _validate_desktop(desktop)
    icons = home / ".local" / "share" / "icons" / "hicolor"
    assert (icons / "256x256" / "apps" / "ledloc.png").read_bytes() == (RESOURCES / "ledloc.png").read_bytes()
    assert (icons / "scalable" / "apps" / "ledloc.svg").is_file()
    assert "not on PATH" in proc.stdout

    # an update replaces the older version
    newer = _tarball(_fake_bundle(tmp_path / "dist2", "9.10.0"), tmp_path / "out2")
    proc = _unpack_and_run(newer, tmp_path / "unpack2", env)
    assert proc.returncode == 0, proc.stderr
    assert not app.exists() and (home / ".local" / "lib" / "ledloc-9.10.0" / "ledloc-gui").is_file()
    run = subprocess.run([str(home / ".local" / "bin" / "ledloc")], capture_output=True, text=True)
    assert run.stdout.strip() == "ledloc 9.10.0"

    # uninstall, from the installed copy, leaves nothing of it behind
    unrelated = home / ".local" / "bin" / "other-tool"
    unrelated.write_text("keep me")
    proc = subprocess.run([str(home / ".local" / "lib" / "ledloc-9.10.0" / "install.sh"), "--uninstall"],
                          env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert not list((home / ".local" / "lib").glob("ledloc-*"))
    assert sorted(p.name for p in (home / ".local" / "bin").iterdir()) == ["other-tool"]
    assert not desktop.exists() and not (icons / "256x256" / "apps" / "ledloc.png").exists()


def test_the_tarball_maker_refuses_a_folder_that_is_no_bundle(tmp_path):
    (tmp_path / "something").mkdir()
    proc = subprocess.run(["bash", str(INSTALLERS / "linux" / "make_tarball.sh"), str(tmp_path / "something")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "ledloc-<version>" in proc.stderr
    bundle = _fake_bundle(tmp_path, "1.0.0")
    (bundle / "ledloc").unlink()
    proc = subprocess.run(["bash", str(INSTALLERS / "linux" / "make_tarball.sh"), str(bundle)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "ledloc is missing" in proc.stderr


def test_the_installer_refuses_a_folder_the_menu_entry_cannot_name(tmp_path):
    tarball = _tarball(_fake_bundle(tmp_path / "dist", "1.0.0"), tmp_path / "out")
    prefix = tmp_path / "R&D"
    proc = _unpack_and_run(tarball, tmp_path / "unpack", {"HOME": str(tmp_path), "PATH": "/usr/bin:/bin",
                                                           "PREFIX": str(prefix)})
    assert proc.returncode == 2 and "cannot install" in proc.stderr
    assert not prefix.exists()


# --- Windows: the Inno Setup script ----------------------------------------------------------

ISS = INSTALLERS / "windows" / "ledloc.iss"

# parameters and flags of the sections used, as the Inno Setup documentation lists them
ISS_PARAMETERS = {
    "Languages": {"Name", "MessagesFile", "LicenseFile", "InfoBeforeFile", "InfoAfterFile"},
    "Tasks": {"Name", "Description", "GroupDescription", "Flags", "Components", "Check", "Languages"},
    "InstallDelete": {"Type", "Name", "Tasks", "Components", "Check", "Languages"},
    "UninstallDelete": {"Type", "Name", "Tasks", "Components", "Check", "Languages"},
    "Files": {"Source", "DestDir", "DestName", "Excludes", "Attribs", "Permissions", "FontInstall", "StrongAssemblyName",
              "Flags", "Tasks", "Components", "Check", "Languages", "BeforeInstall", "AfterInstall", "MinVersion",
              "OnlyBelowVersion"},
    "Icons": {"Name", "Filename", "Parameters", "WorkingDir", "HotKey", "Comment", "IconFilename", "IconIndex",
              "AppUserModelID", "AppUserModelToastActivatorCLSID", "Flags", "Tasks", "Components", "Check",
              "Languages"},
    "Run": {"Filename", "Description", "Parameters", "WorkingDir", "StatusMsg", "RunOnceId", "Verb", "Flags",
            "Tasks", "Components", "Check", "Languages", "BeforeInstall", "AfterInstall"},
}
ISS_FLAGS = {
    "Tasks": {"checkablealone", "checkedonce", "dontinheritcheck", "exclusive", "restart", "unchecked"},
    "Files": {"ignoreversion", "recursesubdirs", "createallsubdirs", "restartreplace", "uninsneveruninstall",
              "replacesameversion", "confirmoverwrite", "onlyifdoesntexist", "skipifsourcedoesntexist"},
    "Icons": {"createonlyiffileexists", "excludefromshowinnewinstall", "preventpinning", "runmaximized",
              "runminimized", "uninsneveruninstall", "useapppaths"},
    "Run": {"nowait", "postinstall", "skipifsilent", "skipifnotsilent", "unchecked", "shellexec", "runhidden",
            "runasoriginaluser", "runascurrentuser", "waituntilidle", "waituntilterminated", "hidewizard"},
}


def _iss():
    text = ISS.read_text(encoding="utf-8")
    defines = dict(re.findall(r'^\s*#define\s+(\w+)\s+"([^"]*)"', text, re.M))
    sections: dict[str, list[str]] = {}
    current = None
    for line in text.splitlines():
        s = line.strip()
        if not s or s.startswith(";") or s.startswith("#"):
            continue
        m = re.fullmatch(r"\[(\w+)\]", s)
        if m:
            current = m.group(1)
            sections.setdefault(current, [])
        elif current:
            sections[current].append(s)
    return text, defines, sections


def _entry(line: str) -> dict[str, str]:
    out = {}
    for part in re.findall(r'(\w+):\s*("[^"]*"|[^;]*)', line):
        out[part[0]] = part[1].strip().strip('"')
    return out


def test_the_inno_setup_script_names_this_version():
    text, defines, _ = _iss()
    assert defines["AppVersion"] == cfg.version(), "update the default AppVersion in installers/windows/ledloc.iss"
    # the bundle folder it packs is the one the spec makes
    m = re.search(r'#define BundleDir .*"\.\.\\\.\.\\dist\\(ledloc-)" \+ AppVersion', text)
    assert m and m.group(1) + defines["AppVersion"] == cfg.bundle_name()
    build = (INSTALLERS / "windows" / "build.ps1").read_text()
    assert "/DAppVersion=$version" in build and "/DNumericVersion=$numeric" in build
    assert "#ifndef NumericVersion" in text


def test_the_inno_setup_script_installs_with_start_menu_entry_and_uninstaller():
    _, defines, sections = _iss()
    setup = dict(line.split("=", 1) for line in sections["Setup"])
    assert re.fullmatch(r"\{\{[0-9A-F]{8}-[0-9A-F]{4}-[0-9A-F]{4}-[0-9A-F]{4}-[0-9A-F]{12}\}", setup["AppId"])
    assert setup["DefaultDirName"] == r"{autopf}\{#AppName}"
    assert setup["ArchitecturesAllowed"] == setup["ArchitecturesInstallIn64BitMode"] == "x64compatible"
    assert setup["UninstallDisplayIcon"] == r"{app}\{#GuiExe}"
    assert setup.get("Uninstallable", "yes") == "yes"
    assert (ISS.parent / setup["SetupIconFile"].replace("\\", "/")).resolve() == RESOURCES / "ledloc.ico"
    gui_exe = [name for name, _, console in cfg.EXECUTABLES if not console][0] + ".exe"
    assert defines["GuiExe"] == gui_exe

    for section, lines in sections.items():
        if section not in ISS_PARAMETERS:
            continue
        for line in lines:
            entry = _entry(line)
            assert entry and set(entry) <= ISS_PARAMETERS[section], f"[{section}] {line}"
            flags = set(entry.get("Flags", "").split())
            assert flags <= ISS_FLAGS.get(section, set()), f"[{section}] unknown flags {flags}"
    files = [_entry(x) for x in sections["Files"]]
    assert files == [{"Source": "{#BundleDir}\\*", "DestDir": "{app}",
                      "Flags": "ignoreversion recursesubdirs createallsubdirs"}]
    icons = [_entry(x) for x in sections["Icons"]]
    start_menu = [i for i in icons if i["Name"].startswith("{autoprograms}\\")]
    assert start_menu and all(i["Filename"] == "{app}\\{#GuiExe}" for i in icons)
    run = [_entry(x) for x in sections["Run"]]
    assert run[0]["Filename"] == "{app}\\{#GuiExe}" and "postinstall" in run[0]["Flags"]
    deletes = [_entry(x) for x in sections["UninstallDelete"]]
    assert all(d["Name"].startswith("{app}") for d in deletes)  # never anything outside the program's folder
    assert {"Type": "filesandordirs", "Name": "{app}\\_internal"} in [_entry(x) for x in sections["InstallDelete"]]


# --- documentation -----------------------------------------------------------------------------

def test_the_build_command_is_documented():
    for doc in (ROOT / "README.md", INSTALLERS / "README.md"):
        assert "bash installers/build.sh" in doc.read_text(), doc


# --- the real bundle ---------------------------------------------------------------------------

def test_the_built_bundle_passes_its_smoke_test():
    bundle = os.environ.get("LEDLOC_BUNDLE")
    if os.environ.get("LEDLOC_BUILD_BUNDLE") == "1":
        proc = subprocess.run(["bash", str(INSTALLERS / "build.sh"), "--no-tarball"], cwd=ROOT,
                              capture_output=True, text=True, timeout=1800)
        assert proc.returncode == 0, (proc.stdout + proc.stderr)[-4000:]
        assert "smoke test passed" in proc.stdout
        return
    if not bundle:
        pytest.skip("builds take minutes: set LEDLOC_BUILD_BUNDLE=1 to build the bundle and smoke-test it, "
                    "or LEDLOC_BUNDLE=dist/ledloc-<version> to smoke-test a bundle already built")
    proc = subprocess.run([sys.executable, str(INSTALLERS / "smoke_test.py"), bundle], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
