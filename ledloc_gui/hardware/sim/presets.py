"""Named configurations of the simulated station."""

from __future__ import annotations

from dataclasses import dataclass, replace

from .optics import CameraParams
from .table import TableParams
from .wafer import CHIP_TYPES, WaferSpec


@dataclass(frozen=True)
class StationConfig:
    camera: CameraParams
    table: TableParams
    wafer: WaferSpec
    description: str = ""

    def with_(self, **kw) -> "StationConfig":
        return replace(self, **kw)


PRESETS: dict[str, StationConfig] = {
    # no noise, no tilt, no defects: for checking the mathematics
    "ideal": StationConfig(
        camera=CameraParams(alpha_deg=0.0, beta_deg=0.0, gamma_deg=0.0, blur_px=0.8, read_noise=0.0,
                            electrons_per_level=0.0, k1=0.0),
        table=TableParams(repeatability_um=0.0, ringing_um=0.0, encoder_resolution_um=0.0),
        wafer=WaferSpec(rotation_deg=0.0, deformation_um=0.0, rotation_jitter_deg=0.0, position_jitter_um=0.0,
                        missing_fraction=0.0, notched_fraction=0.0, dust_per_mm2=0.0),
        description="no noise, no tilt, no defects"),
    # a good modern station: telecentric lens, small mount rotation, ±1 µm table
    "default": StationConfig(
        camera=CameraParams(alpha_deg=0.8, beta_deg=0.05, gamma_deg=0.05, blur_px=0.9, read_noise=1.0,
                            electrons_per_level=50.0, k1=-2e-4, lighting_gradient=(0.03, -0.02),
                            vibration_um=0.1),
        table=TableParams(repeatability_um=0.3, accuracy_um=0.5),
        wafer=WaferSpec(),
        description="a good modern station: telecentric lens, linear-encoder table (±0.5 µm)"),
    # the paper's station (section 5): 6 µm/px, alpha 2.78°, beta 0.18°, gamma 0.60°, ±2 µm table,
    # an entocentric zoom lens and about 0.5 px image repeatability
    "paper": StationConfig(
        camera=CameraParams(scale_um_per_px=6.0, alpha_deg=2.78, beta_deg=0.18, gamma_deg=0.60,
                            telecentric=False, working_distance_um=50_000.0, blur_px=1.4,
                            background=60.0, chip_level=130.0, pad_level=190.0, read_noise=4.0,
                            electrons_per_level=20.0, k1=-5e-4, lighting_gradient=(0.08, 0.05),
                            vignetting=0.05, vibration_um=1.0),
        table=TableParams(repeatability_um=1.0, accuracy_um=2.0, backlash_um=0.5),
        wafer=WaferSpec(rotation_deg=0.8, deformation_um=25.0, rotation_jitter_deg=0.5, dust_per_mm2=1.0),
        description="the paper's station: alpha 2.78°, beta 0.18°, gamma 0.60°, 6 µm/px, ±2 µm table"),
}


def preset(name: str) -> StationConfig:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of: {', '.join(PRESETS)}") from None


def with_chip(cfg: StationConfig, chip: str) -> StationConfig:
    if chip not in CHIP_TYPES:
        raise ValueError(f"unknown chip type {chip!r}; choose one of: {', '.join(CHIP_TYPES)}")
    return cfg.with_(wafer=cfg.wafer.with_(chip=CHIP_TYPES[chip]))
