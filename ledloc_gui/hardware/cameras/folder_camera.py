"""The image-folder camera: replays recorded frames (PNG, TIFF, BMP; 8 or 16 bit) in name order.

Detection, inspection and error analysis then run on recorded data exactly as on a live
camera. A folder written by :mod:`.recording` also gives back each frame's timestamp,
exposure and table position (``meta["table_um"]``). A single image file works too: it is
shown as a still.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ...core.image_files import decode_image
from ..camera import Camera, Frame
from ..errors import CameraError, DeviceNotFound
from . import IMAGE_EXTENSIONS, Option, as_bool, check_pixels, natural_key, to_grey
from .recording import INDEX_NAME, read_index


def read_image(path: Path) -> np.ndarray:
    """Read one image with its bit depth; raises CameraError in plain words if it cannot."""
    try:
        data = np.fromfile(str(path), dtype=np.uint8)   # imdecode copes with any path encoding
    except OSError as exc:
        raise CameraError(f"The image {path.name} could not be read: {exc.strerror or exc}.") from None
    try:
        img = decode_image(data)
    except ValueError as exc:
        raise CameraError(f"The image {path.name} could not be read: {exc}.") from None
    return check_pixels(img, f"The image {path.name}")


def list_images(folder: Path) -> list[Path]:
    try:
        names = os.listdir(folder)
    except OSError as exc:
        raise DeviceNotFound(f"The folder {str(folder)!r} cannot be read: {exc.strerror or exc}.") from None
    files = [folder / n for n in names if Path(n).suffix.lower() in IMAGE_EXTENSIONS and not n.startswith(".")]
    return sorted((f for f in files if f.is_file()), key=lambda p: natural_key(p.name))


class FolderCamera(Camera):
    """Replays a folder of PNG/TIFF/BMP frames, or shows one image, as a camera."""

    DEVICES_NOTE = "any folder of PNG, TIFF or BMP frames, or one image (option path)"
    sees_table = False        # recorded: the live table's moves do not move these frames
    OPTIONS = (
        Option("path", "str", "", "folder of frames, or one image file"),
        Option("rate", "float", 10.0, "frames per second to replay at (0: as fast as they are read)"),
        Option("loop", "bool", True, "start again after the last frame"),
        Option("grey", "bool", True, "convert colour frames to grey"),
        Option("exposure_ms", "float", 1.0, "exposure reported for frames that have none recorded"),
    )

    def __init__(self, path: str = "", rate: float = 10.0, loop: bool = True, grey: bool = True,
                 exposure_ms: float = 1.0):
        if not path:
            raise DeviceNotFound("No folder or image given for the image-folder camera.",
                                 hint="Set its path option to a folder of PNG, TIFF or BMP frames.")
        self.path = Path(path).expanduser()
        self.rate = self._check_rate(rate)
        self.loop = as_bool(loop)
        self.grey = as_bool(grey)
        self.exposure_ms = float(exposure_ms)
        self.name = f"image {self.path.name}" if self.path.is_file() else f"folder of frames {self.path.name}"
        self._files: list[Path] = []
        self._index_meta: dict[str, dict[str, Any]] = {}
        self._times: np.ndarray | None = None
        self._pos = 0
        self._loops = 0
        self._delivered = 0
        self._size = (0, 0)
        self._next_t = 0.0
        self._open = False
        self._lock = threading.Lock()
        self.skipped: list[str] = []     # files that could not be read, in the order met

    @staticmethod
    def _check_rate(rate: Any) -> float:
        r = float(rate)
        if not 0 <= r <= 10_000:
            raise ValueError("the replay rate must be between 0 and 10000 frames per second")
        return r

    @classmethod
    def contract_options(cls) -> dict[str, Any]:
        """Two generated 16-bit frames, rewritten each time in one temporary folder."""
        import tempfile

        from ...core.files import write_atomic

        d = Path(tempfile.gettempdir()) / "ledloc-contract" / "frames"
        d.mkdir(parents=True, exist_ok=True)
        for i in range(2):
            ok, png = cv2.imencode(".png", np.full((48, 64), 1000 * (i + 1), np.uint16))
            write_atomic(d / f"frame_{i}.png", png.tobytes())
        return {"path": str(d), "rate": 0}

    # --- Camera -------------------------------------------------------------------------
    def open(self) -> None:
        with self._lock:
            if self.path.is_file():
                if self.path.suffix.lower() not in IMAGE_EXTENSIONS:
                    raise DeviceNotFound(f"{self.path.name} is not a PNG, TIFF or BMP image.")
                files = [self.path]
            elif self.path.is_dir():
                files = list_images(self.path)
                if not files:
                    raise DeviceNotFound(f"The folder {str(self.path)!r} holds no PNG, TIFF or BMP images.")
            else:
                raise DeviceNotFound(f"There is no folder or image at {str(self.path)!r}.")
            self._index_meta = read_index(self.path) if self.path.is_dir() else {}
            first = None
            for f in files:     # the first readable frame gives the size; damaged ones are skipped
                try:
                    first = self._prepare(read_image(f))
                    break
                except CameraError:
                    continue
            if first is None:
                raise DeviceNotFound(f"None of the {len(files)} images in {str(self.path)!r} could be read; "
                                     "they are damaged or not images.")
            self._files = files
            self._times = self._recorded_times()
            self._size = (first.shape[1], first.shape[0])
            self._pos = self._loops = self._delivered = 0
            self._next_t = time.monotonic()
            self._open = True

    def close(self) -> None:
        self._open = False

    @property
    def is_open(self) -> bool:
        return self._open

    @property
    def sensor_size(self) -> tuple[int, int]:
        return self._size

    @property
    def frame_count(self) -> int:
        return len(self._files)

    @property
    def finished(self) -> bool:
        """True after the last frame of a recording replayed once."""
        return self._open and not self._still and not self.loop and self._loops > 0

    @property
    def _still(self) -> bool:
        return self.path.is_file()

    def _prepare(self, img: np.ndarray) -> np.ndarray:
        return to_grey(img) if self.grey else img

    def grab(self) -> Frame:
        if not self._open:
            raise CameraError("The image-folder camera is not open.", hint="Open it before grabbing.")
        with self._lock:
            if self.finished:
                raise CameraError(f"The recording in {self.path.name} has ended ({len(self._files)} frames).",
                                  hint="Turn on loop to replay it again.")
            if self.rate > 0:   # deliver on the replay clock, like a sensor
                wait = self._next_t - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                self._next_t = max(self._next_t + 1.0 / self.rate, time.monotonic())
            f = self._files[self._pos]
            pos, loops = self._pos, self._loops
            self._pos += 1
            if self._pos >= len(self._files):
                self._pos, self._loops = 0, self._loops + 1
            try:
                img = self._prepare(read_image(f))
            except CameraError:
                self.skipped.append(f.name)
                raise
            self._size = (img.shape[1], img.shape[0])
            self._delivered += 1
            rec = self._index_meta.get(f.name, {})
            meta: dict[str, Any] = {"file": str(f), "position": pos, "loop": loops}
            if "table_um" in rec:
                meta["table_um"] = rec["table_um"]
            return Frame(img, self._timestamp(pos, loops), float(rec.get("exposure_ms") or self.exposure_ms),
                         float(rec.get("gain") or 1.0), self._delivered, meta)

    def _recorded_times(self) -> np.ndarray | None:
        """Each file's recorded time from the first's (s), a file without a row placed between
        its neighbours' (a recording cut short by a disk fault may lack the last rows); None
        when fewer than two files have times, or they do not rise."""
        t = np.array([self._index_meta.get(f.name, {}).get("timestamp_s", np.nan) for f in self._files], float)
        known = np.flatnonzero(np.isfinite(t))
        if len(known) < 2 or np.any(np.diff(t[known]) <= 0):
            return None
        i = np.arange(len(t))
        step = float(np.median(np.diff(t[known]) / np.diff(known)))
        # between rows: in line with the neighbours; before the first, after the last: one
        # median frame step apart
        t = np.interp(i, known, t[known])
        t += step * (np.minimum(i - known[0], 0) + np.maximum(i - known[-1], 0))
        return t - t[0]

    def _timestamp(self, pos: int, loops: int) -> float:
        """Recorded time when known, else the replay clock; always rising across loops."""
        period = 1.0 / self.rate if self.rate > 0 else 0.1
        if self._times is not None:
            return float(self._times[pos] + loops * (self._times[-1] + period))
        return (loops * len(self._files) + pos) * period

    def settings(self) -> dict[str, Any]:
        return {"path": str(self.path), "rate": self.rate, "loop": self.loop, "grey": self.grey,
                "position": self._pos, "frames": len(self._files)}

    def set(self, name: str, value: Any) -> None:
        with self._lock:
            if name == "rate":
                self.rate = self._check_rate(value)
                self._next_t = time.monotonic()
            elif name == "loop":
                self.loop = as_bool(value)
            elif name == "grey":
                self.grey = as_bool(value)
            elif name == "position":
                p = int(value)
                if not 0 <= p < max(1, len(self._files)):
                    raise ValueError(f"position must be between 0 and {len(self._files) - 1}")
                self._pos, self._loops = p, 0
            else:
                super().set(name, value)


__all__ = ["FolderCamera", "read_image", "list_images", "INDEX_NAME"]
