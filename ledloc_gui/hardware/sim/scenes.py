"""Small scene builders and truth measures for tests and benchmarks of the simulator."""

from __future__ import annotations

import numpy as np

from .clock import VirtualClock
from .optics import CameraParams
from .presets import StationConfig, preset
from .station import SimStation
from .table import TableParams
from .wafer import WaferSpec

DETECTION_SCALE_UM_PER_PX = 10.58      # 25 mil chips (635 x 550 µm) are 60 x 52 px


def single_chip_station(preset_name: str = "ideal", rotation_deg: float = 0.0, seed: int = 0, **camera) -> SimStation:
    """A station whose wafer holds exactly one chip, still and clean (no dust, notch, jitter)."""
    cfg = preset(preset_name)
    cfg = cfg.with_(
        wafer=cfg.wafer.with_(diameter_um=1100.0, rotation_deg=rotation_deg, rotation_jitter_deg=0.0,
                              position_jitter_um=0.0, deformation_um=0.0, dust_per_mm2=0.0,
                              notched_fraction=0.0, missing_fraction=0.0),
        table=cfg.table.with_(repeatability_um=0.0, accuracy_um=0.0, ringing_um=0.0, backlash_um=0.0),
        camera=cfg.camera.with_(vibration_um=0.0, **camera))
    return SimStation(cfg, seed=seed, clock=VirtualClock())


def projected_outline_centre(st: SimStation, view_centre: np.ndarray, chip: int = 0) -> np.ndarray:
    """The analytic image of a chip's centre: where the diagonals of its exactly projected outline cross."""
    W, H = st.wafer.size
    th = st.wafer.angle_rad[chip]
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    corners = np.array([[-W / 2, -H / 2], [W / 2, -H / 2], [W / 2, H / 2], [-W / 2, H / 2]]) @ R.T
    a, b, c, d = st.projector.project(corners + st.wafer.pos[chip] - np.asarray(view_centre, float))
    t = np.linalg.solve(np.array([c - a, b - d]).T, b - a)
    return a + t[0] * (c - a)


def intensity_centroid(img: np.ndarray, background: float) -> np.ndarray:
    """Centroid of the image above the background (exact for a well-sampled symmetric blob)."""
    f = img.astype(float) - background
    ys, xs = np.mgrid[0:f.shape[0], 0:f.shape[1]]
    m = f.sum()
    return np.array([(f * xs).sum() / m, (f * ys).sum() / m])


def random_view_offsets(st: SimStation, n: int, seed: int, fraction: float = 0.35) -> np.ndarray:
    """n table offsets (µm) that put the chip at random sub-pixel places within the field."""
    rng = np.random.default_rng(seed)
    p = st.camera
    half = np.array([p.width, p.height]) * p.scale_um_per_px * fraction
    return rng.uniform(-1, 1, (n, 2)) * half


def detection_station(seed: int = 0, width: int = 1280, height: int = 1024, wafer: dict | None = None,
                      **camera) -> SimStation:
    """A still, untilted station with 60 x 52 px chips, white noise of 2 grey levels at contrast
    100: the reference scene of the detection targets; keywords override camera and wafer."""
    cam = dict(width=width, height=height, scale_um_per_px=DETECTION_SCALE_UM_PER_PX, alpha_deg=0.0,
               beta_deg=0.0, gamma_deg=0.0, k1=0.0, blur_px=0.9, background=50.0, chip_level=150.0,
               read_noise=2.0, electrons_per_level=0.0, vibration_um=0.0)
    cam.update(camera)
    w = dict(rotation_deg=0.0, rotation_jitter_deg=0.3, notched_fraction=0.0, dust_per_mm2=0.0,
             missing_fraction=0.0, deformation_um=0.0)
    w.update(wafer or {})
    cfg = StationConfig(camera=CameraParams(**cam), table=TableParams(repeatability_um=0.0, ringing_um=0.0),
                        wafer=WaferSpec(**w))
    return SimStation(cfg, seed=seed, clock=VirtualClock())
