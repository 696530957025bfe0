"""A simulated wafer: chips of a recipe on a pitch, as they really lie on the membrane.

Positions are in table coordinates (µm): a chip at wafer position c is on the
localization point when the table is at c. The membrane is stretched unevenly, so the
chips sit off the ideal grid by a smooth field; that is why positioning must look rather
than count pitches.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


@dataclass(frozen=True)
class ChipType:
    """Geometry of one chip type (sizes in µm)."""

    name: str
    width_um: float
    height_um: float
    pitch_x_um: float
    pitch_y_um: float


CHIP_TYPES: dict[str, ChipType] = {
    "25mil": ChipType("25mil", 635.0, 550.0, 760.0, 680.0),
    "35mil": ChipType("35mil", 889.0, 760.0, 1020.0, 890.0),
}


@dataclass(frozen=True)
class WaferSpec:
    chip: ChipType = CHIP_TYPES["25mil"]
    diameter_um: float = 50_000.0
    centre_um: tuple[float, float] = (150_000.0, 150_000.0)
    rotation_deg: float = 0.3             # how the wafer happens to lie on the table
    deformation_um: float = 15.0          # amplitude of the membrane stretch field
    deformation_wavelength_um: float = 30_000.0
    rotation_jitter_deg: float = 0.3      # per-chip rotation spread (σ)
    position_jitter_um: float = 3.0       # per-chip placement spread (σ)
    missing_fraction: float = 0.02
    notched_fraction: float = 0.03        # chipped edges
    notch_depth_um: tuple[float, float] = (5.0, 25.0)
    dust_per_mm2: float = 0.3
    pads: bool = True

    def with_(self, **kw) -> "WaferSpec":
        return replace(self, **kw)


@dataclass
class Wafer:
    """All chips of one wafer as arrays (one row per chip)."""

    spec: WaferSpec
    seed: int
    pos: np.ndarray              # (N, 2) chip centre, table coordinates µm
    angle_rad: np.ndarray        # (N,) chip rotation in the table frame
    row: np.ndarray              # (N,) grid row
    col: np.ndarray              # (N,) grid column
    missing: np.ndarray          # (N,) bool
    notch: np.ndarray            # (N, 4): side (0..3, -1 none), offset along side (-0.5..0.5), depth µm, width µm
    dust: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # (M, 4): x, y, radius µm, strength (-1..1)

    @property
    def size(self) -> tuple[float, float]:
        return self.spec.chip.width_um, self.spec.chip.height_um

    def ideal_position(self, row: int, col: int) -> np.ndarray:
        """Where the chip would sit on an undeformed membrane (what counting pitches predicts)."""
        return _grid_to_table(self.spec, np.array([[col, row]], float))[0]

    def chips_near(self, centre: np.ndarray, radius_um: float) -> np.ndarray:
        """Indices of present chips whose centre lies within radius of centre."""
        d = self.pos - np.asarray(centre, float)
        return np.flatnonzero((np.einsum("ij,ij->i", d, d) <= radius_um ** 2) & ~self.missing)

    def dust_near(self, centre: np.ndarray, radius_um: float) -> np.ndarray:
        d = self.dust[:, :2] - np.asarray(centre, float)
        return np.flatnonzero(np.einsum("ij,ij->i", d, d) <= radius_um ** 2)


def _grid_to_table(spec: WaferSpec, colrow: np.ndarray) -> np.ndarray:
    c = spec.chip
    local = colrow * np.array([c.pitch_x_um, c.pitch_y_um])
    th = np.deg2rad(spec.rotation_deg)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    return local @ R.T + np.asarray(spec.centre_um, float)


def make_wafer(spec: WaferSpec, seed: int) -> Wafer:
    """Lay out a wafer deterministically for a seed."""
    rng = np.random.default_rng(seed)
    c = spec.chip
    r = spec.diameter_um / 2
    nx = int(r // c.pitch_x_um)
    ny = int(r // c.pitch_y_um)
    cols, rows = np.meshgrid(np.arange(-nx, nx + 1), np.arange(-ny, ny + 1))
    colrow = np.stack([cols.ravel(), rows.ravel()], 1).astype(float)
    local = colrow * np.array([c.pitch_x_um, c.pitch_y_um])
    inside = np.hypot(np.abs(local[:, 0]) + c.pitch_x_um / 2, np.abs(local[:, 1]) + c.pitch_y_um / 2) <= r
    colrow = colrow[inside]
    n = len(colrow)
    pos = _grid_to_table(spec, colrow)

    # smooth membrane stretch: a few long waves with random phases and directions
    rel = pos - np.asarray(spec.centre_um, float)
    disp = np.zeros_like(pos)
    if spec.deformation_um > 0:
        for _ in range(3):
            k = rng.normal(size=2)
            k *= 2 * np.pi / (spec.deformation_wavelength_um * np.hypot(*k))
            amp = rng.normal(size=2) * spec.deformation_um / np.sqrt(3)
            disp += np.outer(np.sin(rel @ k + rng.uniform(0, 2 * np.pi)), amp)
    pos = pos + disp + rng.normal(0, spec.position_jitter_um, (n, 2)) * (spec.position_jitter_um > 0)

    angle = np.deg2rad(spec.rotation_deg + rng.normal(0, spec.rotation_jitter_deg, n) * (spec.rotation_jitter_deg > 0))
    missing = rng.random(n) < spec.missing_fraction
    notch = np.full((n, 4), 0.0)
    notch[:, 0] = -1
    bad = rng.random(n) < spec.notched_fraction
    k = int(bad.sum())
    if k:
        notch[bad, 0] = rng.integers(0, 4, k)
        notch[bad, 1] = rng.uniform(-0.35, 0.35, k)
        notch[bad, 2] = rng.uniform(*spec.notch_depth_um, k)
        notch[bad, 3] = rng.uniform(0.08, 0.2, k) * min(c.width_um, c.height_um)

    m = int(rng.poisson(spec.dust_per_mm2 * np.pi * (r / 1000) ** 2)) if spec.dust_per_mm2 > 0 else 0
    rho = r * np.sqrt(rng.random(m))
    phi = rng.uniform(0, 2 * np.pi, m)
    dust = np.stack([spec.centre_um[0] + rho * np.cos(phi), spec.centre_um[1] + rho * np.sin(phi),
                     rng.uniform(3, 12, m), rng.choice([-1.0, 1.0], m) * rng.uniform(0.3, 0.9, m)], 1) \
        if m else np.zeros((0, 4))
    return Wafer(spec, seed, pos, angle, colrow[:, 1].astype(int), colrow[:, 0].astype(int), missing, notch, dust)
