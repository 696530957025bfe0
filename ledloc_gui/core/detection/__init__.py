"""Sub-pixel chip detection (DESIGN.md section 4; the paper's section 2.2).

    result = detect(image, chip_size_px=(60, 52))
    result.x, result.y, result.angle_deg, result.width, result.height, result.flags ...
    result.chips()            # list of dicts for JSON

Pipeline: grey → lighting flattening → Otsu → blob filter (size, shape, border, dust,
touching) → minimum-area rectangle seeds → sub-pixel edge profiles on all four sides of
all chips at once → robust line fits → centre, angle, size from the four lines.
Pixel coordinates: the centre of the top-left pixel is (0, 0). core/ never imports Qt.
"""

from __future__ import annotations

import numpy as np

from .edges import FALLOFF_REACH_SIGMA, GROUP, matched, pass1, pass2
from .profiles import build_profiles, side_ends
from .fit import Lines, median, rectangle, refit, robust_line, row_sum
from .limits import crb_angle_deg, crb_angle_exact_deg, crb_centre, effective_edge_width
from .repeatability import RepeatabilityResult, repeatability
from .segment import ImageError, find_seeds, to_8bit, to_gray
from .types import (CHIPPED, FLAG_NAMES, LOW_CONTRAST, MISSHAPEN, PARTIAL, TOUCHING, DetectionResult,
                    flag_names)

__all__ = ["detect", "detect_near", "roi_around", "DetectionResult", "ImageError", "repeatability",
           "RepeatabilityResult", "crb_centre", "crb_angle_deg", "crb_angle_exact_deg", "effective_edge_width", "flag_names",
           "FLAG_NAMES", "PARTIAL", "CHIPPED", "MISSHAPEN", "LOW_CONTRAST", "TOUCHING"]

MIN_CHIP_PX = 6               # a chip narrower than this has too few edge points for four lines
CHIPPED_MIN_POINTS = 3        # profiles rejected inward on one side (by their groups) that make a chip "chipped"
LOW_CONTRAST_CNR = 8.0        # edge contrast over noise below which a fit is not trusted
LOW_CONTRAST_FRACTION = 0.7   # ... or below this fraction of the frame's typical chip contrast
WHOLE_MARGIN_PX = 1.5         # a chip whose corner comes closer to the frame edge than this is partial
SEED_ERROR_PX = 1.5           # how far a half-resolution minimum-area rectangle can be off
PASS1_STRIDE = 5              # pass 1 only needs robust lines: every fifth profile is enough
PASS1_STRIDE_SLANTED = 2      # ... but a side far off its pixel axis spans fewer columns, and its
                              # windows stop further from the corners: every second one there
LOW_CNR_SECOND_PASS = 25.0    # below this contrast-to-noise ratio pass 2 runs twice
BUNDLE_MAX_SLOPE = 0.1        # sides tilted less than this (5.7°) are read in bundles of columns
CORNER_MARGIN_PX = 1.0        # pass 2 stops this short of the corners (fall-off modelled)
PASS2_REACH_SIGMA = 2.5       # pass 2 windows reach this many edge σ beyond the edge


def _parse_size(chip_size_px):
    if chip_size_px is None:
        return None
    try:
        w, h = (float(v) for v in chip_size_px)
    except (TypeError, ValueError):
        raise ValueError(f"chip size must be two numbers (width, height) in px, got {chip_size_px!r}") from None
    if not (np.isfinite(w) and np.isfinite(h)) or w < MIN_CHIP_PX or h < MIN_CHIP_PX:
        raise ValueError(f"chip size {w:g} x {h:g} px is too small to measure (at least {MIN_CHIP_PX} x {MIN_CHIP_PX} px)")
    return w, h


def _parse_roi(roi, shape):
    H, W = shape
    try:
        x, y, w, h = (int(round(float(v))) for v in roi)
    except (TypeError, ValueError):
        raise ValueError(f"region of interest must be (x, y, width, height) in px, got {roi!r}") from None
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + w, W), min(y + h, H)
    if x1 - x0 < 8 or y1 - y0 < 8:
        raise ValueError(f"region of interest {roi!r} leaves less than 8 x 8 px of the {W} x {H} image")
    return x0, y0, x1, y1


