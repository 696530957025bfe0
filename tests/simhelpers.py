"""Small builders for simulated scenes used by several tests."""

from __future__ import annotations

import numpy as np

from ledloc_gui.hardware.sim.clock import VirtualClock
from ledloc_gui.hardware.sim.presets import preset
from ledloc_gui.hardware.sim.station import SimStation


def single_chip_station(preset_name: str = "ideal", rotation_deg: float = 0.0, seed: int = 0, **camera) -> SimStation:
    """A station whose wafer holds exactly one chip, still and clean."""
    cfg = preset(preset_name)
    cfg = cfg.with_(
        wafer=cfg.wafer.with_(diameter_um=1100.0, rotation_deg=rotation_deg, rotation_jitter_deg=0.0,
                              position_jitter_um=0.0, deformation_um=0.0, dust_per_mm2=0.0,
                              notched_fraction=0.0, missing_fraction=0.0),
        table=cfg.table.with_(repeatability_um=0.0, ringing_um=0.0),
        camera=cfg.camera.with_(vibration_um=0.0, **camera))
    return SimStation(cfg, seed=seed, clock=VirtualClock())


def projected_outline_centre(st: SimStation, view_centre: np.ndarray, chip: int = 0) -> np.ndarray:
    """The analytic image of the chip centre: where the diagonals of its projected outline cross."""
    W, H = st.wafer.size
    th = st.wafer.angle_rad[chip]
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    corners = np.array([[-W / 2, -H / 2], [W / 2, -H / 2], [W / 2, H / 2], [-W / 2, H / 2]]) @ R.T
    a, b, c, d = st.projector.project(corners + st.wafer.pos[chip] - view_centre)
    t = np.linalg.solve(np.array([c - a, b - d]).T, b - a)
    return a + t[0] * (c - a)


def intensity_centroid(img: np.ndarray, background: float) -> np.ndarray:
    f = img.astype(float) - background
    ys, xs = np.mgrid[0:f.shape[0], 0:f.shape[1]]
    m = f.sum()
    return np.array([(f * xs).sum() / m, (f * ys).sum() / m])


class FailingCamera:
    """A camera plugin whose device cannot be opened (for the fallback tests)."""

    def __init__(self, **options):
        self.options = options

    def open(self):
        from ledloc_gui.hardware.errors import DeviceNotFound

        raise DeviceNotFound("camera 3 is not connected")
