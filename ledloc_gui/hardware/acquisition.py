"""A background grabber that keeps only the newest frame.

The live view pulls ``latest()`` on its own timer, so a slow consumer never builds a
queue of stale frames and the camera never waits for the screen. A paced grabber (for
the simulated camera, whose frames cost this process the time to draw them) keeps at most
one frame ahead of the consumer: a fresh frame is ready when the view asks, yet frames
nobody will show are not drawn.
"""

from __future__ import annotations

import threading
import time
from collections import deque

from .camera import Camera, Frame
from .errors import DeviceError


class FrameGrabber:
    PACE_TIMEOUT_S = 0.1     # a paced grabber still refreshes this often when nobody takes frames

    def __init__(self, camera: Camera, name: str = "grabber", paced: bool = False):
        self.camera = camera
        self.paced = paced
        self._taken = threading.Event()
        self._untaken = 0
        self._name = name
        self._lock = threading.Lock()
        self._latest: Frame | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._times: deque[float] = deque(maxlen=30)
        self._grab_lock = threading.Lock()     # held while grabbing: pause() waits for it
        self._running = threading.Event()
        self._running.set()
        self.error: str | None = None
        self.frames = 0

    def start(self) -> None:
        if self._thread and self._thread.is_alive():
            return
        if not self.camera.is_open:
            self.camera.open()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self._running.wait(0.1):
                continue
            try:
                with self._grab_lock:
                    if not self._running.is_set():
                        continue
                    f = self.camera.grab()
                    if getattr(f, "host_time_s", None) is None:   # arrival: latency about constant
                        f.host_time_s = time.monotonic()
            except DeviceError as exc:
                # keep the last good frame on screen; say what went wrong; try again shortly
                self.error = str(exc)
                self._stop.wait(0.2)
                continue
            with self._lock:
                self._latest = f
                self.frames += 1
                self._times.append(time.monotonic())
                self._untaken += 1
                ahead = self._untaken >= 2
                if ahead:
                    self._taken.clear()
            self.error = None
            if self.paced and ahead:
                self._taken.wait(self.PACE_TIMEOUT_S)

    def pause(self) -> None:
        """Stop grabbing (returns once the grab in progress is done), e.g. while a station job
        uses the camera with its own region of interest; the last frame stays available."""
        self._running.clear()
        with self._grab_lock:
            pass

    def resume(self) -> None:
        self._running.set()

    @property
    def paused(self) -> bool:
        return not self._running.is_set()

    def latest(self) -> Frame | None:
        with self._lock:
            self._untaken = 0
            self._taken.set()
            return self._latest

    def fps(self) -> float:
        """Frames per second over the last ~30 frames (wall time)."""
        with self._lock:
            t = list(self._times)
        if len(t) < 2 or t[-1] <= t[0]:
            return 0.0
        return (len(t) - 1) / (t[-1] - t[0])

    def stop(self, timeout: float = 2.0) -> bool:
        """Stop the thread; returns True if it ended within the timeout."""
        self._stop.set()
        self._taken.set()
        th = self._thread
        if th is not None:
            th.join(timeout)
            return not th.is_alive()
        return True

    @property
    def running(self) -> bool:
        return bool(self._thread and self._thread.is_alive())
