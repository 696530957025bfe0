"""Coarse stage: grey conversion, lighting flattening, Otsu segmentation and blob filtering.

It works on a half-resolution copy (4x fewer pixels for the contour pass); the seeds it
returns only need to be good to about a pixel, because the edge stage measures every side
again on the full-resolution image.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .types import PARTIAL, TOUCHING

FLATTEN_MIN_CHIPS = 4      # images narrower than this many chips are segmented without flattening
FLOAT_LEVEL_MAX = 2.0 ** 30  # float images brighter than this are scaled down by a power of two


class ImageError(ValueError):
    """The array is not a grey or colour image we can measure."""


def to_gray(image: np.ndarray) -> np.ndarray:
    """2-D grey array (uint8, uint16 or float32) from grey, BGR or BGRA input."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 3:
        if img.shape[2] not in (3, 4):
            raise ImageError(f"an image with {img.shape[2]} channels is neither grey nor colour")
        if img.dtype not in (np.uint8, np.uint16):
            img = img.astype(np.float32)
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.ndim != 2:
        raise ImageError(f"expected a 2-D grey or 3-D colour image, got shape {img.shape}")
    if img.shape[0] < 8 or img.shape[1] < 8:
        raise ImageError(f"the image is too small ({img.shape[1]} x {img.shape[0]} px)")
    if img.dtype == np.bool_:
        img = img.astype(np.uint8) * 255
    elif img.dtype not in (np.uint8, np.uint16, np.float32):
        img = img.astype(np.float32)
    if img.dtype == np.float32 and not np.isfinite(img).all():
        raise ImageError("the image holds NaN or infinite values")
    if img.dtype == np.float32:
        # float32 edge statistics square the levels: beyond ~1e19 they overflow. A power of two
        # scales exactly (the edges do not move); levels and noise are then in those units
        hi = float(np.abs(img).max(initial=0.0))
        if hi > FLOAT_LEVEL_MAX:
            img = img * np.float32(2.0 ** -np.ceil(np.log2(hi / FLOAT_LEVEL_MAX)))
    return np.ascontiguousarray(img)


def to_8bit(gray: np.ndarray) -> np.ndarray:
    """8-bit copy for segmentation: deeper images are stretched over their own range."""
    if gray.dtype == np.uint8:
        return gray
    lo, hi, _, _ = cv2.minMaxLoc(gray)
    scale = 255.0 / (hi - lo) if hi > lo else 0.0
    return cv2.convertScaleAbs(gray, alpha=scale, beta=-lo * scale)


@dataclass
class Seeds:
    """Blob geometry at full resolution, one row per blob kept (chips, partial and touching)."""

    cx: np.ndarray
    cy: np.ndarray
    theta: np.ndarray        # radians, width axis
    half_w: np.ndarray
    half_h: np.ndarray
    flags: np.ndarray
    chip_size_px: tuple[float, float] | None = None
    threshold: float = float("nan")      # Otsu threshold on the flattened 8-bit half image
    separation: float = 0.0              # Otsu class distance over the pooled class spread
    warnings: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.cx)


_GREY = np.arange(256.0)
_GREY2 = _GREY * _GREY


def _otsu(hist: np.ndarray) -> tuple[int, float, float, float]:
    """Otsu threshold of a 256-bin histogram, with both class means and the pooled spread."""
    h = np.ravel(hist)
    w0 = np.cumsum(h, dtype=np.float64)   # counts are whole numbers: every sum here is exact
    n = float(w0[-1])
    if n <= 0:
        return 0, 0.0, 0.0, 0.0
    m0 = np.cumsum(h * _GREY)
    mt = float(m0[-1])
    d = mt * w0 - m0 * n
    # where a class is empty d is 0 too: those splits score 0, and win only if nothing scores more
    between = d * d / np.maximum(w0 * (n - w0), 1.0)
    t = int(np.argmax(between))
    w0t, m0t = float(w0[t]), float(m0[t])
    w1t = n - w0t
    if w0t <= 0 or w1t <= 0:
        return t, mt / n, mt / n, 0.0
    mu0, mu1 = m0t / w0t, (mt - m0t) / w1t
    var = (float(h @ _GREY2) - w0t * mu0 ** 2 - w1t * mu1 ** 2) / n
    return t, mu0, mu1, float(np.sqrt(max(var, 0.0)))