def detect(image: np.ndarray, chip_size_px=None, roi=None, *, blur_px: float | None = None,
           gradient=None, iterations: int | None = None) -> DetectionResult:
    """Find every chip in a grey (8- or 16-bit, or float) or BGR/BGRA image.

    chip_size_px: (width, height) of a chip in px, from the recipe; measured from the
    blobs when None. roi: (x, y, width, height): look only there (fine positioning);
    chips cut by the region's border are flagged partial. blur_px, gradient: the edge blur
    σ and lighting gradient measured on an earlier full frame (worth passing in ROI mode,
    where a few chips say little about them). iterations: matched-filter passes (default:
    one, two when the contrast-to-noise ratio is low and the first rectangle is rough).
    """
    size = _parse_size(chip_size_px)
    gray = to_gray(image)
    full_shape = gray.shape
    ox = oy = 0
    if roi is not None:
        x0, y0, x1, y1 = _parse_roi(roi, gray.shape)
        gray = np.ascontiguousarray(gray[y0:y1, x0:x1])
        ox, oy = x0, y0
    seeds = find_seeds(to_8bit(gray), size)
    res = _measure(gray, seeds, blur_px, gradient, iterations)
    if len(res) > 1:                      # reading order: rows top to bottom, then left to right
        row = np.rint(res.y / max(0.5 * seeds.chip_size_px[1], 1.0))
        res = res.select(np.lexsort((res.x, row)))
    res.image_shape = full_shape
    if ox or oy:
        res.x = res.x + ox
        res.y = res.y + oy
    return res


def _worst_alignment(theta) -> float:
    """The smallest |cos| of any chip's sides to its nearest pixel axis: how much longer a
    window along the pixel grid must be to reach as far along the sides' normals."""
    return float(np.maximum(np.abs(np.cos(theta)), np.abs(np.sin(theta))).min())


