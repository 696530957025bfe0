"""Live detection for the operator's view: detects on the newest frame in its own thread and
keeps only the newest result, so the view never waits for detection and never falls behind."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..detection import DetectionResult, detect


@dataclass
class LiveResult:
    frame_index: int
    result: DetectionResult
    seconds: float          # detection time of this frame
    frame_host_time_s: float | None = None   # the frame's Frame.host_time_s: where the table was


class LiveDetector:
    """max_rate_hz keeps detection from starving the view of the processor: the overlay
    follows a few times a second while the image runs at the camera's rate."""

    def __init__(self, source: Callable[[], Any], chip_size_px: tuple[float, float] | None,
                 max_rate_hz: float = 6.0):
        self.source = source          # returns the newest Frame or None
        self.chip_size_px = chip_size_px
        self.min_interval_s = 1.0 / max_rate_hz if max_rate_hz > 0 else 0.0
        self._latest: LiveResult | None = None
        self._generation = 0          # turned off since a detection began: its result is dropped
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
        if not on:
            # what was detected before, or is being detected now, is no answer for the frames
            # after it is turned on again (the table may have moved meanwhile)
            with self._lock:
                self._latest = None
                self._generation += 1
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
            with self._lock:
                generation = self._generation
            t0 = time.perf_counter()
            self._next = t0 + self.min_interval_s
            try:
                res = detect(f.image, self.chip_size_px)
                self.error = None
            except Exception as exc:   # a bad frame must not end live detection
                self.error = f"{type(exc).__name__}: {exc}"
                continue
            with self._lock:
                if generation == self._generation:
                    self._latest = LiveResult(f.index, res, time.perf_counter() - t0, getattr(f, "host_time_s", None))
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


class OverlayPlacement:
    """Where a result measured on one frame lies in another frame, when the table moved
    between them (jogging: the overlay is a few hundred ms older than the frame on screen).

    table_at(t): the table position (µm) at host time t, or None where unknown (a
    PositionTrack's at). pixel_to_table: the station's map of pixel offsets from the
    localization point to table displacements (the calibration, or the nominal scale)."""

    STEP_PX = 50.0    # the map's local linear part is taken over ±this around the localization point

    def __init__(self, table_at: Callable[[float | None], Any], pixel_to_table: Callable[[Any], Any]):
        self.table_at = table_at
        self.pixel_to_table = pixel_to_table
        h = self.STEP_PX
        probe = pixel_to_table(np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]]))
        jac = np.column_stack([probe[0] - probe[1], probe[2] - probe[3]]) / (2 * h)   # µm per px
        self._px_per_um = np.linalg.inv(jac) if abs(np.linalg.det(jac)) > 1e-12 else None

    def shift_px(self, t_from: float | None, t_to: float | None) -> np.ndarray | None:
        """How far (px) a chip seen in the frame of time t_from lies in the frame of t_to; None
        when the table's positions at those times are unknown."""
        a, b = self.table_at(t_from), self.table_at(t_to)
        if a is None or b is None or self._px_per_um is None:
            return None
        # a chip needing w to be centred needs w − Δ after the table moved by Δ: its pixel offset
        # falls by the map's inverse of Δ
        return -(self._px_per_um @ (np.asarray(b, float) - np.asarray(a, float)))
