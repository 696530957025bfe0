"""A headless Station on a simulated station with an instant clock, for integration tests."""

from __future__ import annotations

from ledloc_gui.core.recipes import SHIPPED, ProfileStore
from ledloc_gui.core.results import ResultsStore
from ledloc_gui.core.station.station import Station
from ledloc_gui.hardware.sim.camera import SimCamera
from ledloc_gui.hardware.sim.clock import VirtualClock
from ledloc_gui.hardware.sim.presets import preset, with_chip
from ledloc_gui.hardware.sim.stage import SimStage
from ledloc_gui.hardware.sim.station import SimStation


def make_station(tmp_path, preset_name="default", seed=3, width=800, height=640, chip="25mil", **camera):
    cfg = with_chip(preset(preset_name), chip)
    cfg = cfg.with_(camera=cfg.camera.with_(width=width, height=height, **camera))
    sim = SimStation(cfg, seed=seed, clock=VirtualClock(), preset_name=preset_name)
    cam = SimCamera(sim, mode="accurate")
    cam.open()
    stage = SimStage(sim)
    stage.connect()
    recipe = SHIPPED[chip].with_(nominal_scale_um_per_px=cfg.camera.scale_um_per_px,
                                    table_accuracy_um=cfg.table.accuracy_um)
    wd = None if cfg.camera.telecentric else cfg.camera.working_distance_um
    st = Station(cam, stage, sim.clock, recipe, ProfileStore(chip, tmp_path / "profiles"),
                 ResultsStore(tmp_path / "results.sqlite"), working_distance_um=wd)
    return st, sim
