"""The OpenCV camera: USB/UVC cameras, video files and network streams through cv2.VideoCapture.

A reader thread keeps only the newest frame of a live camera, so ``grab()`` never returns
a stale image queued in the driver; a video file hands over every frame at its rate.
Exposure and gain go through the backend's own units (OpenCV passes them to the driver
untranslated); where a driver refuses a setting the error says so plainly instead of
pretending it worked.
"""

from __future__ import annotations

import glob
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..camera import Camera, Frame
from ..errors import CameraError, DeviceDisconnected, DeviceNotFound, DeviceTimeout
from . import DeviceInfo, Option, as_bool, check_pixels, natural_key, to_grey

BACKENDS = {"auto": cv2.CAP_ANY, "v4l2": cv2.CAP_V4L2, "dshow": cv2.CAP_DSHOW, "msmf": cv2.CAP_MSMF,
            "avfoundation": cv2.CAP_AVFOUNDATION, "ffmpeg": cv2.CAP_FFMPEG, "gstreamer": cv2.CAP_GSTREAMER}
RECONNECT_S = 1.0          # between attempts to reopen a device that went away
FAILED_READS = 5           # consecutive failed reads before a device counts as gone


def parse_source(source: Any) -> int | str:
    """A device index (int or digits) or a path/URL string."""
    if isinstance(source, int):
        return source
    s = str(source).strip()
    return int(s) if s.isdigit() else s


class _Quiet:
    """Silence OpenCV's own log while probing devices that may not exist."""

    def __enter__(self):
        self._lvl = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)

    def __exit__(self, *exc):
        cv2.utils.logging.setLogLevel(self._lvl)