def _measure(gray, seeds, blur_px, gradient, iterations) -> DetectionResult:
    n_all = len(seeds)
    res = DetectionResult.empty(gray.shape, chip_size_px=seeds.chip_size_px, warnings=list(seeds.warnings))
    if n_all == 0:
        return res
    nan = np.full(n_all, np.nan)
    res.x, res.y = seeds.cx.copy(), seeds.cy.copy()
    res.angle_deg = np.rad2deg(seeds.theta)
    res.width, res.height = 2 * seeds.half_w, 2 * seeds.half_h
    res.residual, res.sigma_x, res.sigma_y, res.contrast = nan.copy(), nan.copy(), nan.copy(), nan.copy()
    res.flags = seeds.flags.copy()
    sel = np.flatnonzero((seeds.flags & (PARTIAL | TOUCHING)) == 0)
    if not len(sel):
        return res
    n = len(sel)
    cx, cy, th = seeds.cx[sel], seeds.cy[sel], seeds.theta[sel]
    hw, hh = seeds.half_w[sel], seeds.half_h[sel]
    s = float(np.sqrt(blur_px ** 2 + 1 / 12)) if blur_px else 1.0
    fit_g = n >= 12 and gradient is None
    for attempt in range(2):
        worst = _worst_alignment(th)
        K1 = int(np.ceil((3.0 * s + SEED_ERROR_PX) / worst))
        pr1 = build_profiles(gray, cx, cy, th, hw, hh, K1, margin=3.0 * s + SEED_ERROR_PX,
                             stride=PASS1_STRIDE if worst > 0.9 else PASS1_STRIDE_SLANTED)
        p1 = pass1(pr1, n, cx, cy, s, gradient, fit_g, blur_known=bool(blur_px))
        if blur_px or p1.blur <= 1.15 * s or attempt:
            break
        s = p1.blur                        # a softer image than guessed: widen the windows
    ln1 = robust_line(pr1.tc, p1.r, p1.info * np.float32(1e4))    # 0.01 px nominal: the MAD sets k
    r1, _, _ = _side_rectangle(ln1, pr1, th, n, errors=False)
    ok1 = r1["ok"] & np.isfinite(r1["x"]) & (r1["width"] > 2) & (r1["height"] > 2)
    gx = np.where(ok1, r1["x"], cx)
    gy = np.where(ok1, r1["y"], cy)
    gt = np.where(ok1, r1["theta"], th)
    ghw = np.where(ok1, 0.5 * r1["width"], hw)
    ghh = np.where(ok1, 0.5 * r1["height"], hh)
    # the coarse seed may mistake width for height on a near-square chip: the sides now decide
    W, H = seeds.chip_size_px
    if W != H:
        swap = (ghw > ghh) != (W > H)
        gt = np.where(swap, gt + np.pi / 2, gt)
        ghw, ghh = np.where(swap, ghh, ghw), np.where(swap, ghw, ghh)
    s = p1.blur
    if iterations is None:
        cnr = median(p1.level_c - p1.level_b) / max(p1.noise, 1e-9)
        iterations = 2 if cnr < LOW_CNR_SECOND_PASS else 1
    geom = (gx, gy, gt, ghw, ghh, ok1)
    fine = _refine(gray, geom, p1, int(iterations))
    gx, gy, gt, ghw, ghh = fine["x"], fine["y"], fine["theta"], fine["hw"], fine["hh"]
    res.x[sel], res.y[sel] = gx, gy
    ang = np.rad2deg(gt)
    res.angle_deg[sel] = 90.0 - np.mod(90.0 - ang, 180.0)
    if abs(W - H) < 0.01 * max(W, H):      # a square chip has no width axis: angle in (−45°, 45°]
        res.angle_deg[sel] = 45.0 - np.mod(45.0 - ang, 90.0)
    res.width[sel], res.height[sel] = 2 * ghw, 2 * ghh
    res.sigma_x[sel], res.sigma_y[sel] = fine["sigma_x"], fine["sigma_y"]
    res.residual[sel] = fine["residual"]
    dev_abs, dev_sig, ok, rejected = fine["dev_abs"], fine["dev_sig"], fine["ok"], fine["rejected"]
    contrast = p1.level_c - p1.level_b
    res.contrast[sel] = contrast
    res.noise_sigma, res.blur_px = p1.noise, float(np.sqrt(max(p1.blur ** 2 - 1 / 12, 0.0)))
    res.gradient = np.array([median(p1.gradient[:, 0]), median(p1.gradient[:, 1])])
    # quality flags
    flags = np.zeros(n, int)
    flags |= np.where((rejected >= CHIPPED_MIN_POINTS).any(1), CHIPPED, 0)
    off = (np.abs(2 * ghw - W) > max(0.06 * W, 2.5)) | (np.abs(2 * ghh - H) > max(0.06 * H, 2.5))
    if n >= 3 and np.count_nonzero(off) > n // 2:    # not a few odd chips: the size given is off
        res.warnings.append(f"most chips measure about {2 * median(ghw):.0f} x {2 * median(ghh):.0f} px, "
                            f"not {W:g} x {H:g} px (check the chip size)")
    skew = ((dev_sig > 6.0) & (dev_abs > np.deg2rad(0.3))).any(1)
    flags |= np.where(off | skew | ~ok, MISSHAPEN, 0)
    low = (contrast < LOW_CONTRAST_FRACTION * median(contrast)) | (contrast < LOW_CONTRAST_CNR * max(p1.noise, 1e-9))
    flags |= np.where(low, LOW_CONTRAST, 0)
    # corners too near the frame (or the region's border): partial, as for a blob on the border
    Hh, Ww = gray.shape
    ux, uy = np.cos(gt), np.sin(gt)
    ex = np.abs(ghw * ux) + np.abs(ghh * uy)
    ey = np.abs(ghw * uy) + np.abs(ghh * ux)
    m = WHOLE_MARGIN_PX - 0.5
    near = (gx - ex < m) | (gy - ey < m) | (gx + ex > Ww - 1 - m) | (gy + ey > Hh - 1 - m)
    flags |= np.where(near, PARTIAL, 0)
    res.flags[sel] |= flags
    return res


def _side_rectangle(ln, pr, theta0, n, errors: bool = True):
    """rectangle() of lines fitted as offsets from the sides the profiles were read on."""
    abs_ln = Lines(pr.a0 + ln.a, pr.b0 + ln.b, ln.w, ln.k, ln.sw, ln.tbar, ln.stt)    # not replace(): 5 µs
    return rectangle(abs_ln, pr.mid_t, pr.col, theta0, n, errors)


