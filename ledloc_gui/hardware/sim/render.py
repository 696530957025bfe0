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

from .layout import N_PAD, P_PAD, ChipLayout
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


def _add_speck(f: np.ndarray, x: float, y: float, r: float, level: np.float32) -> None:
    """A hard-edged disc of dust added to what it lies on, as the accurate scene adds its
    blurred one: a bright speck on a chip is brighter than the chip, not a fixed grey."""
    H, W = f.shape
    rr, xi, yi = max(int(round(r)), 1), int(round(x)), int(round(y))
    x0, x1, y0, y1 = _window(xi, yi, rr, W, H)
    if x0 >= x1 or y0 >= y1:
        return
    disc = np.zeros((y1 - y0, x1 - x0), np.float32)
    cv2.circle(disc, (xi - x0, yi - y0), rr, 1.0, -1, cv2.LINE_8)
    f[y0:y1, x0:x1] += level * disc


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


def _shift(dust: np.ndarray, d: float) -> np.ndarray:
    out = dust.copy()
    out[:, :2] += d
    return out


class FastRenderer:
    """Video-rate rendering for the live view: one accurate chip image (with its pads) made
    once, then placed for every chip by an affine warp (its rotation, size and sub-pixel
    position); notches and dust are drawn on top, noise comes from a precomputed bank."""

    def __init__(self, p: CameraParams, seed: int = 0):
        self.p = p
        self.light = lighting_field(p) * np.float32(p.exposure_ms / p.nominal_exposure_ms * p.gain)
        rng = np.random.default_rng(seed)
        m = 32
        self._bank = rng.normal(0.0, p.noise_sigma if (p.read_noise or p.electrons_per_level) else 0.0,
                                (p.height + 2 * m, p.width + 2 * m)).astype(np.float32)
        self._m = m
        self._rng = rng
        self._f = np.empty((p.height, p.width), np.float32)
        self._template: tuple | None = None

    def _chip_template(self, layout: ChipLayout, pads: bool):
        """An accurate image of one unrotated chip (above the background), centred in its patch."""
        hw, hh = float(np.median(layout.half_w)), float(np.median(layout.half_h))
        t = self._template
        # each chip is scaled to its own size by the warp; re-render only for a new zoom or chip type
        if t is not None and t[0][2] == pads and abs(t[3] / hw - 1) < 0.02 and abs(t[4] / hh - 1) < 0.02:
            return t
        key = (hw, hh, pads)
        sig = float(np.sqrt(self.p.blur_px ** 2 + 1 / 12))
        R = int(np.ceil(np.hypot(hw, hh) + 4 * sig + 2))
        one = ChipLayout(np.zeros(1, int), np.array([[R, R]], float), np.zeros(1), np.array([hw]), np.array([hh]),
                         np.zeros((1, 4, 2)), np.ones(1), np.ones(1, bool), np.array([[-1, 0, 0, 0]], float),
                         np.array([[R + P_PAD[0] * 2 * hw, R + P_PAD[1] * 2 * hh, P_PAD[2] * 2 * min(hw, hh)]]),
                         self._square(R + N_PAD[0] * 2 * hw, R + N_PAD[1] * 2 * hh, N_PAD[2] * 2 * min(hw, hh)))
        t = scene_accurate(one, np.zeros((0, 4)), self.p, pads, (2 * R + 1, 2 * R + 1)) - self.p.background
        self._template = (key, t.astype(np.float32), R, hw, hh)
        return self._template

    @staticmethod
    def _square(x, y, h):
        return np.array([[[x - h, y - h], [x + h, y - h], [x + h, y + h], [x - h, y + h]]], float)

    CACHE_MARGIN = 4            # px rendered around the frame so a small shift brings nothing blank in
    CACHE_MAX_SHIFT = 2.0       # px: a larger move renders afresh

    def render(self, layout: ChipLayout, dust: np.ndarray, pads: bool = True) -> np.ndarray:
        p, f = self.p, self._f
        M = self.CACHE_MARGIN
        shift = self._cached_shift(layout)
        if shift is None:
            scene = self._scene(layout.shifted(M, M), _shift(dust, M), pads)
            self._cache = (layout.index.copy(), layout.centre.copy(), scene)
            shift = np.zeros(2)
        scene = self._cache[2]
        # still table (vibration, creep): the cached scene moved as a whole, exact for a pure shift
        A = np.array([[1.0, 0.0, M - shift[0]], [0.0, 1.0, M - shift[1]]])
        cv2.warpAffine(scene, A, (p.width, p.height), dst=f, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                       borderMode=cv2.BORDER_REPLICATE)
        np.multiply(f, self.light, out=f)
        m = self._m
        ox, oy = self._rng.integers(0, 2 * m, 2)
        cv2.add(f, self._bank[oy:oy + p.height, ox:ox + p.width], dst=f)
        if p.bit_depth == 8:
            return cv2.convertScaleAbs(f)
        return np.clip(f * 256, 0, 65535).astype(np.uint16)

    def _cached_shift(self, layout: ChipLayout) -> np.ndarray | None:
        """How far the view moved since the cached scene, if it moved as a whole and little."""
        c = getattr(self, "_cache", None)
        if c is None or len(c[0]) != len(layout) or not np.array_equal(c[0], layout.index) or not len(layout):
            return None
        d = layout.centre - c[1]
        shift = d.mean(0)
        if np.hypot(*shift) > self.CACHE_MAX_SHIFT or np.abs(d - shift).max() > 1e-3:
            return None
        return shift

    def _scene(self, layout: ChipLayout, dust: np.ndarray, pads: bool) -> np.ndarray:
        """Background plus every chip (template warps), notches and dust, on a canvas with margins."""
        p = self.p
        M = self.CACHE_MARGIN
        H, W = p.height + 2 * M, p.width + 2 * M
        f = np.full((H, W), np.float32(p.background), np.float32)
        if len(layout):
            _, tpl, R, hw0, hh0 = self._chip_template(layout, pads)
            cx, cy = layout.centre[:, 0], layout.centre[:, 1]
            # each chip's region: its outline's bounding box plus the blur's reach
            m = 4 * np.sqrt(p.blur_px ** 2 + 1 / 12) + 2
            X0 = np.maximum(np.floor(layout.corners[..., 0].min(1) - m).astype(int), 0)
            Y0 = np.maximum(np.floor(layout.corners[..., 1].min(1) - m).astype(int), 0)
            X1 = np.minimum(np.ceil(layout.corners[..., 0].max(1) + m).astype(int) + 1, W)
            Y1 = np.minimum(np.ceil(layout.corners[..., 1].max(1) + m).astype(int) + 1, H)
            c, s = np.cos(layout.phi), np.sin(layout.phi)
            kx, ky = layout.half_w / hw0, layout.half_h / hh0
            # forward affine template -> region: rotation times the chip's own size, then the shift
            Ms = np.empty((len(layout), 2, 3))
            Ms[:, 0, 0], Ms[:, 0, 1] = c * kx, -s * ky
            Ms[:, 1, 0], Ms[:, 1, 1] = s * kx, c * ky
            Ms[:, 0, 2] = cx - X0 - (Ms[:, 0, 0] + Ms[:, 0, 1]) * R
            Ms[:, 1, 2] = cy - Y0 - (Ms[:, 1, 0] + Ms[:, 1, 1]) * R
            for i in np.flatnonzero((X0 < X1) & (Y0 < Y1)):
                x0, x1, y0, y1 = X0[i], X1[i], Y0[i], Y1[i]
                roi = f[y0:y1, x0:x1]
                roi += cv2.warpAffine(tpl, Ms[i], (roi.shape[1], roi.shape[0]), flags=cv2.INTER_LINEAR)
            self._notches(layout, f)
        for x, y, r, k in dust:
            _add_speck(f, x, y, r, np.float32(k * DUST_CONTRAST))
        return f

    def _notches(self, layout: ChipLayout, f: np.ndarray) -> None:
        p = self.p
        for i in np.flatnonzero(layout.notch[:, 0] >= 0):
            side, off, depth, wn = layout.notch[i]
            a, b = layout.half_w[i], layout.half_h[i]
            if side in (0, 1):
                xs = (a - depth, a + 1) if side == 0 else (-a - 1, -a + depth)
                ys = (off * 2 * b - wn / 2, off * 2 * b + wn / 2)
            else:
                xs = (off * 2 * a - wn / 2, off * 2 * a + wn / 2)
                ys = (b - depth, b + 1) if side == 2 else (-b - 1, -b + depth)
            c, s = np.cos(layout.phi[i]), np.sin(layout.phi[i])
            q = np.array([[x, y] for x, y in ((xs[0], ys[0]), (xs[1], ys[0]), (xs[1], ys[1]), (xs[0], ys[1]))])
            q = q @ np.array([[c, s], [-s, c]]) + layout.centre[i]
            cv2.fillPoly(f, [np.rint(q).astype(np.int32)], float(p.background), cv2.LINE_8)
