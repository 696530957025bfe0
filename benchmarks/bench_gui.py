"""The operator's window under load: live-view frame rate with the overlay and detection on,
and the worst stall of the GUI thread while detection, polling and a positioning run go on.

Run:  QT_QPA_PLATFORM=offscreen python benchmarks/bench_gui.py [--seconds S]

The frame rate is printed beside a baseline measured in the same run (the live view with
the overlay and detection off), the live detector's time per frame beside the same frame's
time with nothing else running. While the table jogs, the overlay's chips are compared with
the simulator's truth of the frame on screen, beside where they would be drawn unshifted.
The stall probe is a 5 ms timer: any late tick is time the event loop could not run.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("LEDLOC_CONFIG_DIR", tempfile.mkdtemp(prefix="ledloc-bench-cfg-"))
os.environ.setdefault("LEDLOC_DATA_DIR", tempfile.mkdtemp(prefix="ledloc-bench-data-"))

import numpy as np
from PySide6 import QtCore, QtWidgets

from ledloc_gui.core.detection import detect
from ledloc_gui.core.settings import Settings
from ledloc_gui.gui.main_window import MainWindow
from ledloc_gui.hardware.devices import open_devices

PROBE_MS = 5


class StallProbe(QtCore.QObject):
    def __init__(self):
        super().__init__()
        self.gaps: list[float] = []
        self._t = time.perf_counter()
        self.timer = QtCore.QTimer(self)
        self.timer.setTimerType(QtCore.Qt.TimerType.PreciseTimer)
        self.timer.timeout.connect(self._tick)
        self.timer.start(PROBE_MS)

    def _tick(self):
        t = time.perf_counter()
        self.gaps.append((t - self._t) * 1000 - PROBE_MS)
        self._t = t

    def reset(self):
        self.gaps = []
        self._t = time.perf_counter()


def run_for(app, seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        app.processEvents(QtCore.QEventLoop.ProcessEventsFlag.AllEvents, 5)
        time.sleep(0.001)


def measure(app, win, seconds: float) -> tuple[float, float]:
    f0 = win.frames_shown
    g0 = win.grabber.frames
    t0 = time.perf_counter()
    run_for(app, seconds)
    dt = time.perf_counter() - t0
    return (win.frames_shown - f0) / dt, (win.grabber.frames - g0) / dt


def jog_alignment(app, win, speed_mm_s: float, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """While the table jogs: how far the overlay's chips are drawn from where the frame on screen
    shows them (the simulator's truth of both frames, chips matched by id), px, per view update;
    with the overlay's shift and without it."""
    frames: dict[int, object] = {}
    grab, source = win.grabber.latest, win.live_detector.source

    def keep(f):
        if f is not None:
            frames[f.index] = f
            for k in [k for k in frames if k < f.index - 200]:
                del frames[k]
        return f

    win.grabber.latest = lambda: keep(grab())
    win.live_detector.source = lambda: keep(source())
    shifted, plain = [], []

    def probe():
        res, r = win.overlay.result, win.live_detector.latest()
        shown, det = frames.get(win._last_index), frames.get(win._last_det)
        if res is None or r is None or r.result is not res or shown is None or det is None:
            return
        a = {c["id"]: (c["x"], c["y"]) for c in det.meta["truth"]["chips"]}
        b = {c["id"]: (c["x"], c["y"]) for c in shown.meta["truth"]["chips"]}
        ids = [i for i in a if i in b]
        if len(ids) < 10:
            return
        pa, pb = np.array([a[i] for i in ids]), np.array([b[i] for i in ids])
        # the detections of those chips: nearest to their truth in the detected frame
        d = np.hypot(res.x[None] - pa[:, :1], res.y[None] - pa[:, 1:])
        k = d.argmin(1)
        ok = d[np.arange(len(ids)), k] < 2.0
        xy = np.column_stack([res.x[k], res.y[k]])[ok]
        shifted.append(np.median(np.hypot(*(xy + win.overlay.offset - pb[ok]).T)))
        plain.append(np.median(np.hypot(*(xy - pb[ok]).T)))

    t = QtCore.QTimer()
    t.timeout.connect(probe)
    win.stage_panel.speed_spin.setValue(speed_mm_s)
    run_for(app, 0.5)
    t.start(7)
    win.stage_panel.jog_continuous(1, 1)
    run_for(app, seconds)
    win.stage.controller.jog_cancel()
    run_for(app, 1.0)                  # the table stops: the errors of the last frames count too
    t.stop()
    win.grabber.latest, win.live_detector.source = grab, source
    return np.array(shifted), np.array(plain)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    args = ap.parse_args()
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    from ledloc_gui.gui.gc_guard import MainThreadCollector

    collector = MainThreadCollector(parent=app)   # as the app runs
    win = MainWindow(open_devices(preset="default", seed=1), Settings.load())
    win.resize(1400, 900)
    win.show()
    run_for(app, 2.0)                                  # warm up: first frames, template, detector
    collector.freeze_startup()                         # as the app does once its window is up
    probe = StallProbe()

    win.overlay_action.setChecked(False)
    run_for(app, 0.5)
    base_fps, base_cam = measure(app, win, args.seconds)
    win.overlay_action.setChecked(True)
    run_for(app, 1.0)
    n0 = len(win.overlay.ids)
    probe.reset()
    det_count = [0]
    det_seconds = []
    last = [None]

    def count_det():
        r = win.live_detector.latest()
        if r is not None and r.frame_index != last[0]:
            last[0] = r.frame_index
            det_count[0] += 1
            det_seconds.append(r.seconds)

    dt_timer = QtCore.QTimer()
    dt_timer.timeout.connect(count_det)
    dt_timer.start(5)
    fps, cam = measure(app, win, args.seconds)
    # a full frame of the live view (after the jobs below the newest may be a region of interest)
    frame, size = win.grabber.latest(), win.live_detector.chip_size_px
    det_fps = det_count[0] / args.seconds
    gaps_live = np.array(probe.gaps)

    jog = {v: jog_alignment(app, win, v, 2.5) for v in (2.0, 10.0)}

    win.errors_dock.raise_()          # the plots' first paint is a one-off cost, not a stall of the run
    run_for(app, 0.5)
    probe.reset()
    win.actions_.s_order_run(5)
    t0 = time.perf_counter()
    while win.actions_.busy and time.perf_counter() - t0 < 120:
        run_for(app, 0.2)
    run_for(app, 0.5)                 # the results reach the plots after the job
    gaps_job = np.array(probe.gaps)
    win.close()
    collector.stop()
    alone = []
    for _ in range(20):                # the same frame with nothing else running
        t = time.perf_counter()
        detect(frame.image, size)
        alone.append(time.perf_counter() - t)

    print("Live view, 1280 x 1024 simulated camera (fast mode), window 1400 x 900")
    print(f"{'condition':<36} {'shown fps':>10} {'camera fps':>11} {'vs baseline':>12}")
    print(f"{'overlay and detection off (baseline)':<36} {base_fps:10.1f} {base_cam:11.1f} {1.0:11.2f}x")
    print(f"{'overlay and detection on':<36} {fps:10.1f} {cam:11.1f} {fps / base_fps:11.2f}x")
    # wall time inside the live detector's thread: the camera, the GUI and the detector share the
    # machine's cores and one interpreter, so this is several times the detector's time alone
    each = f", {1000 * np.median(det_seconds):.1f} ms each (median)" if det_seconds else ""
    each += f"; the same frame alone: {1000 * np.median(alone):.1f} ms"
    print(f"live detection: {det_fps:.1f} results/s, {n0} chips per frame{each}")
    print(f"target: >= 30 frames/s shown with the overlay on -> {'met' if fps >= 30 else 'NOT met'}")
    print()
    scale = win.devices.station.camera.scale_um_per_px
    print(f"Overlay while jogging (diagonal, {scale:g} µm/px): how far the chips are drawn from where the")
    print("frame on screen shows them, median over the chips, per view update (px)")
    print(f"{'jog speed':<12} {'updates':>8} {'median':>8} {'95th':>7} {'worst':>7}   {'unshifted median':>16} {'95th':>7}")
    for v, (sh, pl) in jog.items():
        print(f"{v:6.1f} mm/s {len(sh):8d} {np.median(sh):8.2f} {np.percentile(sh, 95):7.2f} {sh.max():7.2f}   "
              f"{np.median(pl):16.2f} {np.percentile(pl, 95):7.2f}")
    print()
    print(f"GUI thread stalls (a {PROBE_MS} ms timer's lateness)")
    print(f"{'while':<44} {'median ms':>10} {'99th ms':>8} {'worst ms':>9}")
    for name, g in (("live view, overlay, detection, polling", gaps_live),
                    ("the same plus an S-order positioning run", gaps_job)):
        if len(g):
            print(f"{name:<44} {np.median(g):10.2f} {np.percentile(g, 99):8.2f} {g.max():9.2f}")
    worst = max(gaps_live.max() if len(gaps_live) else 0, gaps_job.max() if len(gaps_job) else 0)
    print(f"target: never blocked more than 50 ms -> {'met' if worst <= 50 else 'NOT met'} (worst {worst:.1f} ms)")


if __name__ == "__main__":
    main()
