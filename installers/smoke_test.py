"""Smoke test of a built bundle: both executables start, find their plugins and work.

    python3 installers/smoke_test.py dist/ledloc-0.1.0 [--platform offscreen|xcb] [--keep DIR]

Checks, each reported on one line:
- the bundle carries ledloc's metadata with the device entry points;
- it holds no Qt module, plugin or translation that installers/bundle_config.py leaves out;
- ``ledloc --version`` and ``ledloc-gui --version`` print the bundle's version;
- ``ledloc --help`` lists every sub-command of the source tree (when run from a checkout);
- ``ledloc simulate`` writes a frame and its truth (NumPy, OpenCV, the simulator);
- ``ledloc-gui --sim --quit-after 3 --screenshot PATH`` exits 0 and the screenshot is a
  window-sized PNG with a camera image in it (the simulated station opened through the
  plugin registry, Qt's platform plugin loaded).
With ``--platform xcb`` the GUI runs in a real X window: on $DISPLAY, or on an Xvfb
started for the test when there is no display. Standard library only; exit 0 when every
check passes, 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXE = ".exe" if os.name == "nt" else ""


def read_png(path: Path) -> tuple[int, int, list[bytes]]:
    """Width, height and rows (RGB or RGBA bytes) of an 8-bit, non-interlaced PNG."""
    data = path.read_bytes()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG file")
    pos, idat, header = 8, b"", None
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + length
    width, height, depth, colour, _, _, interlace = header
    channels = {2: 3, 6: 4}.get(colour)
    if depth != 8 or channels is None or interlace:
        raise ValueError(f"unsupported PNG (depth {depth}, colour type {colour}, interlace {interlace})")
    raw, stride = zlib.decompress(idat), width * channels
    rows, prev = [], bytearray(stride)
    for y in range(height):
        f = raw[y * (stride + 1)]
        line = bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - channels] if i >= channels else 0
            b = prev[i]
            c = prev[i - channels] if i >= channels else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(bytes(line))
        prev = line
    return width, height, [bytes(r) if channels == 3 else bytes(v for j, v in enumerate(r) if j % 4 != 3)
                           for r in rows]


def check_screenshot(path: Path) -> str:
    """Raises AssertionError unless the PNG looks like the main window with a camera image."""
    assert path.is_file() and path.stat().st_size > 0, f"no screenshot at {path}"
    w, h, rows = read_png(path)
    assert w >= 640 and h >= 480, f"screenshot is only {w}x{h}"
    # the middle of the window is the live camera image: many grey levels, not one flat colour
    colours = set()
    for row in rows[h // 4:3 * h // 4:4]:
        mid = row[3 * (w // 4):3 * (3 * w // 4)]
        colours.update(mid[i:i + 3] for i in range(0, len(mid), 12))
    assert len(colours) >= 32, f"the window's centre has only {len(colours)} colours: no camera image"
    return f"{w}x{h}, {len(colours)} colours in the centre"


class Smoke:
    def __init__(self, bundle: Path, env: dict[str, str]):
        self.bundle, self.env, self.failed = bundle, env, 0

    def run(self, exe: str, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
        return subprocess.run([str(self.bundle / (exe + EXE)), *args], env=self.env, capture_output=True,
                              text=True, timeout=timeout, cwd=self.bundle)

    def check(self, title: str, fn) -> None:
        t0 = time.monotonic()
        try:
            detail = fn()
        except Exception as exc:  # each check reports and the next one still runs
            self.failed += 1
            print(f"FAIL {title}: {type(exc).__name__}: {exc}")
        else:
            print(f"ok   {title} ({time.monotonic() - t0:.1f} s){': ' + detail if detail else ''}")


def expect_ok(proc: subprocess.CompletedProcess) -> None:
    assert proc.returncode == 0, f"exit {proc.returncode}; stderr: {proc.stderr.strip()[-800:]}"
    assert "Traceback" not in proc.stderr, proc.stderr.strip()[-800:]


def bundle_version(bundle: Path) -> str:
    m = re.fullmatch(r"ledloc-(\d+(?:\.\d+)*\S*)", bundle.name)
    assert m, f"bundle folder {bundle.name} is not named ledloc-<version>"
    return m.group(1)


def start_xvfb() -> tuple[subprocess.Popen, str]:
    xvfb = shutil.which("Xvfb")
    if not xvfb:
        raise SystemExit("smoke test: --platform xcb needs a display or Xvfb (Debian: apt-get install xvfb)")
    for n in range(99, 120):
        if not Path(f"/tmp/.X11-unix/X{n}").exists() and not Path(f"/tmp/.X{n}-lock").exists():
            proc = subprocess.Popen([xvfb, f":{n}", "-screen", "0", "1920x1080x24", "-nolisten", "tcp"],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            for _ in range(100):
                if Path(f"/tmp/.X11-unix/X{n}").exists():
                    return proc, f":{n}"
                if proc.poll() is not None:
                    break
                time.sleep(0.05)
            proc.kill()
    raise SystemExit("smoke test: could not start Xvfb")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Smoke test of a built ledloc bundle.")
    p.add_argument("bundle", type=Path, help="the bundle folder, e.g. dist/ledloc-0.1.0")
    p.add_argument("--platform", choices=("offscreen", "xcb"), default="offscreen",
                   help="Qt platform for the GUI run (xcb: a real X window, on Xvfb if there is no display)")
    p.add_argument("--keep", type=Path, metavar="DIR",
                   help="write the screenshot and outputs here and keep them (by default they go to a "
                        "temporary folder, removed when every check passes)")
    args = p.parse_args(argv)
    bundle = args.bundle.resolve()
    if not bundle.is_dir():
        print(f"smoke test: no bundle at {bundle}", file=sys.stderr)
        return 2
    version = bundle_version(bundle)
    out = args.keep.resolve() if args.keep else Path(tempfile.mkdtemp(prefix="ledloc-smoke-"))
    out.mkdir(parents=True, exist_ok=True)

    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "QT_", "VIRTUAL_ENV"))}
    home = out / "home"  # settings and data of the run stay out of the user's own
    env.update(HOME=str(home), LEDLOC_CONFIG_DIR=str(home / "config"), LEDLOC_DATA_DIR=str(home / "data"),
               XDG_RUNTIME_DIR=str(home / "run"))
    (home / "run").mkdir(parents=True, exist_ok=True)
    os.chmod(home / "run", 0o700)
    xvfb = None
    if args.platform == "xcb":
        env["QT_QPA_PLATFORM"] = "xcb"
        if not env.get("DISPLAY"):
            xvfb, env["DISPLAY"] = start_xvfb()
    else:
        env["QT_QPA_PLATFORM"] = "offscreen"
    s = Smoke(bundle, env)
    print(f"smoke test of {bundle} (Qt platform {env['QT_QPA_PLATFORM']}"
          f"{', DISPLAY ' + env['DISPLAY'] if 'DISPLAY' in env and args.platform == 'xcb' else ''})")

    def metadata():
        internal = bundle / "_internal"
        found = list(internal.glob("ledloc-*.dist-info/entry_points.txt"))
        assert found, f"no ledloc-*.dist-info/entry_points.txt in {internal}"
        text = found[0].read_text()
        for group in ("[ledloc.cameras]", "[ledloc.stages]"):
            assert group in text, f"{found[0].name} has no {group}"
        return found[0].parent.name

    def lean():
        import bundle_config as cfg

        internal = bundle / "_internal"
        extra = cfg.excluded_qt_modules(internal / "PySide6")
        assert not extra, f"Qt modules the app does not use: {', '.join(extra)}"
        dropped = [str(p.relative_to(internal)) for p in internal.rglob("*")
                   if p.is_file() and not cfg.keep_collected(str(p.relative_to(internal)))]
        assert not dropped, f"files the rules drop: {', '.join(dropped[:5])}"
        gtk = sorted(p.name for p in internal.glob("libgtk-3*"))
        assert not gtk, f"GTK came in: {gtk}"
        size = sum(p.stat().st_size for p in bundle.rglob("*") if p.is_file() and not p.is_symlink())
        return f"{size / 2**20:.0f} MiB, Qt modules {', '.join(cfg.QT_MODULES)}"

    def cli_version():
        proc = s.run("ledloc", "--version")
        expect_ok(proc)
        assert proc.stdout.strip() == f"ledloc {version}", f"printed {proc.stdout.strip()!r}"
        return proc.stdout.strip()

    def gui_version():
        proc = s.run("ledloc-gui", "--version")
        expect_ok(proc)
        assert proc.stdout.strip() == f"ledloc {version}", f"printed {proc.stdout.strip()!r}"

    def cli_commands():
        proc = s.run("ledloc", "--help")
        expect_ok(proc)
        src = ROOT / "ledloc_gui" / "commands"
        expected = sorted(f.stem for f in src.glob("*.py") if not f.stem.startswith("_")) if src.is_dir() else []
        expected = expected or ["simulate"]
        # a module sim_controller.py may name its command sim-controller
        missing = [c for c in expected
                   if not any(re.search(rf"^\s+{re.escape(n)}(\s|$)", proc.stdout, re.M)
                              for n in (c, c.replace("_", "-")))]
        assert not missing, f"ledloc --help does not list: {', '.join(missing)}"
        return ", ".join(expected)

    def simulate():
        frames = out / "frames"
        proc = s.run("ledloc", "simulate", "--preset", "default", "--seed", "1", "--frames", "1",
                     "--out", str(frames), timeout=120)
        expect_ok(proc)
        pngs, jsons = sorted(frames.glob("*.png")), sorted(frames.glob("*.json"))
        assert len(pngs) == 1 and len(jsons) == 1, f"wrote {[f.name for f in frames.iterdir()]}"
        return pngs[0].name

    def gui():
        shot = out / "screenshot.png"
        shot.unlink(missing_ok=True)
        t0 = time.monotonic()
        proc = s.run("ledloc-gui", "--sim", "--quit-after", "3", "--screenshot", str(shot), timeout=90)
        took = time.monotonic() - t0
        expect_ok(proc)
        return f"exit 0 after {took:.1f} s, {check_screenshot(shot)}" + (f", {shot}" if args.keep else "")

    try:
        s.check("bundled metadata has the device entry points", metadata)
        s.check("the bundle holds only the Qt parts the app uses", lean)
        s.check("ledloc --version", cli_version)
        if os.name != "nt":  # a windowed executable has no stdout on Windows
            s.check("ledloc-gui --version", gui_version)
        s.check("ledloc --help lists the sub-commands", cli_commands)
        s.check("ledloc simulate writes a frame", simulate)
        s.check(f"ledloc-gui --sim --quit-after 3 --screenshot ({env['QT_QPA_PLATFORM']})", gui)
    finally:
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait(10)
    if s.failed:
        print(f"smoke test FAILED: {s.failed} check(s); outputs kept in {out}")
        return 1
    if not args.keep:
        shutil.rmtree(out, ignore_errors=True)
    print("smoke test passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
