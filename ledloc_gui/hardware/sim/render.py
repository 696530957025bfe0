"""Rendering simulated frames from a chip layout.

Accurate mode: each chip is a rectangle blurred by a Gaussian PSF and integrated over the
pixel (approximated by adding the pixel's 1/12 variance to the PSF). A rectangle under an
isotropic Gaussian is separable in its own axes, so its image is a product of two
differences of normal CDFs: exact, and symmetric about the true centre, so it carries no
centre bias. Fast mode: anti-aliased polygons, one Gaussian blur and a noise bank, for
live view at video rate.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.special import ndtr

from .layout import ChipLayout
from .optics import CameraParams

DUST_CONTRAST = 80.0   # grey levels of a full-strength speck


def _box(x: np.ndarray, x0, x1, sigma: float) -> np.ndarray:
    """Blurred indicator of the interval [x0, x1]."""
    return ndtr((x1 - x) / sigma) - ndtr((x0 - x) / sigma)


def _centred_box(x: np.ndarray, a: float, sigma: float) -> np.ndarray:
    """Blurred indicator of [-a, a]. It is even in x, and for a > 8σ the far edge adds less
    than 1e-15, so one CDF per pixel is exact to float precision."""
    if a > 8 * sigma:
        return ndtr((a - np.abs(x)) / sigma)
    return _box(x, -a, a, sigma)


def _window(cx: float, cy: float, r: float, W: int, H: int):
    x0, x1 = max(int(np.floor(cx - r)), 0), min(int(np.ceil(cx + r)) + 1, W)
    y0, y1 = max(int(np.floor(cy - r)), 0), min(int(np.ceil(cy + r)) + 1, H)
    return x0, x1, y0, y1


def scene_accurate(layout: ChipLayout, dust: np.ndarray, p: CameraParams, pads: bool = True,
                   shape: tuple[int, int] | None = None) -> np.ndarray:
    """Noise-free scene in grey levels (float64), before lighting; ``shape`` (H, W) for a region."""
    H, W = shape if shape is not None else (p.height, p.width)
    img = np.full((H, W), p.background, float)
    sig = float(np.sqrt(p.blur_px ** 2 + 1 / 12))
    body = p.chip_level - p.background
    padc = p.pad_level - p.chip_level
    for i in range(len(layout)):
        cx, cy = layout.centre[i]
        a, b, ph = layout.half_w[i], layout.half_h[i], layout.phi[i]
        x0, x1, y0, y1 = _window(cx, cy, np.hypot(a, b) + 4 * sig + 1, W, H)
        if x0 >= x1 or y0 >= y1:
            continue
        X, Y = np.meshgrid(np.arange(x0, x1) - cx, np.arange(y0, y1) - cy)
        c, s = np.cos(ph), np.sin(ph)
        xl, yl = X * c + Y * s, -X * s + Y * c
        chip = _centred_box(xl, a, sig) * _centred_box(yl, b, sig)
        side, off, depth, wn = layout.notch[i]
        if side >= 0:
            chip -= _notch(xl, yl, int(side), off, depth, wn, a, b, sig)
        img[y0:y1, x0:x1] += body * chip
        if pads and padc:
            _add_pads(img, layout, i, padc, sig)
    _add_dust(img, dust, sig)
    return img


def _notch(xl, yl, side, off, depth, wn, a, b, sig):
    """The part of the chip a notch removes: a rectangle on one side, inside the outline."""
    if side in (0, 1):
        yc = off * 2 * b
        xs = (a - depth, a) if side == 0 else (-a, -a + depth)
        return _box(xl, *xs, sig) * _box(yl, yc - wn / 2, yc + wn / 2, sig)
    xc = off * 2 * a
    ys = (b - depth, b) if side == 2 else (-b, -b + depth)
    return _box(xl, xc - wn / 2, xc + wn / 2, sig) * _box(yl, *ys, sig)


def _add_pads(img: np.ndarray, layout: ChipLayout, i: int, level: float, sig: float) -> None:
    """The P pad (a disc) and the N pad (a square), each in its own small window."""
    H, W = img.shape
    px, py, pr = layout.p_pad[i]
    x0, x1, y0, y1 = _window(px, py, pr + 4 * sig + 1, W, H)
    if x0 < x1 and y0 < y1:
        X, Y = np.meshgrid(np.arange(x0, x1) - px, np.arange(y0, y1) - py)
        img[y0:y1, x0:x1] += level * ndtr((pr - np.hypot(X, Y)) / sig)
    q = layout.n_pad[i]
    nx, ny = q.mean(0)
    h = np.hypot(*(q[1] - q[0])) / 2
    x0, x1, y0, y1 = _window(nx, ny, h * 1.5 + 4 * sig + 1, W, H)
    if x0 < x1 and y0 < y1:
        X, Y = np.meshgrid(np.arange(x0, x1) - nx, np.arange(y0, y1) - ny)
        c, s = np.cos(layout.phi[i]), np.sin(layout.phi[i])
        img[y0:y1, x0:x1] += level * _box(X * c + Y * s, -h, h, sig) * _box(-X * s + Y * c, -h, h, sig)


def _add_dust(img: np.ndarray, dust: np.ndarray, sig: float) -> None:
    H, W = img.shape
    for x, y, r, k in dust:
        x0, x1, y0, y1 = _window(x, y, r + 4 * sig + 1, W, H)
        if x0 >= x1 or y0 >= y1:
            continue
        X, Y = np.meshgrid(np.arange(x0, x1) - x, np.arange(y0, y1) - y)
        img[y0:y1, x0:x1] += k * DUST_CONTRAST * ndtr((r - np.hypot(X, Y)) / sig)


def lighting_field(p: CameraParams) -> np.ndarray:
    """Relative illumination (H, W) float32: gradient and vignetting."""
    gx, gy = p.lighting_gradient
    x = (np.arange(p.width, dtype=np.float32) - (p.width - 1) / 2) / p.width
    y = (np.arange(p.height, dtype=np.float32) - (p.height - 1) / 2) / p.height
    f = 1 + gx * x[None, :] + gy * y[:, None]
    if p.vignetting:
        r2 = (x[None, :] ** 2 + y[:, None] ** 2) / 0.5
        f = f * (1 - p.vignetting * r2)
    return np.broadcast_to(f, (p.height, p.width)).astype(np.float32)


def expose(scene: np.ndarray, p: CameraParams, rng: np.random.Generator, light: np.ndarray | None = None) -> np.ndarray:
    """Lighting, exposure, shot and read noise, gain and quantisation → uint8 or uint16."""
    sig = scene * (p.exposure_ms / p.nominal_exposure_ms)
    if light is not None:
        sig = sig * light
    if p.electrons_per_level > 0:
        # shot noise: Poisson in electrons; at thousands of electrons a Gaussian of the same
        # variance is indistinguishable and several times cheaper
        sig = sig + np.sqrt(np.maximum(sig, 0) / p.electrons_per_level) * rng.standard_normal(sig.shape)
    out = sig * p.gain
    if p.read_noise > 0:
        out = out + rng.normal(0.0, p.read_noise, out.shape)
    full = 255 if p.bit_depth == 8 else 65535
    if p.bit_depth != 8:
        out = out * 256.0
    out = np.clip(np.rint(out), 0, full)
    return out.astype(np.uint8 if p.bit_depth == 8 else np.uint16)


class FastRenderer:
    """Video-rate approximation for the live view (not for measurements)."""

    SHIFT = 4  # 1/16 px vertex precision

    def __init__(self, p: CameraParams, seed: int = 0):
        self.p = p
        self.light = lighting_field(p) * np.float32(p.exposure_ms / p.nominal_exposure_ms * p.gain)
        rng = np.random.default_rng(seed)
        m = 32
        self._bank = rng.normal(0.0, p.noise_sigma if (p.read_noise or p.electrons_per_level) else 0.0,
                                (p.height + 2 * m, p.width + 2 * m)).astype(np.float32)
        self._m = m
        self._rng = rng
        self._canvas = np.empty((p.height, p.width), np.uint8)
        self._f = np.empty((p.height, p.width), np.float32)

    def render(self, layout: ChipLayout, dust: np.ndarray, pads: bool = True) -> np.ndarray:
        p, c = self.p, self._canvas
        c[:] = int(round(p.background))
        k = 1 << self.SHIFT
        if len(layout):
            polys = [np.rint(q * k).astype(np.int32) for q in layout.corners]
            cv2.fillPoly(c, polys, int(round(p.chip_level)), cv2.LINE_AA, self.SHIFT)
            if pads:
                cv2.fillPoly(c, [np.rint(q * k).astype(np.int32) for q in layout.n_pad],
                             int(round(p.pad_level)), cv2.LINE_AA, self.SHIFT)
                for x, y, r in layout.p_pad:
                    cv2.circle(c, (int(x * k), int(y * k)), int(r * k), int(round(p.pad_level)),
                               -1, cv2.LINE_AA, self.SHIFT)
        for x, y, r, s in dust:
            lvl = int(np.clip(p.background + s * DUST_CONTRAST, 0, 255))
            cv2.circle(c, (int(x * k), int(y * k)), max(int(r * k), k), lvl, -1, cv2.LINE_AA, self.SHIFT)
        if p.blur_px > 0.3:
            cv2.GaussianBlur(c, (0, 0), p.blur_px, dst=c)
        f = self._f
        np.multiply(c, self.light, out=f, casting="unsafe")
        m = self._m
        ox, oy = self._rng.integers(0, 2 * m, 2)
        cv2.add(f, self._bank[oy:oy + p.height, ox:ox + p.width], dst=f)
        if p.bit_depth == 8:
            return cv2.convertScaleAbs(f)
        return np.clip(f * 256, 0, 65535).astype(np.uint16)
