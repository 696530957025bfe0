"""Camera geometry of the simulated station: how a point on the wafer lands on the sensor.

World frame: x, y are table axes in µm on the wafer plane, z points from the camera
down into the wafer. The camera's rotation relative to the table is
R = Rz(alpha) · Ry(beta) · Rx(gamma), and its optical axis passes through the point of
the wafer that sits on the localization point (the image centre). With only alpha,
a world offset d maps to pixels as (u, v) = R(-alpha) d / s, i.e. d = R(alpha) s (u, v):
the convention of DESIGN.md section 2.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np


@dataclass(frozen=True)
class CameraParams:
    width: int = 1280
    height: int = 1024
    scale_um_per_px: float = 10.0
    alpha_deg: float = 0.8
    beta_deg: float = 0.05
    gamma_deg: float = 0.05
    telecentric: bool = True
    working_distance_um: float = 110_000.0   # entocentric lens only
    k1: float = 0.0                          # radial distortion, r normalised to the half-diagonal
    blur_px: float = 0.9                     # Gaussian PSF σ
    background: float = 50.0                 # grey levels at nominal exposure and gain 1
    chip_level: float = 150.0
    pad_level: float = 210.0
    lighting_gradient: tuple[float, float] = (0.0, 0.0)   # relative change across the full width / height
    vignetting: float = 0.0                  # relative fall-off at the corners
    read_noise: float = 1.0                  # grey levels σ
    electrons_per_level: float = 50.0        # shot noise: 0 turns it off
    exposure_ms: float = 5.0
    nominal_exposure_ms: float = 5.0
    gain: float = 1.0
    bit_depth: int = 8
    vibration_um: float = 0.0                # frame-to-frame image motion σ
    frame_rate: float = 60.0

    def with_(self, **kw) -> "CameraParams":
        return replace(self, **kw)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["lighting_gradient"] = list(self.lighting_gradient)
        return d

    @property
    def centre(self) -> np.ndarray:
        """The localization point: the image centre in pixel coordinates."""
        return np.array([(self.width - 1) / 2, (self.height - 1) / 2])

    @property
    def noise_sigma(self) -> float:
        """Approximate σ of the grey level at the chip level (read + shot + quantisation)."""
        shot = self.chip_level / self.electrons_per_level if self.electrons_per_level > 0 else 0.0
        return float(np.sqrt(self.read_noise ** 2 + shot * self.gain + 1 / 12))


def _rot(params: CameraParams) -> np.ndarray:
    a, b, g = np.deg2rad([params.alpha_deg, params.beta_deg, params.gamma_deg])
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(g), -np.sin(g)], [0, np.sin(g), np.cos(g)]])
    return Rz @ Ry @ Rx


class Projector:
    """World offset from the point under the localization point (µm) → pixel coordinates."""

    def __init__(self, params: CameraParams):
        self.p = params
        self._Rt = _rot(params).T
        self._c = params.centre
        self._rnorm2 = (params.width / 2) ** 2 + (params.height / 2) ** 2

    def project(self, d: np.ndarray) -> np.ndarray:
        d = np.atleast_2d(np.asarray(d, float))
        pc = d @ self._Rt[:, :2].T          # R^T (x, y, 0)
        s = self.p.scale_um_per_px
        if self.p.telecentric:
            uv = pc[:, :2] / s
        else:
            D = self.p.working_distance_um
            uv = pc[:, :2] * (D / s) / (D + pc[:, 2:3])
        if self.p.k1:
            r2 = np.einsum("ij,ij->i", uv, uv) / self._rnorm2
            uv = uv * (1 + self.p.k1 * r2)[:, None]
        return uv + self._c

    def jacobian(self, d: np.ndarray, h: float = 0.5) -> np.ndarray:
        """(N, 2, 2) d(pixel)/d(world) by central differences (the map is smooth)."""
        d = np.atleast_2d(np.asarray(d, float))
        J = np.empty((len(d), 2, 2))
        for k in range(2):
            e = np.zeros(2)
            e[k] = h
            J[:, :, k] = (self.project(d + e) - self.project(d - e)) / (2 * h)
        return J

    def unproject(self, px: np.ndarray, iters: int = 8) -> np.ndarray:
        """Pixel coordinates → world offset (µm), by Newton's method from the nominal map."""
        px = np.atleast_2d(np.asarray(px, float))
        a = np.deg2rad(self.p.alpha_deg)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        d = (px - self._c) @ R.T * self.p.scale_um_per_px
        for _ in range(iters):
            r = self.project(d) - px
            if np.max(np.abs(r)) < 1e-10:
                break
            J = self.jacobian(d)
            d = d - np.linalg.solve(J, r[:, :, None])[:, :, 0]
        return d

    def field_radius_um(self) -> float:
        """A radius around the view centre that surely covers the whole sensor."""
        half_diag = np.sqrt(self._rnorm2)
        return float(half_diag * self.p.scale_um_per_px * 1.2 + 50.0)