def _refine(gray, geom, p1, iterations: int) -> dict:
    """Pass 2 (matched filter, robust lines, rectangle) for the chips of geom; per-chip arrays."""
    gx, gy, gt, ghw, ghh, ok1 = geom
    n = len(gx)
    for _ in range(max(iterations, 1)):
        worst = _worst_alignment(gt)
        # the first sample left out is (K + ½)·h from the edge at worst: 2.5 σ leaves < 0.1 % of
        # the information out (the window's asymmetry is in the model: edges._half_window)
        K2 = max(2, int(np.ceil(PASS2_REACH_SIGMA * p1.blur / worst - 0.5)))
        # sides within a few degrees of their axis: bundle columns before the matched filter
        tilt = np.abs(np.tan(np.pi / 4 - np.abs(np.mod(gt, np.pi / 2) - np.pi / 4)))
        bundle = GROUP if tilt.max(initial=0.0) <= BUNDLE_MAX_SLOPE else 1
        # bundles list the columns within the fall-off's reach of the ends, with 2 px to spare
        # for the ends moving when re-placed below
        pr2 = build_profiles(gray, gx, gy, gt, ghw, ghh, K2, margin=CORNER_MARGIN_PX, slots_multiple=GROUP,
                             bundle=bundle, clear_corners=False, zone_px=FALLOFF_REACH_SIGMA * p1.blur + 2.0)
        mf = matched(pr2, p1)
        p2 = pass2(pr2, p1, mf)
        ln2 = robust_line(p2.t, p2.r, p2.info, prescreen=True)
        rect, _, _ = _side_rectangle(ln2, pr2, gt, n, errors=False)
        # the corners' fall-off was placed from the start rectangle, whose angle error would leak
        # ~5 % into the slopes (a fall-off shifted along the side reads as edges shifted in
        # opposite senses at its two ends): place it from this rectangle and solve again on the
        # same matched-filter sums, keeping the points accepted
        okr = rect["ok"]
        ends = side_ends(pr2, *(np.where(okr, rect[k], g) for k, g in (("x", gx), ("y", gy), ("theta", gt))),
                         np.where(okr, 0.5 * rect["width"], ghw), np.where(okr, 0.5 * rect["height"], ghh))
        p2 = pass2(pr2, p1, mf, ends)
        ln2 = refit(ln2, p2.t, p2.r, p2.info)
        da, db = ln2.a, ln2.b
        rect, dev_abs, dev_sig = _side_rectangle(ln2, pr2, gt, n)
        ok = rect["ok"] & ok1
        gx, gy = np.where(ok, rect["x"], gx), np.where(ok, rect["y"], gy)
        gt = np.where(ok, rect["theta"], gt)
        ghw, ghh = np.where(ok, 0.5 * rect["width"], ghw), np.where(ok, 0.5 * rect["height"], ghh)
    resid = (p2.r - (da[:, None] + db[:, None] * p2.t)) * pr2.h[:, None]
    acc = ln2.w > 0
    accf = acc.astype(np.float32)
    # per chip over its four sides: each side's sum first (short rows: products with ones)
    r2 = row_sum(resid * resid * accf).reshape(n, 4).sum(1)
    # chipping takes material away: a point rejected inward of its side's line. One rejected
    # outward is something on the edge (a bright speck, debris), which the fit has left out
    # and which says nothing about the chip
    rej = (p2.info > 0) & ~acc & (resid * pr2.dirq[:, None] > 0)
    rejected = row_sum(p2.n * rej).reshape(n, 4)
    return {"x": gx, "y": gy, "theta": gt, "hw": ghw, "hh": ghh, "ok": ok,
            "sigma_x": rect["sigma_x"], "sigma_y": rect["sigma_y"],
            "residual": np.sqrt(r2 / np.maximum(row_sum(accf).reshape(n, 4).sum(1), 1)),
            "rejected": rejected, "dev_abs": dev_abs, "dev_sig": dev_sig}


def roi_around(point, chip_size_px, image_shape, pitch_px=None) -> tuple[int, int, int, int]:
    """A region (x, y, width, height) around a point that holds, whole, the chip nearest to it
    (as long as that chip's centre lies within half a pitch of the point)."""
    W, H = (float(v) for v in chip_size_px)
    px, py = (float(v) for v in (pitch_px if pitch_px is not None else (1.25 * W, 1.25 * H)))
    d = max(W, H)
    rx, ry = 0.5 * px + 0.5 * d + 6, 0.5 * py + 0.5 * d + 6      # + room for the edge windows
    x0, y0 = int(np.floor(point[0] - rx)), int(np.floor(point[1] - ry))
    x1, y1 = int(np.ceil(point[0] + rx)) + 1, int(np.ceil(point[1] + ry)) + 1
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, image_shape[1]), min(y1, image_shape[0])
    return x0, y0, x1 - x0, y1 - y0


def detect_near(image: np.ndarray, point, chip_size_px, **kw) -> tuple[DetectionResult, int | None]:
    """Fine-positioning helper: detect in a region around the point (the localization point)
    and return the result and the index of the usable chip nearest to the point (or None)."""
    gray = to_gray(image)
    res = detect(gray, chip_size_px, roi=roi_around(point, chip_size_px, gray.shape, kw.pop("pitch_px", None)), **kw)
    return res, res.nearest(point)
