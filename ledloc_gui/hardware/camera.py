"""The Camera interface every camera plugin implements."""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Frame:
    """One image from a camera.

    ``image`` is row-major (H, W) grey or (H, W, 3) colour, uint8 or uint16.
    ``timestamp`` is seconds on the camera's clock; ``offset`` is the sensor pixel of
    ``image[0, 0]`` (non-zero when the camera delivers a region of interest), so a pixel
    (x, y) of the image is (x + offset[0], y + offset[1]) on the sensor; ``meta`` may
    carry device extras (the simulator puts its truth there). ``host_time_s`` is when the frame
    was exposed on the host's ``time.monotonic()`` clock, the clock the stage's position
    readouts are stamped on (so it tells where the table was for this frame): a camera that
    knows it sets it, otherwise the grabber stamps the frame's arrival.
    """

    image: np.ndarray
    timestamp: float
    exposure_ms: float
    gain: float = 1.0
    index: int = 0
    meta: dict[str, Any] = field(default_factory=dict)
    offset: tuple[int, int] = (0, 0)
    host_time_s: float | None = None

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    @property
    def height(self) -> int:
        return int(self.image.shape[0])


class Camera(abc.ABC):
    """A source of frames. Open before grabbing; close releases the device."""

    #: name shown to people (plugin name plus device)
    name: str = "camera"
    #: its frames show the table as it is when they are taken (recorded images do not move
    #: when the table does)
    sees_table: bool = True

    @abc.abstractmethod
    def open(self) -> None: ...

    @abc.abstractmethod
    def close(self) -> None: ...

    @property
    @abc.abstractmethod
    def is_open(self) -> bool: ...

    @abc.abstractmethod
    def grab(self) -> Frame:
        """Return the next frame; raises CameraError (or a subclass of DeviceError)."""

    @property
    @abc.abstractmethod
    def sensor_size(self) -> tuple[int, int]:
        """(width, height) in pixels."""

    def settings(self) -> dict[str, Any]:
        """Current adjustable settings, e.g. {"exposure_ms": 5.0, "gain": 1.0}."""
        return {}

    def set(self, name: str, value: Any) -> None:
        """Change one setting; raises KeyError for a setting this camera lacks."""
        raise KeyError(f"this camera has no setting {name!r}")

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc):
        self.close()