def _hist(img8: np.ndarray) -> np.ndarray:
    """256-bin histogram of every other pixel of every other row (plenty for a threshold)."""
    H, W = img8.shape
    # the even columns are channel 0 of a two-channel view of the rows: no strided copy
    pairs = img8[:, :W - W % 2].reshape(H, W // 2, 2)[::2]
    hist = cv2.calcHist([pairs], [0], None, [256], [0, 256]).ravel()
    if W % 2:
        hist += np.bincount(img8[::2, -1], minlength=256)
    return hist


def _half(img8: np.ndarray) -> np.ndarray:
    return cv2.resize(img8, ((img8.shape[1] + 1) // 2, (img8.shape[0] + 1) // 2), interpolation=cv2.INTER_AREA)


def _background(img: np.ndarray, chip_px: float) -> np.ndarray:
    """Smooth background of img (chip_px: the chip's size in img's pixels): a morphological
    opening wider than a chip removes the chips, a box blur smooths what is left."""
    k = int(np.ceil(chip_px * 1.3)) | 1
    k = max(3, min(k, 2 * (min(img.shape) // 2) - 1))
    # dark beyond the frame: a chip cut by the frame edge is no wider than a chip from inside,
    # so it must not pass for background (it would be flattened away and cut into a fake blob)
    bg = cv2.morphologyEx(img, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)),
                          borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return cv2.blur(bg, (k, k))


def _spread(img: np.ndarray) -> float:
    lo, hi, _, _ = cv2.minMaxLoc(img)
    return hi - lo


def _min_half(img: np.ndarray) -> np.ndarray:
    """Half-size copy holding the darkest pixel of each 2 x 2 block (an odd last row or
    column left out)."""
    H, W = img.shape
    img = img[:H - H % 2, :W - W % 2]
    rows = cv2.min(img[0::2], img[1::2])
    return np.minimum(rows[:, 0::2], rows[:, 1::2])


def flatten(half: np.ndarray, chip_px: float, tolerance: float = 0.0) -> np.ndarray:
    """Subtract a smooth background, made at quarter resolution (where it is cheap).
    A background that varies by no more than tolerance grey levels is left alone."""
    q = _half(half)
    # Most frames need none, and a look at eighth resolution (a third of the work) tells: the
    # darkest of each 2 x 2 block keeps the streets between chips, so the opening there sees
    # the background the quarter-resolution one sees. Only where a chip still spans 3 px and
    # the frame several windows (a window clamped to a small frame sees mostly the dark
    # beyond it and would call any background even).
    if tolerance > 0 and chip_px >= 24 and min(q.shape) // 2 > 3 * chip_px / 8 * 1.3:
        if _spread(_background(_min_half(q), chip_px / 8)) <= tolerance:
            return half
    bg = _background(q, chip_px / 4)
    if _spread(bg) <= tolerance:
        return half
    # pyrUp: a third of INTER_LINEAR's time for this 2x step, and its smoothing is harmless on
    # a background this smooth
    bg = cv2.pyrUp(bg, dstsize=(half.shape[1], half.shape[0]))
    return cv2.subtract(half, bg)


def _blobs(binary: np.ndarray):
    """The outer boundary of every bright component. Not RETR_EXTERNAL: it drops components
    that lie in a hole of another (chips inside a bright outline, a fixture's edge, a ring of
    chips joined across a frame's tiles), and at the same cost RETR_CCOMP puts every outer
    boundary at its top level and only holes below."""
    cs, hier = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hier is None:
        return ()
    outer = np.flatnonzero(hier[0][:, 3] < 0)
    return cs if len(outer) == len(cs) else tuple(cs[i] for i in outer.tolist())


def _bounding_boxes(contours, lens: np.ndarray | None = None):
    """(x, y, w, h) int arrays of cv2.boundingRect for every contour, in a few array passes
    instead of a call per contour; contours of fewer than 3 points get an empty box."""
    n = len(contours)
    if not n:
        z = np.zeros(0, int)
        return z, z, z, z
    if lens is None:
        lens = np.fromiter(map(len, contours), int, n)
    pts = np.concatenate(contours)           # (points, 1, 2)
    starts = np.cumsum(lens) - lens
    lo = np.minimum.reduceat(pts, starts)[:, 0]
    hi = np.maximum.reduceat(pts, starts)[:, 0]
    wh = np.where((lens >= 3)[:, None], hi - lo + 1, 0)
    return lo[:, 0], lo[:, 1], wh[:, 0], wh[:, 1]


def _areas(contours, lens: np.ndarray) -> np.ndarray:
    """cv2.contourArea of every contour (shoelace sums in integers: exact), in a few array passes."""
    pts = np.concatenate(contours).reshape(-1, 2).astype(np.int64)
    x, y = pts[:, 0], pts[:, 1]
    ends = np.cumsum(lens)
    starts, last = ends - lens, ends - 1
    run = np.concatenate([[0], np.cumsum(x[:-1] * y[1:] - x[1:] * y[:-1])])
    # the terms inside each contour, plus the one that closes it (last point to first)
    twice = run[last] - run[starts] + x[last] * y[starts] - x[starts] * y[last]
    return np.abs(twice) / 2.0


def _boxes(contours):
    """(point counts, x, y, w, h) of every contour: what the blob filters read of them."""
    lens = np.fromiter(map(len, contours), int, len(contours))
    return (lens,) + _bounding_boxes(contours, lens)


def _estimate_size(contours, shape, boxes=None) -> tuple[float, float] | None:
    """Typical blob size (full-res px) from the biggest blobs clear of the border (boxes: their
    _boxes, when already made)."""
    H, W = shape
    if not len(contours):
        return None
    lens, x, y, w, h = _boxes(contours) if boxes is None else boxes
    keep = np.flatnonzero((lens >= 4) & (x > 0) & (y > 0) & (x + w < W) & (y + h < H) & (w * h >= 12))
    if not len(keep):
        return None
    areas = _areas([contours[k] for k in keep.tolist()], lens[keep])
    big = keep[areas >= 0.3 * np.percentile(areas, 90)]
    sizes = np.array([cv2.minAreaRect(contours[k])[1] for k in big.tolist()])
    w, h = np.median(np.sort(sizes, 1)[:, ::-1], 0)
    return float(2 * (w + 1)), float(2 * (h + 1))


def _cut(img: np.ndarray, otsu) -> tuple[int, list, tuple]:
    """img's blobs cut at the middle of Otsu's two class levels, not at its threshold (with few
    chips in view Otsu leans toward the background and every blob comes out a pixel too big):
    the level, the contours and their _boxes."""
    t = int(round(0.5 * (otsu[1] + otsu[2])))
    cs = _blobs(cv2.threshold(img, t, 255, cv2.THRESH_BINARY)[1])
    return t, cs, _boxes(cs)


def _size_warning(seeds: Seeds, shape, contours, boxes, W: float, H: float) -> None:
    """Warn that no chip of W x H px is there when the blobs measure clearly otherwise."""
    est = _estimate_size(contours, shape, boxes)
    if est is not None and abs(est[0] * est[1] / (W * H) - 1) > 0.3:
        seeds.warnings.append(f"no chip of {W:g} x {H:g} px found; the blobs in the image measure "
                              f"about {est[0]:.0f} x {est[1]:.0f} px (check the chip size)")


def _no_seeds(chip_size_px=None) -> Seeds:
    return Seeds(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, int), chip_size_px)


def find_seeds(gray8: np.ndarray, chip_size_px: tuple[float, float] | None = None,
               min_separation: float = 4.0) -> Seeds:
    """Blobs that look like chips, with their minimum-area rectangles as seeds."""
    half = _half(gray8)
    Hh, Wh = half.shape
    otsu = _otsu(_hist(half))
    known = None                          # (threshold, contours of half cut there, their boxes), if made
    if chip_size_px is None:
        t, mu0, mu1, spread = otsu
        if (mu1 - mu0) / max(spread, 0.5) < min_separation:
            return _no_seeds()
        # cut where the chips will be cut below when the lighting needs no flattening, so that
        # those contours serve both
        known = _cut(half, otsu)
        est = _estimate_size(known[1], half.shape, known[2])
        if est is None:
            return _no_seeds()
        chip_size_px = est
    W, H = (float(v) for v in chip_size_px)
    seeds = _no_seeds((W, H))
    # a background even to a tenth of the contrast needs no flattening for a threshold
    seeds.threshold, seeds.separation = float(otsu[0]), float((otsu[2] - otsu[1]) / max(otsu[3], 0.5))
    if seeds.separation < min_separation:
        return seeds           # one grey level plus noise (or a smooth shading): no chips
    otsu0 = otsu
    # an image a few chips across (a region of interest) has no lighting to flatten across it,
    # and a background window there sees mostly the dark beyond its border and spoils the levels
    wide = min(half.shape) >= FLATTEN_MIN_CHIPS * max(W, H) / 2
    flat = flatten(half, max(W, H), tolerance=0.1 * (otsu[2] - otsu[1])) if wide else half
    if flat is not half:
        otsu = _otsu(_hist(flat))
    _, mu0, mu1, spread = otsu
    sep = (mu1 - mu0) / max(spread, 0.5)
    t = int(round(0.5 * (mu0 + mu1)))     # the level _cut cuts at
    seeds.threshold, seeds.separation = float(t), float(sep)
    if sep < min_separation:
        if flat is not half:
            # there were two levels before the flattening: a background window no wider than the
            # blobs took them for background, so the size given is too small for them
            _size_warning(seeds, half.shape, *_cut(half, otsu0)[1:], W, H)
        return seeds           # one grey level plus noise: no chips
    if known is not None and flat is half and known[0] == t:
        _, cs, boxes = known              # the size estimate cut the same image at the same level
    else:
        _, cs, boxes = _cut(flat, otsu)
    a0 = W * H / 4.0                      # expected blob area at half resolution
    side_min = 0.6 * min(W, H) / 2.0
    _, x, y, w, h = boxes
    big = w * h >= 0.1 * a0               # smaller: dust and noise
    border = (x <= 0) | (y <= 0) | (x + w >= Wh) | (y + h >= Hh)
    # a chip cut by the border still shows about its full extent along the border
    extent = np.maximum(w, h)
    cut_ok = (extent >= side_min) & (extent <= 1.3 * max(W, H) / 2 + 2)
    cand = np.flatnonzero(big & (~border | cut_ok))
    rects = [cv2.minAreaRect(cs[k]) for k in cand.tolist()]
    r = np.array([(c[0], c[1], sz[0], sz[1], a) for c, sz, a in rects], float).reshape(-1, 5)
    area = (r[:, 2] + 1) * (r[:, 3] + 1)   # the contour runs through the boundary pixels' centres
    inner = ~border[cand]
    small = inner & (area < 0.5 * a0)      # too small for a chip: dust or debris
    touching = inner & ((area > 1.6 * a0) | (np.maximum(r[:, 2], r[:, 3]) > 1.5 * max(W, H) / 2 + 2))
    flags = np.where(inner, 0, PARTIAL) | np.where(touching, TOUCHING, 0)
    r, flags = r[~small], flags[~small]
    # blobs of another size than the recipe's: none matched, or most are too big for one chip
    ok, merged = int((flags == 0).sum()), int(((flags & TOUCHING) != 0).sum())
    if (len(cs) and not ok) or merged > max(ok, 3):
        _size_warning(seeds, half.shape, cs, boxes, W, H)
    if not len(r):
        return seeds
    # half-res pixel i covers full-res 2i and 2i+1; the contour runs through boundary pixel centres
    c = 2 * r[:, :2] + 0.5
    hw, hh = r[:, 2] + 1, r[:, 3] + 1     # full-res half sides
    th = np.deg2rad(r[:, 4])              # OpenCV: the first side runs along (cos a, sin a)
    swap = (hw >= hh) != (W >= H)         # make "width" the side that matches the recipe's width
    th = np.where(swap, th + np.pi / 2, th)
    th = np.pi / 2 - np.mod(np.pi / 2 - th, np.pi)   # (-90°, 90°]
    seeds.cx, seeds.cy, seeds.theta = c[:, 0], c[:, 1], th
    seeds.half_w, seeds.half_h = np.where(swap, hh, hw), np.where(swap, hw, hh)
    seeds.flags = flags.astype(int)
    return seeds