class OpenCVCamera(Camera):
    """A USB/UVC camera, video file or stream URL through OpenCV's VideoCapture."""

    OPTIONS = (
        Option("source", "str", "0", "device index (0, 1, …), video file path, or stream URL"),
        Option("backend", "choice", "auto", "OpenCV capture backend", tuple(BACKENDS)),
        Option("width", "int", 0, "requested frame width in pixels (0: the device's default)"),
        Option("height", "int", 0, "requested frame height in pixels (0: the device's default)"),
        Option("fps", "float", 0.0, "requested frame rate; for a video file, the replay rate (0: the file's)"),
        Option("exposure_ms", "float", 0.0, "manual exposure in ms where the driver allows it (0: automatic)"),
        Option("gain", "float", 0.0, "gain in the driver's own units where it allows it (0: leave as is)"),
        Option("grey", "bool", True, "convert colour frames to grey"),
        Option("loop", "bool", True, "replay a video file from the start when it ends"),
        Option("timeout_s", "float", 5.0, "longest wait for a frame before reporting a fault"),
    )

    def __init__(self, source: Any = 0, backend: str = "auto", width: int = 0, height: int = 0,
                 fps: float = 0.0, exposure_ms: float = 0.0, gain: float = 0.0, grey: bool = True,
                 loop: bool = True, timeout_s: float = 5.0):
        if backend not in BACKENDS:
            raise ValueError(f"unknown OpenCV backend {backend!r}; choose one of: {', '.join(BACKENDS)}")
        self.source = parse_source(source)
        self.backend = backend
        self.width, self.height, self.fps = int(width), int(height), float(fps)
        self.exposure_ms, self.gain = float(exposure_ms or 0), float(gain or 0)
        self.grey, self.loop, self.timeout_s = as_bool(grey), as_bool(loop), float(timeout_s)
        self.is_file = isinstance(self.source, str) and "://" not in self.source
        self.sees_table = not self.is_file     # a video file does not move with the table
        self.name = f"OpenCV {'camera ' + str(self.source) if isinstance(self.source, int) else self.source}"
        self._cap: cv2.VideoCapture | None = None
        self._cap_lock = threading.Lock()          # VideoCapture is not safe across threads
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._returned = 0
        self._count = 0
        self._error: Exception | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._open = False
        self._size = (0, 0)
        self._file_fps = 0.0
        self._driver, self._driver_fps = "", None

    @classmethod
    def contract_options(cls) -> dict[str, Any]:
        """A short generated video file (rewritten each time, in one temporary folder), replayed fast."""
        import os
        import tempfile

        folder = Path(tempfile.gettempdir()) / "ledloc-contract"
        folder.mkdir(exist_ok=True)
        tmp = write_test_video(folder / f"clip-{os.getpid()}.avi", frames=6)
        os.replace(tmp, folder / "clip.avi")       # a reader never sees a half-written file
        return {"source": str(folder / "clip.avi"), "fps": 200.0}

    @classmethod
    def list_devices(cls) -> list[DeviceInfo]:
        """USB/UVC cameras OpenCV can open (on Linux the /dev/video nodes that are capture devices)."""
        found = []
        if sys.platform.startswith("linux"):
            nodes = [p[len("/dev/video"):] for p in sorted(glob.glob("/dev/video*"), key=natural_key)]
            candidates = [(int(n), cv2.CAP_V4L2) for n in nodes if n.isdigit()]
        else:
            candidates = [(i, cv2.CAP_ANY) for i in range(4)]
        with _Quiet():
            for idx, api in candidates:
                cap = cv2.VideoCapture(idx, api)
                try:
                    if cap.isOpened():
                        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
                        found.append(DeviceInfo(str(idx), f"camera {idx} ({cap.getBackendName()}, {w}×{h})",
                                                {"source": idx}))
                finally:
                    cap.release()
        return found

    # --- opening -----------------------------------------------------------------------
    def _what(self) -> str:
        if isinstance(self.source, int):
            return f"camera {self.source}"
        return f"video file {self.source!r}" if self.is_file else f"stream {self.source!r}"

    def _open_capture(self) -> cv2.VideoCapture:
        api = BACKENDS[self.backend]
        if self.is_file and not Path(self.source).is_file():
            raise DeviceNotFound(f"There is no video file at {self.source!r}.")
        with _Quiet():
            if isinstance(self.source, str) and not self.is_file:   # bounded waits on network streams
                params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(self.timeout_s * 1000),
                          cv2.CAP_PROP_READ_TIMEOUT_MSEC, int(self.timeout_s * 1000)]
                cap = cv2.VideoCapture(self.source, api, params)
            else:
                cap = cv2.VideoCapture(self.source, api)
        if not cap.isOpened():
            cap.release()
            if self.is_file:
                raise DeviceNotFound(f"The {self._what()} cannot be opened: OpenCV cannot read this format.")
            raise DeviceNotFound(f"The {self._what()} cannot be opened.",
                                 hint="Check that it is plugged in and no other program is using it.")
        if not self.is_file:
            if self.width and self.height:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
            if self.fps:
                cap.set(cv2.CAP_PROP_FPS, self.fps)
            if self.exposure_ms:
                self._apply_exposure(cap, self.exposure_ms)
            if self.gain:
                self._apply(cap, cv2.CAP_PROP_GAIN, self.gain, "gain")
        self._file_fps = float(cap.get(cv2.CAP_PROP_FPS) or 0) if self.is_file else 0.0
        # read once here: settings() must not wait on the reader's lock (a stalled driver)
        self._driver, self._driver_fps = cap.getBackendName(), float(cap.get(cv2.CAP_PROP_FPS) or 0) or None
        return cap

    def _apply(self, cap, prop: int, value: float, what: str) -> None:
        if self.is_file:
            raise CameraError(f"A video file has no {what} to set.")
        if not cap.set(prop, value):
            raise CameraError(f"The {self._what()}'s driver ({cap.getBackendName()}) does not let ledloc set "
                              f"the {what}.", hint="Set it with the camera's own tool, or use automatic mode.")

    def _apply_exposure(self, cap, ms: float) -> None:
        """OpenCV passes exposure through in the driver's unit: V4L2 counts 100 µs, DirectShow
        and Media Foundation take log2 of seconds; others get milliseconds as they are."""
        backend = cap.getBackendName()
        if backend == "V4L2":
            cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)          # V4L2: 1 is manual
            value = ms * 10.0
        elif backend in ("DSHOW", "MSMF"):
            cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 0.25)       # the DirectShow value for manual
            value = float(round(math.log2(ms / 1000.0)))
        else:
            value = ms
        self._apply(cap, cv2.CAP_PROP_EXPOSURE, value, "exposure")

    def open(self) -> None:
        if self._open:
            return
        cap = self._open_capture()
        img = self._read(cap)                 # fail early: a device that opens but sends nothing
        if img is None:
            cap.release()
            raise DeviceNotFound(f"The {self._what()} opened but delivered no frame"
                                 f"{' OpenCV can decode' if self.is_file else ''}.")
        self._cap = cap
        self._size = (img.shape[1], img.shape[0])
        self._error = None
        self._stop.clear()
        self._open = True
        self._publish(img, cap)
        self._thread = threading.Thread(target=self._run, name=f"opencv-{self.source}", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._open = False
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        th = self._thread
        if th is not None and th is not threading.current_thread():
            th.join(self.timeout_s)
        with self._cap_lock:
            if self._cap is not None and not (th and th.is_alive()):
                self._cap.release()
                self._cap = None

    @property
    def is_open(self) -> bool:
        return self._open

    @property
    def sensor_size(self) -> tuple[int, int]:
        return self._size

    # --- reading -----------------------------------------------------------------------
    def _read(self, cap) -> np.ndarray | None:
        with self._cap_lock:
            ok, img = cap.read()
            if not ok and self.is_file and self.loop:
                cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                ok, img = cap.read()
        if not ok or img is None:
            return None
        img = check_pixels(img, f"A frame of the {self._what()}")
        return to_grey(img) if self.grey else img

    def _publish(self, img: np.ndarray, cap) -> None:
        pos_ms = float(cap.get(cv2.CAP_PROP_POS_MSEC)) if self.is_file else None
        fps = self.fps or self._file_fps or float(cap.get(cv2.CAP_PROP_FPS) or 0) or 30.0
        exp = self.exposure_ms or 1000.0 / fps      # unknown exposure: at most one frame period
        t = time.monotonic()              # read off the device: as near its exposure as we learn
        with self._cond:
            self._count += 1
            self._latest = Frame(img, t, exp, self.gain or 1.0, self._count,
                                 {"source": str(self.source), "pos_ms": pos_ms,
                                  "exposure_known": bool(self.exposure_ms)}, host_time_s=t)
            self._size = (img.shape[1], img.shape[0])
            self._error = None
            self._cond.notify_all()

    def _wait_taken(self) -> None:
        """A file has no live scene to fall behind: hand over every frame, none skipped."""
        with self._cond:
            while self._returned < self._count and not self._stop.is_set():
                self._cond.wait(0.1)

    def _fail(self, exc: Exception) -> None:
        with self._cond:
            self._error = exc
            self._cond.notify_all()

    def _period(self) -> float:
        return 1.0 / (self.fps or self._file_fps or 30.0) if self.is_file else 0.0

    def _run(self) -> None:
        failures = 0
        next_t = time.monotonic() + self._period()
        while not self._stop.is_set():
            cap = self._cap
            if cap is None:                      # the device went away: try to reopen it
                try:
                    self._cap = self._open_capture()
                    failures = 0
                except Exception:
                    self._stop.wait(RECONNECT_S)
                continue
            if self.is_file:                     # a file replays at its rate, not as fast as it decodes
                self._wait_taken()
                wait = next_t - time.monotonic()
                if wait > 0 and self._stop.wait(wait):
                    break
                next_t = max(next_t + self._period(), time.monotonic())
            try:
                img = self._read(cap)
            except CameraError as exc:
                self._fail(exc)
                self._stop.wait(0.2)
                continue
            if img is not None:
                failures = 0
                self._publish(img, cap)
                continue
            if self.is_file:
                self._fail(CameraError(f"The {self._what()} has ended.", hint="Turn on loop to replay it."))
                self._stop.wait(0.2)
                continue
            failures += 1
            if failures >= FAILED_READS:
                self._fail(DeviceDisconnected(f"The {self._what()} stopped delivering frames; it may have been "
                                              "unplugged.", hint="ledloc reconnects when it is back."))
                with self._cap_lock:
                    cap.release()
                    self._cap = None
            else:
                self._stop.wait(0.05)
        with self._cap_lock:
            if self._cap is not None:
                self._cap.release()
                self._cap = None

    def grab(self) -> Frame:
        """The newest frame not yet returned; waits up to ``timeout_s`` for it."""
        if not self._open:
            raise CameraError(f"The {self._what()} is not open.", hint="Open it before grabbing.")
        deadline = time.monotonic() + self.timeout_s
        with self._cond:
            while True:
                f = self._latest
                if f is not None and f.index > self._returned:
                    self._returned = f.index
                    self._cond.notify_all()
                    return f
                if self._error is not None:
                    e = self._error           # a fresh exception each time, not one growing traceback
                    raise type(e)(e.args[0], hint=e.hint)
                left = deadline - time.monotonic()
                if left <= 0 or not self._open:
                    raise DeviceTimeout(f"No frame from the {self._what()} in {self.timeout_s:g} s.")
                self._cond.wait(left)

    # --- settings ----------------------------------------------------------------------
    def settings(self) -> dict[str, Any]:
        s: dict[str, Any] = {"source": self.source, "backend": self.backend, "grey": self.grey,
                             "exposure_ms": self.exposure_ms or None, "gain": self.gain or None,
                             "width": self._size[0], "height": self._size[1]}
        s["fps"], s["driver"] = self._driver_fps, self._driver
        if self.is_file:
            s["loop"] = self.loop
        return s

    def set(self, name: str, value: Any) -> None:
        if name == "grey":
            self.grey = as_bool(value)
            return
        if name == "loop":
            self.loop = as_bool(value)
            return
        if name not in ("exposure_ms", "gain", "fps", "width", "height"):
            super().set(name, value)
        v = float(value)
        if v < 0:
            raise ValueError(f"{name} cannot be negative")
        cap = self._cap
        if cap is None:
            setattr(self, name, int(v) if name in ("width", "height") else v)   # applied when (re)opened
            return
        with self._cap_lock:
            if name == "exposure_ms":
                self._apply_exposure(cap, v)
            elif name == "gain":
                self._apply(cap, cv2.CAP_PROP_GAIN, v, "gain")
            elif name == "fps":
                if not self.is_file:
                    self._apply(cap, cv2.CAP_PROP_FPS, v, "frame rate")
                    self._driver_fps = float(cap.get(cv2.CAP_PROP_FPS) or 0) or None
            else:
                self._apply(cap, cv2.CAP_PROP_FRAME_WIDTH if name == "width" else cv2.CAP_PROP_FRAME_HEIGHT,
                            v, name)
        setattr(self, name, int(v) if name in ("width", "height") else v)


def write_test_video(path: str | Path, frames: int = 10, size: tuple[int, int] = (96, 64),
                     fps: float = 25.0) -> Path:
    """A small MJPEG .avi (OpenCV writes it without external codecs): frame i is a flat
    grey of level 20 + 20·i with a bright square, so frames can be told apart."""
    path = Path(path)
    w, h = size
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h), True)
    if not out.isOpened():
        raise CameraError(f"OpenCV cannot write a test video at {str(path)!r}.")
    try:
        for i in range(frames):
            img = np.full((h, w, 3), 20 + 20 * (i % 12), np.uint8)
            img[h // 4: h // 2, w // 4: w // 2] = 250
            out.write(img)
    finally:
        out.release()
    return path
