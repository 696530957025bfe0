"""Opening the station's camera and stage: the chosen plugins, or the simulated station."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from . import registry
from .camera import Camera
from .stage import Stage
from .sim.clock import Clock
from .sim.station import SimStation, set_shared_station


@dataclass
class Devices:
    camera: Camera
    stage: Stage
    station: SimStation | None = None          # set when any device is simulated
    messages: list[str] = field(default_factory=list)

    @property
    def simulated(self) -> bool:
        return self.station is not None

    def close(self) -> None:
        for dev, stop in ((self.stage, "close"), (self.camera, "close")):
            try:
                getattr(dev, stop)()
            except Exception:  # closing must never stop the other device from closing
                pass


def open_devices(camera: str = "sim", stage: str = "sim", camera_options: dict[str, Any] | None = None,
                 stage_options: dict[str, Any] | None = None, preset: str = "default", seed: int = 0,
                 clock: Clock | None = None, render_mode: str = "fast") -> Devices:
    """Open both devices; a device that fails is reported and replaced by the simulator.

    The simulated camera and stage share one simulated station, so the camera sees
    where the simulated table really is."""
    station = SimStation(preset, seed=seed, clock=clock)
    set_shared_station(station)
    sim_cam = {"station": station, "mode": render_mode}
    sim_stage = {"station": station}
    cam = registry.open_device("camera", camera, sim_cam if camera == "sim" else camera_options, sim_cam)
    stg = registry.open_device("stage", stage, sim_stage if stage == "sim" else stage_options, sim_stage)
    uses_sim = cam.name == "sim" or stg.name == "sim"
    return Devices(cam.device, stg.device, station if uses_sim else None, cam.messages + stg.messages)
