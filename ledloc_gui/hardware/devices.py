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
    # the plugins actually in use ('sim' where one fell back): what the hardware dialog shows
    camera_plugin: str = "sim"
    stage_plugin: str = "sim"
    fell_back: tuple[str, ...] = ()            # "camera", "stage": the plugin asked for failed to open

    @property
    def simulated(self) -> bool:
        return self.station is not None

    def close(self) -> None:
        for dev, stop in ((self.stage, "close"), (self.camera, "close")):
            try:
                getattr(dev, stop)()
            except Exception:  # closing must never stop the other device from closing
                pass


def open_camera(name: str, options: dict[str, Any] | None, station: SimStation | None,
                render_mode: str = "fast", fallback: bool = True) -> registry.OpenResult:
    """The camera plugin name with its options; the simulated one sees the station, and stands
    in for a camera that fails (when there is a station to show and fallback is on)."""
    sim = {"station": station, "mode": render_mode} if station is not None else None
    return registry.open_device("camera", name, sim if name == "sim" else options, sim, fallback)


def open_devices(camera: str = "sim", stage: str = "sim", camera_options: dict[str, Any] | None = None,
                 stage_options: dict[str, Any] | None = None, preset: str = "default", seed: int = 0,
                 clock: Clock | None = None, render_mode: str = "fast", chip: str | None = None,
                 fallback: bool = True) -> Devices:
    """Open both devices; a device that fails is reported and replaced by the simulator
    (fallback=False: a device that fails raises PluginError, and nothing is left open).

    The simulated camera and stage share one simulated station, so the camera sees
    where the simulated table really is. chip: the simulated wafer's chip type (default:
    the preset's)."""
    if chip is None:
        station = SimStation(preset, seed=seed, clock=clock)
    else:
        from .sim.presets import preset as preset_config, with_chip

        station = SimStation(with_chip(preset_config(preset), chip), seed=seed, clock=clock, preset_name=preset)
    before = set_shared_station(station)
    sim_stage = {"station": station}
    try:
        cam = open_camera(camera, camera_options, station, render_mode, fallback)
    except Exception:
        set_shared_station(before)       # a choice refused leaves the station the window has
        raise
    if stage == "sim":
        stg = _simulated_controller(station)
    else:
        try:
            stg = registry.open_device("stage", stage, stage_options, sim_stage, fallback)
        except Exception:
            Devices(cam.device, None).close()       # the camera opened: it must not stay held
            set_shared_station(before)
            raise
    uses_sim = cam.name == "sim" or stg.name == "sim"
    fell = tuple(kind for kind, r in (("camera", cam), ("stage", stg)) if r.fell_back)
    return Devices(cam.device, stg.device, station if uses_sim else None, cam.messages + stg.messages,
                   cam.name, stg.name, fell)


def _simulated_controller(station: SimStation) -> registry.OpenResult:
    """The simulated table behind our simulated GRBL controller, driven by the real GRBL
    driver over a pyserial URL, so the station runs the same code as on hardware."""
    try:
        from .grbl.driver import GrblStage
        from .sim.protocol_simgrbl import url_for

        dev = GrblStage(url_for(station))
        dev.connect()
        return registry.OpenResult(dev, "sim")
    except Exception as exc:   # fall back to the table without the serial layer, and say so
        from .sim.stage import SimStage

        dev = SimStage(station)
        dev.connect()
        return registry.OpenResult(dev, "sim", True, [f"The simulated GRBL controller did not start ({exc}); "
                                                      "using the simulated table directly."])
