"""Recording frames from any camera into a folder the image-folder camera replays.

A recording folder holds ``frame_000000.png``… (lossless, 8 or 16 bit as grabbed) and
``frames.csv``: one row per frame with its timestamp, exposure, gain and the table
position when it was grabbed. The folder camera reads that file back into each frame's
``meta["table_um"]`` and timestamp.
"""

from __future__ import annotations

import csv
import io
import json
import threading
import time
from pathlib import Path
from typing import Any, Callable

import cv2

from ...core.files import write_atomic
from ..camera import Camera, Frame
from ..errors import DeviceError

INDEX_NAME = "frames.csv"
INFO_NAME = "recording.json"
COLUMNS = ("file", "index", "timestamp_s", "exposure_ms", "gain", "table_x_um", "table_y_um")
FORMATS = {"png": ".png", "tiff": ".tif"}


class RecordingError(DeviceError):
    """A frame could not be saved; the message says why in plain words."""


def read_index(folder: Path) -> dict[str, dict[str, Any]]:
    """The per-frame records of a recording folder, by file name; {} when there are none.
    A damaged index only loses its metadata, never the frames."""
    path = Path(folder) / INDEX_NAME
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        return {}
    out: dict[str, dict[str, Any]] = {}
    for row in csv.DictReader(io.StringIO(text)):
        try:
            rec: dict[str, Any] = {"timestamp_s": float(row["timestamp_s"]),
                                   "exposure_ms": float(row["exposure_ms"]), "gain": float(row["gain"])}
            if row.get("table_x_um") not in (None, ""):
                rec["table_um"] = (float(row["table_x_um"]), float(row["table_y_um"]))
            out[row["file"]] = rec
        except (KeyError, TypeError, ValueError):
            continue
    return out


def encode(image, fmt: str = "png") -> bytes:
    ok, buf = cv2.imencode(FORMATS[fmt], image)
    if not ok:
        raise RecordingError(f"The frame ({image.dtype}, {image.shape}) could not be encoded as {fmt.upper()}.")
    return buf.tobytes()


class Recorder:
    """Adds frames to a recording folder, one file per frame plus a row in frames.csv.

    ``append=False`` refuses a folder that already holds a recording, so two sessions are
    never mixed by accident; ``append=True`` continues its numbering."""

    def __init__(self, folder: str | Path, *, append: bool = False, fmt: str = "png",
                 camera_name: str = "", settings: dict[str, Any] | None = None):
        if fmt not in FORMATS:
            raise ValueError(f"format must be one of: {', '.join(FORMATS)}")
        self.folder = Path(folder).expanduser()
        self.fmt = fmt
        self._lock = threading.Lock()
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecordingError(f"The folder {str(self.folder)!r} cannot be created: "
                                 f"{exc.strerror or exc}.") from None
        existing = read_index(self.folder)
        if existing and not append:
            raise RecordingError(f"The folder {str(self.folder)!r} already holds a recording of "
                                 f"{len(existing)} frames.", hint="Choose an empty folder, or append to it.")
        self.count = len(existing)
        self._next = self._next_number()
        self.paths: list[Path] = []
        if not (self.folder / INFO_NAME).exists():
            info = {"camera": camera_name, "settings": settings or {},
                    "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
            self._write(self.folder / INFO_NAME, (json.dumps(info, indent=1, default=str) + "\n").encode())

    def _next_number(self) -> int:
        nums = [int(p.stem.split("_")[-1]) for p in self.folder.glob("frame_*")
                if p.stem.split("_")[-1].isdigit()]
        return max(nums, default=-1) + 1

    def _write(self, path: Path, data: bytes) -> None:
        try:
            write_atomic(path, data)
        except OSError as exc:
            raise RecordingError(f"Cannot write {path.name} into {str(self.folder)!r}: "
                                 f"{exc.strerror or exc}.") from None

    def add(self, frame: Frame, table_um: tuple[float, float] | None = None) -> Path:
        """Save one frame; ``table_um`` is the table position (µm) when it was grabbed."""
        with self._lock:
            name = f"frame_{self._next:06d}{FORMATS[self.fmt]}"
            path = self.folder / name
            self._write(path, encode(frame.image, self.fmt))
            x, y = ("", "") if table_um is None else (f"{float(table_um[0]):.3f}", f"{float(table_um[1]):.3f}")
            index = self.folder / INDEX_NAME
            new = not index.exists()
            try:
                with open(index, "a", newline="", encoding="utf-8") as fh:
                    w = csv.writer(fh)
                    if new:
                        w.writerow(COLUMNS)
                    w.writerow([name, frame.index, f"{frame.timestamp:.6f}", f"{frame.exposure_ms:g}",
                                f"{frame.gain:g}", x, y])
            except OSError as exc:
                raise RecordingError(f"Cannot write {INDEX_NAME} into {str(self.folder)!r}: "
                                     f"{exc.strerror or exc}.") from None
            self._next += 1
            self.count += 1
            self.paths.append(path)
            return path


def save_frame(frame: Frame, folder: str | Path, table_um: tuple[float, float] | None = None,
               fmt: str = "png") -> Path:
    """Save the current frame into a recording folder (added after any frames already there)."""
    return Recorder(folder, append=True, fmt=fmt).add(frame, table_um)


def _position(stage) -> tuple[float, float] | None:
    if stage is None:
        return None
    x, y = stage.position()
    return float(x), float(y)


def record_sequence(source, folder: str | Path, count: int, *, stage=None, interval_s: float = 0.0,
                    stop: threading.Event | None = None, progress: Callable[[int, Frame], None] | None = None,
                    timeout_s: float = 10.0, fmt: str = "png", append: bool = False) -> list[Path]:
    """Record ``count`` frames from a Camera (grabbed here) or a FrameGrabber (its newest
    frames, each once), with the table position at each frame. Stops early when ``stop``
    is set. Blocking: the GUI runs it in a worker thread."""
    from ..acquisition import FrameGrabber

    if count < 1:
        raise ValueError("record at least one frame")
    cam = source.camera if isinstance(source, FrameGrabber) else source
    if not isinstance(cam, Camera):
        raise TypeError("record from a Camera or a FrameGrabber")
    rec = Recorder(folder, append=append, fmt=fmt, camera_name=cam.name, settings=cam.settings())
    stop = stop or threading.Event()
    last_index = None
    while len(rec.paths) < count and not stop.is_set():
        frame = _next_from_grabber(source, last_index, timeout_s, stop) if isinstance(source, FrameGrabber) \
            else source.grab()
        if frame is None:
            break
        last_index = frame.index
        rec.add(frame, _position(stage))
        if progress:
            progress(len(rec.paths), frame)
        if interval_s > 0 and len(rec.paths) < count:
            stop.wait(interval_s)
    return rec.paths


def _next_from_grabber(grabber, last_index, timeout_s: float, stop: threading.Event) -> Frame | None:
    deadline = time.monotonic() + timeout_s
    while not stop.is_set():
        f = grabber.latest()
        if f is not None and f.index != last_index:
            return f
        if time.monotonic() > deadline:
            raise RecordingError(f"No new frame from the camera in {timeout_s:g} s; recording stopped.",
                                 hint=grabber.error or "")
        stop.wait(0.005)
    return None
