"""The simulated camera plugin: frames rendered from the simulated station."""

from __future__ import annotations

from typing import Any

from ..camera import Camera, Frame
from ..errors import CameraError
from .clock import RealClock
from .station import MODES, SimStation, shared_station


class SimCamera(Camera):
    """A camera on a SimStation. Delivers at most ``frame_rate`` frames per second of the
    station's clock, each rendered at the table's true position when it is grabbed."""

    def __init__(self, station: SimStation | None = None, mode: str = "fast",
                 preset: str = "default", seed: int = 0):
        if mode not in MODES:
            raise ValueError(f"unknown render mode {mode!r}; choose one of: {', '.join(MODES)}")
        self._station = station
        self._preset, self._seed = preset, seed
        self.mode = mode
        self._open = False
        self._next_t = 0.0
        self._index = 0
        self.roi: tuple[int, int, int, int] | None = None
        self.name = "simulated camera"

    @property
    def station(self) -> SimStation:
        if self._station is None:
            self._station = shared_station(self._preset, self._seed)
        return self._station

    def open(self) -> None:
        self._open = True
        self._next_t = self.station.clock.now()

    def close(self) -> None:
        self._open = False

    @property
    def is_open(self) -> bool:
        return self._open

    @property
    def sensor_size(self) -> tuple[int, int]:
        p = self.station.camera
        return p.width, p.height

    def grab(self) -> Frame:
        if not self._open:
            raise CameraError("The simulated camera is not open.", hint="Open it before grabbing.")
        st = self.station
        clock = st.clock
        p = st.camera
        period = 1.0 / p.frame_rate
        # the sensor delivers on its own frame clock: each frame ends its exposure on a slot;
        # a grab waits for the next slot that is at least one exposure away
        now = clock.now()
        slot = max(self._next_t, now + p.exposure_ms / 1000.0)
        if slot > now:
            clock.sleep(slot - now)
        img, truth = st.frame(self.mode, self.roi)
        self._next_t = slot + period
        self._index += 1
        x0, y0 = truth["roi"][:2]
        # on wall time the exposure's moment is known exactly; on a virtual clock it is no host time
        host_t = truth["time_s"] if isinstance(clock, RealClock) else None
        return Frame(img, truth["time_s"], p.exposure_ms, p.gain, self._index, {"truth": truth}, (x0, y0), host_t)

    def settings(self) -> dict[str, Any]:
        p = self.station.camera
        return {"exposure_ms": p.exposure_ms, "gain": p.gain, "render_mode": self.mode, "roi": self.roi}

    def set(self, name: str, value: Any) -> None:
        if name == "exposure_ms":
            v = float(value)
            if not 0.01 <= v <= 1000:
                raise ValueError("exposure must be between 0.01 and 1000 ms")
            self.station.set_camera(exposure_ms=v)
        elif name == "gain":
            v = float(value)
            if not 0.1 <= v <= 16:
                raise ValueError("gain must be between 0.1 and 16")
            self.station.set_camera(gain=v)
        elif name == "roi":
            # a region of interest (x, y, width, height) in sensor pixels, or None for the whole sensor
            self.roi = None if value is None else self.station.clip_roi(value)
        elif name == "render_mode":
            if value not in MODES:
                raise ValueError(f"render mode must be one of: {', '.join(MODES)}")
            self.mode = value
        else:
            super().set(name, value)
