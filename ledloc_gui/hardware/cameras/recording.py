"""Recording frames from any camera into a folder the image-folder camera replays.

A recording folder holds ``frame_000000.png``… (lossless, 8 or 16 bit as grabbed) and
``frames.csv``: one row per frame with its timestamp, exposure, gain and the table
position when it was grabbed. The folder camera reads that file back into each frame's
``meta["table_um"]`` and timestamp.
"""

from __future__ import annotations

import collections
import csv
import io
import json
import threading
import time
from pathlib import Path
from typing import Any, Callable

import cv2

from ...core.files import write_atomic
from ...core.words import plural
from ..camera import Camera, Frame
from ..errors import DeviceError

INDEX_NAME = "frames.csv"
INFO_NAME = "recording.json"
# table_moving: 1 when the table moved between the position readouts around the frame, whose
# straight line gave its position; table_span_um: how far apart they were (the bound of that
# position's error for a move that does not turn back)
COLUMNS = ("file", "index", "timestamp_s", "exposure_ms", "gain", "table_x_um", "table_y_um",
           "table_moving", "table_span_um")
FORMATS = {"png": ".png", "tiff": ".tif"}


class RecordingError(DeviceError):
    """A frame could not be saved; the message says why in plain words. kept: the frames
    saved before it, when the recording had begun (None: refused before any)."""

    kept: list[Path] | None = None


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


def folder_problem(folder: str | Path) -> str | None:
    """Why a new recording cannot go into this folder, in words; None when it can (it does not
    exist yet, or is empty but for hidden files and the info of a recording of no frames)."""
    folder = Path(folder).expanduser()
    if not folder.exists():
        return None
    if not folder.is_dir():
        return f"{str(folder)!r} is a file, not a folder."
    existing = read_index(folder)
    if existing:
        return f"The folder {str(folder)!r} already holds a recording of {plural(len(existing), 'frame')}."
    try:
        others = [p for p in folder.iterdir() if not p.name.startswith(".") and p.name != INFO_NAME]
    except OSError as exc:
        return f"The folder {str(folder)!r} cannot be read: {exc.strerror or exc}."
    if others:
        return f"The folder {str(folder)!r} is not empty ({plural(len(others), 'file')} in it)."
    return None


class Recorder:
    """Adds frames to a recording folder, one file per frame plus a row in frames.csv.

    ``append=False`` refuses a folder that is not empty (folder_problem), so a recording is
    never mixed with other frames or images by accident; ``append=True`` continues its
    numbering."""

    def __init__(self, folder: str | Path, *, append: bool = False, fmt: str = "png",
                 camera_name: str = "", settings: dict[str, Any] | None = None):
        if fmt not in FORMATS:
            raise ValueError(f"format must be one of: {', '.join(FORMATS)}")
        self.folder = Path(folder).expanduser()
        self.fmt = fmt
        self._lock = threading.RLock()     # add() holds it over add_image() and add_row()
        why = None if append else folder_problem(self.folder)
        if why:
            raise RecordingError(why, hint="Choose a new or empty folder.")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecordingError(f"The folder {str(self.folder)!r} cannot be created: "
                                 f"{exc.strerror or exc}.") from None
        existing = read_index(self.folder)
        self.count = len(existing)
        self._next = self._next_number()
        self.paths: list[Path] = []
        if not append or not (self.folder / INFO_NAME).exists():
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
            path = self.add_image(frame)
            self.add_row(path, frame, table_um)
            return path

    def add_image(self, frame: Frame) -> Path:
        """The frame's file only; its row follows with add_row (frames.csv keeps the order of
        the rows, which a live recording writes once the table position is known)."""
        with self._lock:
            path = self.folder / f"frame_{self._next:06d}{FORMATS[self.fmt]}"
            self._write(path, encode(frame.image, self.fmt))
            self._next += 1
            self.paths.append(path)
            return path

    def add_row(self, path: Path, frame: Frame, table_um: tuple[float, float] | None = None,
                motion: tuple[float, bool] | None = None) -> None:
        """frames.csv's row of a frame written by add_image; motion: (span µm, moving) of the
        readouts the position was interpolated between, when known."""
        with self._lock:
            x, y = ("", "") if table_um is None else (f"{float(table_um[0]):.3f}", f"{float(table_um[1]):.3f}")
            moving, span = ("", "") if motion is None or table_um is None else (int(motion[1]), f"{motion[0]:.1f}")
            index = self.folder / INDEX_NAME
            new = not index.exists()
            try:
                with open(index, "a", newline="", encoding="utf-8") as fh:
                    w = csv.writer(fh)
                    if new:
                        w.writerow(COLUMNS)
                    w.writerow([path.name, frame.index, f"{frame.timestamp:.6f}", f"{frame.exposure_ms:g}",
                                f"{frame.gain:g}", x, y, moving, span])
            except OSError as exc:
                raise RecordingError(f"Cannot write {INDEX_NAME} into {str(self.folder)!r}: "
                                     f"{exc.strerror or exc}.") from None
            self.count += 1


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
                    timeout_s: float = 10.0, fmt: str = "png", append: bool = False, clock=None) -> list[Path]:
    """Record ``count`` frames from a Camera (grabbed here) or a FrameGrabber (its newest
    frames, each once), with the table position at each frame (a table standing still: it is
    read when the frame is saved). A replayed frame keeps the position it was recorded with; a
    camera that does not see the table (a recording) gets none from it. Stops early when
    ``stop`` is set. clock: whose time the interval is (a simulated station's own)."""
    from ..acquisition import FrameGrabber

    if count < 1:
        raise ValueError("record at least one frame")
    cam = source.camera if isinstance(source, FrameGrabber) else source
    if not isinstance(cam, Camera):
        raise TypeError("record from a Camera or a FrameGrabber")
    rec = Recorder(folder, append=append, fmt=fmt, camera_name=cam.name, settings=_settings_of(cam))
    stop = stop or threading.Event()
    try:
        _record_into(rec, source, cam, stage, count, interval_s, stop, progress, timeout_s, clock)
    except RecordingError as exc:
        exc.kept = list(rec.paths)
        raise
    return rec.paths


