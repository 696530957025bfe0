"""Live detection for the operator's view: detects on the newest frame in its own thread and
keeps only the newest result, so the view never waits for detection and never falls behind."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

from ..detection import DetectionResult, detect


@dataclass
class LiveResult:
    frame_index: int
    result: DetectionResult
    seconds: float          # detection time of this frame


class LiveDetector:
    """max_rate_hz keeps detection from starving the view of the processor: the overlay
    follows a few times a second while the image runs at the camera's rate."""

    def __init__(self, source: Callable[[], Any], chip_size_px: tuple[float, float] | None,
                 max_rate_hz: float = 6.0):
        self.source = source          # returns the newest Frame or None
        self.chip_size_px = chip_size_px
        self.min_interval_s = 1.0 / max_rate_hz if max_rate_hz > 0 else 0.0
        self._latest: LiveResult | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._enabled = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: str | None = None

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="live-detector", daemon=True)
            self._thread.start()

    def set_enabled(self, on: bool) -> None:
        (self._enabled.set if on else self._enabled.clear)()

    @property
    def enabled(self) -> bool:
        return self._enabled.is_set()

    def _run(self) -> None:
        last = -1
        while not self._stop.is_set():
            if not self._enabled.wait(0.1):
                continue
            f = self.source()
            if f is None or f.index == last or f.offset != (0, 0):
                self._stop.wait(0.005)
                continue
            last = f.index
            t0 = time.perf_counter()
            self._next = t0 + self.min_interval_s
            try:
                res = detect(f.image, self.chip_size_px)
                self.error = None
            except Exception as exc:   # a bad frame must not end live detection
                self.error = f"{type(exc).__name__}: {exc}"
                continue
            with self._lock:
                self._latest = LiveResult(f.index, res, time.perf_counter() - t0)
            wait = self._next - time.perf_counter()
            if wait > 0:
                self._stop.wait(wait)

    def latest(self) -> LiveResult | None:
        with self._lock:
            return self._latest

    def stop(self, timeout: float = 1.0) -> bool:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            return not self._thread.is_alive()
        return True
