"""Real camera plugins: OpenCV (USB/UVC, video files, streams), image-folder replay, GenICam.

Each plugin is a :class:`~ledloc_gui.hardware.camera.Camera` registered under the entry
point group ``ledloc.cameras``. A plugin class describes its keyword options in
``OPTIONS`` (for the hardware settings form) and may list the devices it can see with the
classmethod ``list_devices()``. Never imports Qt.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import CameraError

#: image files the folder camera replays and the recorder writes (lower case)
IMAGE_EXTENSIONS = (".png", ".tif", ".tiff", ".bmp")


@dataclass(frozen=True)
class Option:
    """One keyword option of a camera plugin, described for a settings form."""

    name: str
    kind: str            # "str", "int", "float", "bool", "choice"
    default: Any
    help: str
    choices: tuple = ()


@dataclass
class DeviceInfo:
    """A device a plugin can open: ``options`` are what to pass to the plugin class."""

    id: str
    label: str
    options: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.id, "label": self.label, "options": self.options}


def as_bool(value: Any) -> bool:
    """A boolean option given as a bool, a number, or text ("yes", "off", "false"…)."""
    if isinstance(value, str):
        v = value.strip().lower()
        if v in ("1", "true", "yes", "on"):
            return True
        if v in ("0", "false", "no", "off", ""):
            return False
        raise ValueError(f"{value!r} is not yes or no")
    return bool(value)


def natural_key(name: str) -> list:
    """Sort key that puts frame_2 before frame_10."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def to_grey(img: np.ndarray) -> np.ndarray:
    """Grey image of the same bit depth; colour is taken as OpenCV's BGR(A)."""
    import cv2

    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    raise CameraError(f"Unsupported image layout {img.shape}; expected grey or colour pixels.")


def check_pixels(img: np.ndarray, what: str) -> np.ndarray:
    """Frames carry uint8 or uint16 pixels only; say so plainly for anything else."""
    if img.dtype not in (np.uint8, np.uint16):
        raise CameraError(f"{what} has {img.dtype} pixels; ledloc reads 8-bit and 16-bit images only.",
                          hint="Save it as an 8-bit or 16-bit PNG or TIFF.")
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    return np.ascontiguousarray(img)


def open_image_camera(path: str, **options: Any):
    """A camera that shows one image file (or replays one folder); for "Open image…"."""
    from .folder_camera import FolderCamera

    cam = FolderCamera(path=str(path), **options)
    cam.open()
    return cam


def _first_sentence(doc: str) -> str:
    para = " ".join(doc.strip().split("\n\n")[0].split())
    return para.split(". ")[0].rstrip(".") + "." if para else ""


def parse_options(plugin: str, pairs: list[str]) -> dict[str, Any]:
    """``["source=0", "fps=30"]`` to keyword options, typed by the plugin's OPTIONS
    (for command lines: ``--camera-option source=0``). Raises ValueError in plain words."""
    from .. import registry

    known = {o.name: o for o in getattr(registry.load_factory("camera", plugin), "OPTIONS", ())}
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        key, text = key.strip(), text.strip()
        if not sep or not key:
            raise ValueError(f"camera option {pair!r} is not NAME=VALUE")
        opt = known.get(key)
        if known and opt is None:
            raise ValueError(f"the {plugin} camera has no option {key!r}; it has: {', '.join(known)}")
        kind = opt.kind if opt else "str"
        try:
            if kind == "int":
                out[key] = int(text)
            elif kind == "float":
                out[key] = float(text)
            elif kind == "bool":
                out[key] = as_bool(text)
            else:
                out[key] = text
        except ValueError:
            raise ValueError(f"camera option {key}={text!r} is not a valid {kind}") from None
        if opt and opt.choices and out[key] not in opt.choices:
            raise ValueError(f"camera option {key} must be one of: {', '.join(map(str, opt.choices))}")
    return out


def open_camera(plugin: str, options: dict[str, Any] | None = None):
    """Create and open one camera, with no fallback to the simulator (for commands such as
    detect, where a simulated image in place of the real one would be wrong). Raises
    DeviceError (PluginError when the plugin is missing) in plain words."""
    from .. import registry
    from ..errors import DeviceError

    factory = registry.load_factory("camera", plugin)
    try:
        cam = factory(**(options or {}))
        cam.open()
    except DeviceError:
        raise
    except (TypeError, ValueError) as exc:     # bad options: the message names the option
        raise DeviceError(f"The {plugin} camera could not be opened: {exc}") from exc
    except Exception as exc:  # third-party faults still reach the person as one plain line
        raise DeviceError(f"The {plugin} camera could not be opened: {type(exc).__name__}: {exc}") from exc
    return cam


def plugin_info() -> list[dict[str, Any]]:
    """Every installed camera plugin: name, one-line description and options (for the settings
    form). A plugin that fails to load is listed with its error instead of options."""
    from .. import registry

    out = []
    for name in registry.discover("camera"):
        try:
            cls = registry.load_factory("camera", name)
        except Exception as exc:  # reported, never raised: one broken plugin must not hide the rest
            out.append({"name": name, "description": "", "options": [], "error": str(exc)})
            continue
        out.append({"name": name, "description": _first_sentence(cls.__doc__ or ""),
                    "options": [o.__dict__ for o in getattr(cls, "OPTIONS", ())],
                    "devices_note": getattr(cls, "DEVICES_NOTE", ""), "error": None})
    return out