def _record_into(rec, source, cam, stage, count, interval_s, stop, progress, timeout_s, clock) -> None:
    from ..acquisition import FrameGrabber

    last_index = None
    while len(rec.paths) < count and not stop.is_set():
        frame = _next_from_grabber(source, last_index, timeout_s, stop) if isinstance(source, FrameGrabber) \
            else source.grab()
        if frame is None:
            break
        last_index = frame.index
        if "table_um" in frame.meta:
            where = frame.meta["table_um"]
        else:
            where = _position(stage) if cam.sees_table else None
        rec.add(frame, where)
        if progress:
            progress(len(rec.paths), frame)
        if interval_s > 0 and len(rec.paths) < count:
            if clock is not None and getattr(clock, "instant", False):
                clock.sleep(interval_s)      # simulated time: its frames are that far apart
            else:
                stop.wait(interval_s)


def _new_frame(grabber, last_index, wait_s: float, stop: threading.Event) -> Frame | None:
    """The grabber's newest frame once it is another than last_index; None after wait_s, or
    when stop is set."""
    end = time.monotonic() + wait_s
    while True:
        f = grabber.latest()
        if f is not None and f.index != last_index:
            return f
        if stop.wait(0.005) or time.monotonic() > end:
            return None


def _next_from_grabber(grabber, last_index, timeout_s: float, stop: threading.Event) -> Frame | None:
    f = _new_frame(grabber, last_index, timeout_s, stop)
    if f is None and not stop.is_set():
        raise RecordingError(f"No new frame from the camera in {timeout_s:g} s; recording stopped.",
                             hint=grabber.error or "")
    return f


class TrackPosition:
    """The table position at a frame's moment from the stage's PositionTrack (GUI readouts,
    stamped on the host clock as the frames are). A frame's row waits for the first readout
    after the frame (at most wait_s) so that a moving table is placed between two readouts,
    not carried on from the last one."""

    def __init__(self, track, wait_s: float = 0.3):
        self.track = track
        self.wait_s = wait_s

    def ready(self, frame: Frame) -> bool:
        t = frame.host_time_s
        newest = self.track.newest_time
        return t is None or (newest is not None and newest >= t) or time.monotonic() - t > self.wait_s

    def __call__(self, frame: Frame) -> tuple[float, float] | None:
        p = self.track.at(frame.host_time_s)
        return None if p is None else (float(p[0]), float(p[1]))

    def motion(self, frame: Frame) -> tuple[float, bool] | None:
        return self.track.motion_around(frame.host_time_s)


