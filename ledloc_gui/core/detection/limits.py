"""The physical limit of chip localization (DESIGN.md section 4): the Cramér–Rao bound.

For a straight edge of contrast A under white noise σ_n and a Gaussian PSF σ_psf, sampled
on the pixel grid, the Fisher information per unit length of edge is A² / (σ_n² w_eff)
with w_eff = 2·√π·√(σ_psf² + 1/12) (the 1/12 is pixel integration). A chip centre is the
mean of two opposite edges, so along the width axis σ_u² = σ_n² w_eff / (2 H A²).
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr


def effective_edge_width(blur_px: float) -> float:
    """w_eff in px: 2·√π·√(σ_psf² + 1/12)."""
    return float(2.0 * np.sqrt(np.pi) * np.sqrt(blur_px ** 2 + 1.0 / 12.0))


def noise_with_quantization(noise_sigma: float, bits: int | None = 8) -> float:
    """σ_n with the 8-bit rounding variance (1/12 grey level²) added."""
    q = 1.0 / 12.0 if bits == 8 else 0.0
    return float(np.sqrt(noise_sigma ** 2 + q))


def crb_centre(width_px: float, height_px: float, contrast: float, noise_sigma: float,
               blur_px: float, angle_deg: float = 0.0, bits: int | None = 8) -> tuple[float, float]:
    """Lower bound (σ_x, σ_y) in px of an unbiased chip-centre estimate, per image axis.

    The width-axis bound comes from the two sides of length height_px and vice versa; a
    rotated chip mixes them. With angle 0: σ_x = (σ_n/A)·√(w_eff/(2H)), σ_y = (σ_n/A)·√(w_eff/(2W)).
    """
    sn = noise_with_quantization(noise_sigma, bits)
    k = (sn / contrast) ** 2 * effective_edge_width(blur_px)
    vu = k / (2.0 * height_px)          # along the chip's width axis
    vv = k / (2.0 * width_px)
    c, s = np.cos(np.deg2rad(angle_deg)), np.sin(np.deg2rad(angle_deg))
    return float(np.sqrt(c * c * vu + s * s * vv)), float(np.sqrt(s * s * vu + c * c * vv))


def crb_angle_deg(width_px: float, height_px: float, contrast: float, noise_sigma: float,
                  blur_px: float, bits: int | None = 8) -> float:
    """Lower bound in degrees of the chip angle from four straight sides sharing one direction:
    each side of length L gives slope information L³/12 per unit of edge variance."""
    sn = noise_with_quantization(noise_sigma, bits)
    v_edge = (sn / contrast) ** 2 * effective_edge_width(blur_px)
    info = 2.0 * (width_px ** 3 + height_px ** 3) / 12.0 / v_edge
    return float(np.rad2deg(1.0 / np.sqrt(info)))


def crb_angle_exact_deg(width_px: float, height_px: float, contrast: float, noise_sigma: float,
                        blur_px: float, angle_deg: float = 0.0, bits: int | None = 8) -> float:
    """Lower bound in degrees of the chip angle for the whole blurred rectangle, corners included.

    crb_angle_deg treats the four sides as straight edges of full length; near a corner the
    two sides' blurred edges overlap and a turn moves them against each other, so the true
    bound is higher (about 8 % for a 60 x 52 px chip at blur 0.9 px). Here the Fisher
    information Σ (∂I/∂θ)² / σ_n² is summed over the pixels of the image model itself, a
    product of two blurred boxes in the chip's axes, averaged over four sub-pixel phases.
    """
    sn = noise_with_quantization(noise_sigma, bits)
    s = float(np.sqrt(blur_px ** 2 + 1.0 / 12.0))
    a, b = 0.5 * width_px, 0.5 * height_px

    def box(x, h):                  # the blurred indicator of [−h, h]
        return ndtr((h - x) / s) - ndtr((-h - x) / s)

    def dbox(x, h):                 # its derivative in x
        return (np.exp(-0.5 * ((-h - x) / s) ** 2) - np.exp(-0.5 * ((h - x) / s) ** 2)) / (s * np.sqrt(2 * np.pi))

    r = int(np.ceil(np.hypot(a, b) + 6 * s)) + 1
    th = np.deg2rad(angle_deg)
    c, si = np.cos(th), np.sin(th)
    grid = np.arange(-r, r + 1, dtype=float)
    info = 0.0
    for ph in ((0.0, 0.0), (0.5, 0.0), (0.0, 0.5), (0.25, 0.75)):
        X, Y = np.meshgrid(grid - ph[0], grid - ph[1])
        xl, yl = X * c + Y * si, -X * si + Y * c
        # ∂xl/∂θ = yl, ∂yl/∂θ = −xl
        d = contrast * (dbox(xl, a) * yl * box(yl, b) - box(xl, a) * dbox(yl, b) * xl)
        info += float(np.sum(d * d)) / (sn * sn) / 4
    return float(np.rad2deg(1.0 / np.sqrt(info)))
