"""The GenICam camera: GigE Vision and USB3 Vision industrial cameras through Aravis.

Aravis is reached through GObject introspection (PyGObject, ``gi``). Nothing of it is
imported until a camera is opened or listed, so this module loads everywhere; where
Aravis is missing the error says what to install. Free run delivers the newest complete
frame; software trigger grabs one frame on request (after the table has settled). A
camera that goes away is reported, then reopened with the same settings once it answers.
"""

from __future__ import annotations

import re
import threading
import time
from typing import Any

from ..camera import Camera, Frame
from ..errors import CameraError, DeviceDisconnected, DeviceError, DeviceNotFound, DeviceTimeout
from . import DeviceInfo, as_bool
from .genicam_support import (OPTIONS, TRIGGERS, _msg, aravis_missing_reason, convert,  # noqa: F401
                              drop_later, list_genicam_devices, load_aravis, pixel_format_name, stream_dropped)

LOST_AFTER_TIMEOUTS = 3        # consecutive frame timeouts that count as a lost camera
RECONNECT_S = 1.0              # between attempts to reopen a lost camera


class GenICamCamera(Camera):
    """A GigE Vision or USB3 Vision industrial camera through Aravis."""

    OPTIONS = OPTIONS

    def __init__(self, device: str = "", pixel_format: str = "Mono8", region: Any = "", exposure_ms: float = 0.0,
                 gain: float = -1.0, frame_rate: float = 0.0, trigger: str = "free", buffers: int = 8,
                 grey: bool = True, timeout_s: float = 0.0):
        if trigger not in TRIGGERS:
            raise ValueError(f"trigger must be one of: {', '.join(TRIGGERS)}")
        if int(buffers) < 2:
            raise ValueError("the buffer pool needs at least 2 buffers")
        self.device = str(device or "")
        self._want: dict[str, Any] = {"pixel_format": pixel_format, "region": self._parse_region(region),
                                      "exposure_ms": float(exposure_ms or 0), "gain": float(gain),
                                      "frame_rate": float(frame_rate or 0), "trigger": trigger}
        self.buffers, self.grey, self.timeout_s = int(buffers), as_bool(grey), float(timeout_s or 0)
        self.name = f"GenICam {self.device or 'camera'}"
        self._lock = threading.RLock()
        self._cam = self._stream = None
        self._open = False
        self._lost = False
        self._lost_flag = threading.Event()      # set by Aravis' heartbeat thread
        self._next_reconnect = 0.0
        self._timeouts = 0
        self._index = 0
        self._dropped_before = 0                 # dropped frames of earlier connections
        self._state: dict[str, Any] = {}
        self.reconnects = 0

    @staticmethod
    def _parse_region(region: Any) -> tuple[int, int, int, int] | None:
        if region in (None, "", ()):
            return None
        # "x,y,w,h"; ":" or ";" also separate, for command lines that split options at commas
        parts = [int(v) for v in (re.split(r"[,:;\s]+", region.strip()) if isinstance(region, str) else region)]
        if len(parts) != 4 or parts[2] <= 0 or parts[3] <= 0 or min(parts) < 0:
            raise ValueError("region must be x,y,width,height with a positive width and height")
        return tuple(parts)

    @classmethod
    def list_devices(cls) -> list[DeviceInfo]:
        return list_genicam_devices()

    @classmethod
    def contract_skip_reason(cls) -> str | None:
        from .fake_gv import unavailable_reason

        return unavailable_reason()

    @classmethod
    def contract_options(cls) -> dict[str, Any]:
        from .fake_gv import ADDRESS

        return {"device": ADDRESS, "region": "0,0,128,96", "frame_rate": 100.0}

    @classmethod
    def contract_context(cls):
        """Runs the fake GigE Vision camera on loopback for the contract test."""
        from contextlib import contextmanager

        from .fake_gv import FakeGvCamera

        @contextmanager
        def ctx():
            with FakeGvCamera():
                yield cls.contract_options()
        return ctx()

    # --- connection --------------------------------------------------------------------
    def _connect(self) -> None:
        """Open the device, apply every wanted setting, and start acquiring."""
        A = load_aravis()
        dev_id = self.device
        if not dev_id:
            devs = list_genicam_devices()
            if not devs:
                raise DeviceNotFound("No GenICam camera was found.",
                                     hint="Check its cable and power, and for GigE Vision that it is on this "
                                          "computer's subnet.")
            dev_id = self.device = devs[0].id
        try:
            cam = A.Camera.new(dev_id)
        except Exception as exc:
            raise DeviceNotFound(f"The GenICam camera {dev_id!r} cannot be opened: {_msg(exc)}.",
                                 hint="Check its cable and power, and that no other program is controlling "
                                      "it (a GigE Vision camera takes one controller at a time).") from None
        self._cam = cam
        flag = self._lost_flag = threading.Event()      # per connection: an old device's late signal
        cam.get_device().connect("control-lost", lambda *_: flag.set())   # must not hit the new one
        try:
            self._configure(cam)
            self._start_stream()
        except Exception as exc:
            objs = [o for o in (self._stream, cam) if o is not None]
            self._cam, self._stream = None, None
            drop_later(objs)
            if isinstance(exc, DeviceError):
                raise
            raise CameraError(f"The GenICam camera {dev_id!r} could not be set up: {_msg(exc)}.") from None
        self.name = f"GenICam {cam.get_vendor_name()} {cam.get_model_name()} ({dev_id})"
        self._lost, self._timeouts = False, 0

    def _configure(self, cam) -> None:
        for name in ("pixel_format", "region", "exposure_ms", "gain", "frame_rate", "trigger"):
            self._apply_one(cam, name)
        if cam.is_gv_device():
            try:
                cam.gv_auto_packet_size()     # the largest packet the network path carries
            except Exception:
                pass
        self._read_state(cam)

    def _apply_one(self, cam, name: str) -> None:
        v = self._want[name]
        if name == "pixel_format":
            self._feature("pixel format", lambda: cam.set_pixel_format_from_string(v))
        elif name == "region" and v is not None:
            self._feature("region", lambda: cam.set_region(*v))
        elif name == "exposure_ms" and v > 0:
            self._feature("exposure", lambda: cam.set_exposure_time(v * 1000.0))
        elif name == "gain" and v >= 0:
            self._feature("gain", lambda: cam.set_gain(v))
        elif name == "frame_rate" and v > 0 and cam.is_frame_rate_available():
            self._feature("frame rate", lambda: cam.set_frame_rate(v))
        elif name == "trigger":
            cam.set_acquisition_mode(load_aravis().AcquisitionMode.CONTINUOUS)
            if v == "software":
                if not cam.is_software_trigger_supported():
                    raise CameraError("This camera has no software trigger.", hint="Use free run.")
                self._feature("software trigger", lambda: cam.set_trigger("Software"))
            else:
                self._feature("free run", cam.clear_triggers)

    def _feature(self, what: str, fn) -> None:
        try:
            fn()
        except Exception as exc:
            raise CameraError(f"The camera refused the {what}: {_msg(exc)}.") from None

    def _read_state(self, cam) -> None:
        try:
            self._state = self._query_state(cam)
        except Exception as exc:
            raise CameraError(f"The camera's settings could not be read: {_msg(exc)}.") from None

    def _query_state(self, cam) -> dict[str, Any]:
        x, y, w, h = cam.get_region()
        st = {"device": self.device, "pixel_format": cam.get_pixel_format_as_string(),
              "region": (x, y, w, h), "sensor": tuple(cam.get_sensor_size()), "trigger": self._want["trigger"],
              "buffers": self.buffers}
        if cam.is_exposure_time_available():
            st["exposure_ms"] = cam.get_exposure_time() / 1000.0
            lo, hi = cam.get_exposure_time_bounds()
            st["exposure_ms_range"] = (lo / 1000.0, hi / 1000.0)
        if cam.is_gain_available():
            st["gain"] = cam.get_gain()
            st["gain_range"] = tuple(cam.get_gain_bounds())
        if cam.is_frame_rate_available():
            st["frame_rate"] = cam.get_frame_rate()
            st["frame_rate_range"] = tuple(cam.get_frame_rate_bounds())
        return st

    def _start_stream(self) -> None:
        A = load_aravis()
        cam = self._cam
        stream = cam.create_stream(None, None)
        if stream is None:
            raise CameraError("The camera's image stream could not be opened.")
        size = cam.get_payload()
        for _ in range(self.buffers):
            stream.push_buffer(A.Buffer.new_allocate(size))
        self._stream = stream
        cam.start_acquisition()

    def _stop_stream(self) -> None:
        cam, stream = self._cam, self._stream
        if stream is not None:
            self._dropped_before += stream_dropped(stream)
        self._stream = None
        if cam is not None:
            try:
                cam.stop_acquisition()
            except Exception:
                pass
        if stream is not None:
            drop_later([stream])

    def _disconnect(self, reachable: bool) -> None:
        if reachable:
            self._stop_stream()
        elif self._stream is not None:
            self._dropped_before += stream_dropped(self._stream)
        objs = [o for o in (self._stream, self._cam) if o is not None]
        self._cam = self._stream = None
        drop_later(objs)

    def open(self) -> None:
        with self._lock:
            if self._open:
                return
            self._connect()
            self._open = True

    def close(self) -> None:
        with self._lock:
            if self._cam is not None:
                self._disconnect(reachable=not self._lost and not self._lost_flag.is_set())
            self._open = False

    @property
    def is_open(self) -> bool:
        return self._open

    @property
    def connected(self) -> bool:
        return self._open and not self._lost

    @property
    def sensor_size(self) -> tuple[int, int]:
        r = self._state.get("region")
        return (r[2], r[3]) if r else (0, 0)

    # --- frames ------------------------------------------------------------------------
    def _wait_s(self) -> float:
        if self.timeout_s > 0:
            return self.timeout_s
        exp = self._state.get("exposure_ms", 10.0) / 1000.0
        period = 1.0 / self._state["frame_rate"] if self._state.get("frame_rate") else 0.1
        return max(1.0, 2 * exp + 3 * period)

    def _mark_lost(self) -> DeviceDisconnected:
        self._lost = True
        self._disconnect(reachable=False)
        self._next_reconnect = time.monotonic() + RECONNECT_S
        return DeviceDisconnected(f"The camera {self.device!r} stopped answering; it may have been unplugged "
                                  "or switched off.", hint="ledloc reconnects as soon as it answers again.")

    def _reconnect(self) -> None:
        wait = self._next_reconnect - time.monotonic()
        if wait > 0:                   # pace the attempts, so a caller in a loop never spins
            time.sleep(min(wait, RECONNECT_S))
        try:
            self._connect()
        except DeviceError as exc:
            self._next_reconnect = time.monotonic() + RECONNECT_S
            raise DeviceDisconnected(f"The camera {self.device!r} is still not answering: {exc}") from None
        self.reconnects += 1

    def grab(self) -> Frame:
        with self._lock:
            if not self._open:
                raise CameraError("The GenICam camera is not open.", hint="Open it before grabbing.")
            if self._lost:
                self._reconnect()
            if self._lost_flag.is_set():
                raise self._mark_lost()
            buf = self._pop_frame()
            try:
                return self._to_frame(buf)
            finally:
                if self._stream is not None:
                    self._stream.push_buffer(buf)

    def _pop_frame(self):
        A = load_aravis()
        stream, ok = self._stream, A.BufferStatus.SUCCESS
        software = self._want["trigger"] == "software"
        if software:                      # the frame must be exposed after this call, not before
            while (old := stream.try_pop_buffer()) is not None:
                stream.push_buffer(old)
            try:
                self._cam.software_trigger()
            except Exception as exc:
                raise self._mark_lost() from exc
        deadline = time.monotonic() + self._wait_s()
        while True:
            buf = stream.timeout_pop_buffer(100_000)       # short slices: notice control loss quickly
            if buf is not None and buf.get_status() != ok:
                stream.push_buffer(buf)                    # incomplete frame: counted by the stream
                buf = None
            if buf is not None:
                break
            if self._lost_flag.is_set():
                raise self._mark_lost()
            if time.monotonic() > deadline:
                self._timeouts += 1
                if self._timeouts >= LOST_AFTER_TIMEOUTS:
                    raise self._mark_lost()
                raise DeviceTimeout(f"No frame from the camera {self.device!r} in {self._wait_s():.1f} s.",
                                    hint="Check the trigger mode and the exposure.")
        self._timeouts = 0
        while not software and (newer := stream.try_pop_buffer()) is not None:   # newest only
            if newer.get_status() == ok:
                stream.push_buffer(buf)
                buf = newer
            else:
                stream.push_buffer(newer)
        return buf

    def _to_frame(self, buf) -> Frame:
        w, h, fmt = buf.get_image_width(), buf.get_image_height(), buf.get_image_pixel_format()
        img = convert(buf.get_image_data(), w, h, fmt, self.grey)
        self._index += 1
        ts = buf.get_timestamp() or buf.get_system_timestamp()
        return Frame(img, ts / 1e9, float(self._state.get("exposure_ms", 0.0)) or 1.0,
                     float(self._state.get("gain", 1.0)), self._index,
                     {"frame_id": buf.get_frame_id(), "pixel_format": pixel_format_name(fmt),
                      "dropped_frames": self.dropped_frames, "region": self._state.get("region")})

    @property
    def dropped_frames(self) -> int:
        """Frames the camera sent that never arrived whole, or found no free buffer, since open."""
        s = self._stream
        return self._dropped_before + (stream_dropped(s) if s is not None else 0)

    # --- settings ----------------------------------------------------------------------
    def settings(self) -> dict[str, Any]:
        return {**self._state, "dropped_frames": self.dropped_frames, "reconnects": self.reconnects,
                "connected": self.connected, "grey": self.grey}

    def set(self, name: str, value: Any) -> None:
        with self._lock:
            if name == "grey":
                self.grey = as_bool(value)
                return
            if name == "buffers":
                if int(value) < 2:
                    raise ValueError("the buffer pool needs at least 2 buffers")
                self.buffers = int(value)
                self._apply_restart()
                return
            if name not in self._want:
                super().set(name, value)
            old = self._want[name]
            self._want[name] = self._check(name, value)
            if self._cam is None or self._lost:
                return                             # applied when it reconnects
            restart = name in ("pixel_format", "region", "trigger")   # payload or acquisition mode change
            if restart:
                self._stop_stream()
            try:
                self._apply_one(self._cam, name)
            except DeviceError:
                self._want[name] = old
                try:
                    self._apply_one(self._cam, name)
                except DeviceError:
                    pass
                raise
            finally:
                self._read_state(self._cam)
                if restart:
                    self._start_stream()

    def _check(self, name: str, value: Any) -> Any:
        if name == "region":
            return self._parse_region(value)
        if name == "trigger":
            if value not in TRIGGERS:
                raise ValueError(f"trigger must be one of: {', '.join(TRIGGERS)}")
            return value
        if name == "pixel_format":
            return str(value)
        v = float(value)
        rng = self._state.get(f"{name}_range")
        if rng and v > 0 and not rng[0] <= v <= rng[1]:
            raise ValueError(f"{name.replace('_', ' ')} must be between {rng[0]:g} and {rng[1]:g}")
        return v

    def _apply_restart(self) -> None:
        if self._cam is None or self._lost:
            return                                 # applied when it reconnects
        self._stop_stream()
        self._start_stream()


__all__ = ["GenICamCamera", "list_genicam_devices", "load_aravis", "aravis_missing_reason"]