class LiveRecording:
    """Records a FrameGrabber's newest frames (each once) in a thread of its own, beside the
    live view, until stop(), ``count`` frames, or a fault (kept in ``error``, in words).

    Frames that come while one is being written are not recorded (``skipped`` counts them):
    the live view and the camera are never slowed down by the disk. The folder is checked
    when this is made, so a bad one is refused before anything runs."""

    def __init__(self, grabber, folder: str | Path, *, count: int | None = None, interval_s: float = 0.0,
                 position: TrackPosition | None = None, fmt: str = "png", append: bool = False,
                 frame_timeout_s: float = 10.0):
        if count is not None and count < 1:
            raise ValueError("record at least one frame")
        if not (interval_s >= 0):
            raise ValueError("the interval between frames must be 0 s or more")
        cam = grabber.camera
        self.grabber = grabber
        self.recorder = Recorder(folder, append=append, fmt=fmt, camera_name=getattr(cam, "name", ""),
                                 settings=_settings_of(cam))
        self.count, self.interval_s, self.position = count, float(interval_s), position
        self.frame_timeout_s = frame_timeout_s
        self.frames = 0
        self.skipped = 0
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="recording", daemon=True)

    @property
    def folder(self) -> Path:
        return self.recorder.folder

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def start(self) -> "LiveRecording":
        self._thread.start()
        return self

    @property
    def stopping(self) -> bool:
        """Told to stop, and still giving the frames already written their rows."""
        return self._stop.is_set() and self._thread.is_alive()

    def stop(self, timeout_s: float = 5.0) -> bool:
        """Stop and finish the rows of frames already written, waiting at most timeout_s for
        that (0: not at all); True once the thread has ended."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _run(self) -> None:
        pending: collections.deque = collections.deque()   # (path, frame): written, row not yet
        last_index = due = None
        seen_at, paused = time.monotonic(), False
        try:
            while not self._stop.is_set() and (self.count is None or self.frames < self.count):
                f = self._next(last_index)
                if f is None:
                    if self.grabber.paused:
                        # a station job has the camera: no fault, and the frames it takes
                        # meanwhile are no frames this recording missed
                        seen_at, paused = time.monotonic(), True
                    elif time.monotonic() - seen_at > self.frame_timeout_s:
                        raise RecordingError(f"No new frame from the camera in {self.frame_timeout_s:g} s; "
                                             "recording stopped.", hint=self.grabber.error or "")
                else:
                    seen_at = time.monotonic()
                    if not (self.interval_s or paused) and last_index is not None and f.index > last_index + 1:
                        self.skipped += f.index - last_index - 1
                    paused = False
                    last_index = f.index
                    if due is None or f.timestamp >= due:
                        # one frame every S: due on the first frame's time + k·S (no drift from
                        # each frame's lateness); after a pause (a whole S missed), from this frame
                        if due is None or due + self.interval_s <= f.timestamp:
                            due = f.timestamp
                        due += self.interval_s
                        pending.append((self.recorder.add_image(f), f))
                        self.frames += 1
                while pending and (self.position is None or self.position.ready(pending[0][1])):
                    self._row(*pending.popleft())
        except RecordingError as exc:
            self.error = str(exc)
        except Exception as exc:    # a fault of the camera or the disk ends the recording, in words
            self.error = f"Recording stopped: {type(exc).__name__}: {exc}"
        finally:
            self._finish(pending)

    def _finish(self, pending) -> None:
        """Every frame written gets its row, after a stop or a fault alike (its image is on the
        disk; the index may still take a row when the next image did not fit)."""
        while pending:
            path, f = pending.popleft()
            while self.position is not None and not self.position.ready(f):
                time.sleep(0.01)             # ready() gives up after its wait_s
            try:
                self._row(path, f)
            except RecordingError as exc:
                self.error = self.error or str(exc)
                return                       # the next rows would fail alike

    def _row(self, path: Path, f: Frame) -> None:
        if "table_um" in f.meta:        # a replayed frame knows where it was taken
            self.recorder.add_row(path, f, f.meta["table_um"])
        elif self.position is not None:
            self.recorder.add_row(path, f, self.position(f), self.position.motion(f))
        else:
            self.recorder.add_row(path, f)

    def _next(self, last_index) -> Frame | None:
        """The newest frame if it is new, else None after a short wait (rows may be due)."""
        return _new_frame(self.grabber, last_index, 0.05, self._stop)


def _settings_of(cam) -> dict[str, Any]:
    try:
        return cam.settings()
    except Exception:   # a camera that cannot say its settings is still recorded
        return {}
