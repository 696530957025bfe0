"""Small scene builders and truth measures for tests and benchmarks of the simulator."""

from __future__ import annotations

import numpy as np

from .clock import VirtualClock
from .presets import preset
from .station import SimStation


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
