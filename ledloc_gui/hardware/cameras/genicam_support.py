"""Aravis loading, device discovery and pixel conversion for the GenICam camera.

``gi`` is imported only on first use, so importing this module never fails where Aravis
is missing.
"""

from __future__ import annotations

import threading

import cv2
import numpy as np

from ..errors import CameraError, DeviceError
from . import DeviceInfo, Option

INSTALL_HINT = ("Install Aravis with its introspection data (Debian/Ubuntu: apt install gir1.2-aravis-0.8; "
                "to build PyGObject: libgirepository1.0-dev libcairo2-dev pkg-config) and the Python "
                "binding: pip install 'ledloc[genicam]'.")
TRIGGERS = ("free", "software")
_aravis_mod = None


def load_aravis():
    """The Aravis 0.8 module; DeviceError in plain words when it is not installed."""
    global _aravis_mod
    if _aravis_mod is not None:
        return _aravis_mod
    try:
        import gi

        gi.require_version("Aravis", "0.8")
        from gi.repository import Aravis
    except ImportError as exc:
        raise DeviceError(f"GenICam cameras need Aravis and PyGObject, which are not installed ({exc}).",
                          hint=INSTALL_HINT) from None
    except ValueError as exc:      # gi is there but not the Aravis 0.8 typelib
        raise DeviceError(f"GenICam cameras need Aravis 0.8, which is not installed ({exc}).",
                          hint=INSTALL_HINT) from None
    _aravis_mod = Aravis
    return Aravis


def aravis_missing_reason() -> str | None:
    try:
        load_aravis()
    except DeviceError as exc:
        return str(exc)
    return None


def _msg(exc: Exception) -> str:
    return getattr(exc, "message", None) or str(exc)


def list_genicam_devices() -> list[DeviceInfo]:
    """Discover GigE Vision and USB3 Vision cameras (GigE discovery broadcasts on every interface)."""
    A = load_aravis()
    A.update_device_list()
    out = []
    for i in range(A.get_n_devices()):
        dev_id = A.get_device_id(i)
        addr = A.get_device_address(i) or ""
        label = (f"{A.get_device_vendor(i)} {A.get_device_model(i)}, serial {A.get_device_serial_nbr(i)} "
                 f"({A.get_device_protocol(i)}{', ' + addr if addr else ''})")
        # a camera on loopback (the fake test camera) also answers discovery sent out of other
        # interfaces, and opened by id it would stream to one of those; its address is exact
        key = addr if addr.startswith("127.") else dev_id
        out.append(DeviceInfo(dev_id, label, {"device": key}))
    return out


OPTIONS = (   # the GenICam camera's keyword options
    Option("device", "str", "", "camera id or IP address as listed by `ledloc cameras` (empty: the first)"),
    Option("pixel_format", "choice", "Mono8", "pixel format; Mono10/12/14/16 give 16-bit frames",
           ("Mono8", "Mono10", "Mono12", "Mono14", "Mono16", "RGB8", "BGR8",
            "BayerRG8", "BayerGB8", "BayerGR8", "BayerBG8")),
    Option("region", "str", "", "x,y,width,height in pixels, or x:y:width:height (empty: as the camera has it)"),
    Option("exposure_ms", "float", 0.0, "exposure in ms (0: as the camera has it)"),
    Option("gain", "float", -1.0, "gain in the camera's unit, usually dB (-1: as the camera has it)"),
    Option("frame_rate", "float", 0.0, "frames per second in free run (0: as the camera has it)"),
    Option("trigger", "choice", "free", "free run, or software trigger (one frame per grab)", TRIGGERS),
    Option("buffers", "int", 8, "frame buffers in the pool"),
    Option("grey", "bool", True, "convert colour and Bayer frames to grey"),
    Option("timeout_s", "float", 0.0, "longest wait for a frame (0: from the exposure and frame rate)"),
)


def stream_dropped(stream) -> int:
    """Frames lost on one stream: incomplete, or with no free buffer to land in."""
    n = 0
    for key in ("n_failures", "n_underruns", "n_missing_frames"):
        try:
            n += int(stream.get_info_uint64_by_name(key))
        except Exception:     # not every stream type keeps every counter
            pass
    return n


def drop_later(objs: list) -> None:
    """Release Aravis objects in a thread: releasing a camera that is gone waits seconds for
    it to answer, and that wait must not block the caller."""
    def run(box=objs):
        box.clear()
    threading.Thread(target=run, name="genicam-release", daemon=True).start()


# PFNC pixel format codes: bits 16-23 give the bits per pixel
_MONO = {0x01080001: "Mono8", 0x01100003: "Mono10", 0x01100005: "Mono12", 0x01100025: "Mono14",
         0x01100007: "Mono16"}
_COLOUR = {0x02180014: "RGB8", 0x02180015: "BGR8"}
# GenICam names the Bayer tile from the top-left pixel, OpenCV from the second row's second pixel
_BAYER = {0x01080009: ("BayerRG8", cv2.COLOR_BayerBG2BGR, cv2.COLOR_BayerBG2GRAY),
          0x0108000A: ("BayerGB8", cv2.COLOR_BayerGR2BGR, cv2.COLOR_BayerGR2GRAY),
          0x01080008: ("BayerGR8", cv2.COLOR_BayerGB2BGR, cv2.COLOR_BayerGB2GRAY),
          0x0108000B: ("BayerBG8", cv2.COLOR_BayerRG2BGR, cv2.COLOR_BayerRG2GRAY)}


def pixel_format_name(fmt: int) -> str:
    for table in (_MONO, _COLOUR):
        if fmt in table:
            return table[fmt]
    return _BAYER[fmt][0] if fmt in _BAYER else f"0x{fmt:08x}"


def _plane(data: bytes, w: int, h: int, bytes_per_px: int) -> np.ndarray:
    """Rows of w pixels from a buffer that may pad each row."""
    stride = len(data) // h if h else 0
    if stride < w * bytes_per_px:
        raise CameraError(f"The camera sent {len(data)} bytes for a {w}×{h} frame; the frame is incomplete.")
    a = np.frombuffer(data, np.uint8, count=stride * h).reshape(h, stride)[:, : w * bytes_per_px]
    return a


def convert(data: bytes, w: int, h: int, fmt: int, grey: bool) -> np.ndarray:
    """A frame image (uint8 or uint16, grey or BGR) from an Aravis buffer's bytes."""
    if fmt in _MONO:
        if _MONO[fmt] == "Mono8":
            return np.ascontiguousarray(_plane(data, w, h, 1))
        return np.ascontiguousarray(_plane(data, w, h, 2)).view("<u2").astype(np.uint16, copy=False)
    if fmt in _COLOUR:
        img = np.ascontiguousarray(_plane(data, w, h, 3)).reshape(h, w, 3)
        if _COLOUR[fmt] == "RGB8":
            img = img[:, :, ::-1]
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if grey else np.ascontiguousarray(img)
    if fmt in _BAYER:
        _, to_bgr, to_grey = _BAYER[fmt]
        return cv2.cvtColor(np.ascontiguousarray(_plane(data, w, h, 1)), to_grey if grey else to_bgr)
    raise CameraError(f"The camera sends pixel format {pixel_format_name(fmt)}, which ledloc cannot read.",
                      hint="Choose Mono8, Mono10/12/14/16 (unpacked), RGB8, BGR8 or an 8-bit Bayer format.")
