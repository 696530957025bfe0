"""Robust line fits for all sides of all chips at once, and the rectangle made of them.

Points live in a padded (sides, slots) layout: side s has its profiles in some slots,
information 0 marks an empty slot or a point that is not usable. Each side is a line
q = a + b·t in its own profile frame (t along the side, q along the profiles). Tukey's
biweight drops notches, dust and pads; all sums are per-row products with ones (row_sum),
so the cost is a handful of passes over the points whatever the number of chips, and the
sides that look like noise alone skip the robust iterations (robust_line's prescreen).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TUKEY_C = 4.685
# a side's residual scale k up to this is what noise alone gives over a side's ~10-40 points
# (the χ² spread): weighing the sides by such a k when combining their angles only adds noise,
# so the sides are weighed by k / K_NOISE_MAX where it is larger
K_NOISE_MAX = 1.25


@dataclass
class Lines:
    a: np.ndarray          # (m,) q at t = 0
    b: np.ndarray          # (m,) slope dq/dt
    w: np.ndarray          # (m, P) final weights (robust × information; 0 = rejected or empty)
    k: np.ndarray          # (m,) residual scale factor (1 = noise only)
    sw: np.ndarray         # (m,) Σw
    tbar: np.ndarray       # (m,) weighted mean t
    stt: np.ndarray        # (m,) Σw·(t − t̄)²


def median(x) -> float:
    """Median of a 1-D array (lower middle for even sizes) without np.median's overhead,
    which dominates on the small arrays of one frame."""
    x = np.asarray(x).ravel()
    if not x.size:
        return float("nan")
    k = (x.size - 1) // 2
    return float(np.partition(x, k)[k])


_ONES: dict = {}


def row_sum(x: np.ndarray) -> np.ndarray:
    """Sum over the last (short) axis as a product with ones: numpy's reduction along a short
    axis loops row by row, several times slower (12 µs against 2.5 µs for 572 x 13). The ones
    are kept: making them takes as long as the product on one chip's sides."""
    key = (x.shape[-1], x.dtype)
    ones = _ONES.get(key)
    if ones is None:
        ones = _ONES.setdefault(key, np.ones(x.shape[-1], x.dtype))
    return x @ ones


def _products(t, q) -> np.ndarray:
    """(5, m, P) 1, t, q, t², t·q: what every weighted line fit of these points sums."""
    out = np.empty((5,) + t.shape, np.result_type(t, q))
    out[0] = 1
    out[1] = t
    out[2] = q
    np.multiply(t, t, out=out[3])
    np.multiply(t, q, out=out[4])
    return out


def _wls(w, prods):
    """Weighted least-squares line of every row, from the stacked products of _products."""
    sw, swt, swq, swtt, swtq = row_sum(prods * w)
    ok = sw > 0
    swd = np.where(ok, sw, 1.0)
    tm, qm = swt / swd, swq / swd
    stt = swtt - swd * tm * tm
    stq = swtq - swd * tm * qm
    good = stt > 1e-9 * np.maximum(swtt, 1e-30)
    b = np.where(good, stq / np.where(good, stt, 1.0), 0.0)
    return qm - b * tm, b, sw, tm, np.where(good, stt, 0.0)


def _row_median(x: np.ndarray, valid: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Lower median per row over the valid entries (n of them; rows with none give 0)."""
    m, P = x.shape
    if P == 0:                          # no slots at all (sides too short for any profile)
        return np.zeros(m, x.dtype)
    # the entries that are not valid sort last (a far value added: np.where is slower)
    xs = np.sort(x + (~valid) * np.float32(1e30), 1).ravel()
    k = np.maximum(n - 1, 0).astype(np.intp) >> 1
    return np.where(n > 0, xs[np.arange(0, m * P, P) + k], 0.0)


def robust_line(t, q, info, iters: int = 2, prescreen: bool = False) -> Lines:
    """Tukey IRLS line fit per row, starting from the row median and MAD (a notch cannot
    pull them).

    info: inverse variance of each point (0 = no point). Residuals are scaled by the point's
    own standard deviation times a per-row factor k ≥ 1 (re-estimated from the accepted
    points: model errors widen the acceptance instead of rejecting everything).
    prescreen (info a true inverse variance): rows whose plain weighted fit already looks
    like noise alone keep it, and only the others are fitted robustly (_prescreened).
    """
    if prescreen:
        return _prescreened(t, q, info, iters)
    valid = info > 0
    validf = valid.astype(info.dtype)
    n_valid = row_sum(validf)
    sdinv = np.sqrt(info)                       # 1/σ of each point, 0 where none
    prods = _products(t, q)
    a = _row_median(q, valid, n_valid)
    b = np.zeros(a.shape, a.dtype)
    z = (q - a[:, None]) * sdinv
    k = np.maximum(1.4826 * _row_median(np.abs(z), valid, n_valid), 1.0)
    for it in range(iters):
        z2 = z * z
        if it == iters - 1:
            # last pass: the biweight has picked the outliers; the accepted points count in full
            # (Tukey's down-weighting of good points costs ~5 % of the variance)
            u = (z2 < ((TUKEY_C * k) ** 2)[:, None]) * validf
        else:
            u = np.maximum(1.0 - z2 * (1.0 / (TUKEY_C * k) ** 2)[:, None], 0.0)
            u *= u
            u *= validf                         # an empty slot is no accepted point (for k)
        w = u * info
        a, b, sw, tm, stt = _wls(w, prods)
        # χ² per point of the accepted ones, weighted alike (k = 1 for pure noise)
        k = np.maximum(np.sqrt(row_sum(u * z2) / np.maximum(row_sum(u), 1e-12)), 1.0)
        if it < iters - 1:
            z = (q - (a[:, None] + b[:, None] * t)) * sdinv
    return Lines(a, b, w, k, sw, tm, stt)


def _prescreened(t, q, info, iters: int) -> Lines:
    """robust_line for rows most of which are clean: a row whose weighted least-squares line
    leaves every point within Tukey's cut (c σ) and a χ² per point no larger than noise gives
    (K_NOISE_MAX²) keeps that line, which is what the robust fit returns for it as long as
    it accepts every point (on simulated frames, for every such row); the other rows (dust,
    notches, pads: ~5-15 %) and rows of 2 points or fewer (a line through them always looks
    clean) take the robust fit."""
    f32 = np.float32
    valid = (info > 0).astype(f32)
    prods = _products(t, q)
    a, b, sw, tm, stt = _wls(info, prods)
    z = (q - (a[:, None] + b[:, None] * t)) * np.sqrt(info)
    z2 = z * z
    n = row_sum(valid)
    chi = row_sum(z2 * valid) / np.maximum(n, 1)
    far = row_sum((z2 >= f32(TUKEY_C ** 2)) * valid)
    k = np.maximum(np.sqrt(chi), 1.0)
    w = info.copy()
    rest = ((far > 0) | (chi > K_NOISE_MAX ** 2) | (n <= 2)).nonzero()[0]
    if len(rest):
        ln = robust_line(t[rest], q[rest], info[rest], iters)
        for full, part in ((a, ln.a), (b, ln.b), (w, ln.w), (k, ln.k), (sw, ln.sw), (tm, ln.tbar), (stt, ln.stt)):
            full[rest] = part
    return Lines(a, b, w, k, sw, tm, stt)


def refit(ln: Lines, t, q, info) -> Lines:
    """The weighted least-squares lines of new points (q, info) on the points ln accepted."""
    w = np.where(ln.w > 0, info, 0.0)
    a, b, sw, tm, stt = _wls(w, _products(t, q))
    return Lines(a, b, w, ln.k, sw, tm, stt)


def wrap_half_turn(a: np.ndarray) -> np.ndarray:
    """Angle wrapped to [−π/2, π/2] (np.mod costs several times this)."""
    return a - np.pi * np.rint(a * (1 / np.pi))


_SIDE_TURN = np.array([np.pi / 2, 0.0, np.pi / 2, 0.0])   # side direction minus the width axis
_ONES4 = np.ones(4)


def rectangle(ln: Lines, t_offset, col, theta0, n: int, errors: bool = True):
    """Centre, angle, size and standard errors of each chip from its four fitted sides.

    ln holds lines in (t − t_offset, q). The sides share one direction (the weighted mean
    of the four side angles, which is the least-squares common slope) and each keeps its
    own offset through its weighted centroid. Returns a dict of (n,) arrays, and the
    (n, 4) absolute and σ-scaled deviations of the side angles from the common angle
    (without errors: the geometry only, and None for both deviations).
    """
    b = ln.b
    tbar = ln.tbar + t_offset
    qbar = ln.a + b * ln.tbar
    px, py = np.where(col, tbar, qbar), np.where(col, qbar, tbar)
    # side direction: arctan2(b, 1) on column sides (q = y), arctan2(1, b) = π/2 − arctan(b) on row sides
    at = np.arctan(b)
    phi = np.where(col, at, np.pi / 2 - at).reshape(n, 4) - _SIDE_TURN
    th0 = theta0[:, None]
    ths4 = th0 + wrap_half_turn(phi - th0)
    good = (ln.sw > 0) & (ln.stt > 0)
    bb = 1.0 + b * b
    # 1/var of each side angle: stt·(1 + b²)² / k² (k only beyond what noise alone gives)
    wt = (ln.stt * (bb * bb) / np.maximum(ln.k / K_NOISE_MAX, 1.0) ** 2 * good).reshape(n, 4)
    swt = wt @ _ONES4
    have = swt > 0
    theta = np.where(have, ((wt * ths4) @ _ONES4) / np.where(have, swt, 1.0), theta0)
    ux, uy = np.cos(theta), np.sin(theta)
    px4, py4 = px.reshape(n, 4), py.reshape(n, 4)
    pu = ux[:, None] * px4 + uy[:, None] * py4
    pv = ux[:, None] * py4 - uy[:, None] * px4
    uc, vc = 0.5 * (pu[:, 0] + pu[:, 2]), 0.5 * (pv[:, 1] + pv[:, 3])
    fitted = ln.sw > 0
    out = {"x": uc * ux - vc * uy, "y": uc * uy + vc * ux, "theta": theta,
           "width": pu[:, 0] - pu[:, 2], "height": pv[:, 1] - pv[:, 3],
           "ok": fitted.reshape(n, 4).all(1)}
    if not errors:
        return out, None, None
    var_off = np.where(fitted, ln.k ** 2 / bb / np.where(fitted, ln.sw, 1.0), np.inf).reshape(n, 4)
    var_u, var_v = 0.25 * (var_off[:, 0] + var_off[:, 2]), 0.25 * (var_off[:, 1] + var_off[:, 3])
    # a side without a fit has no bound (inf); 0·inf is such a side on the other axis: inf too
    with np.errstate(invalid="ignore"):
        sx, sy = np.sqrt(ux * ux * var_u + uy * uy * var_v), np.sqrt(uy * uy * var_u + ux * ux * var_v)
        out["sigma_x"], out["sigma_y"] = np.where(np.isnan(sx), np.inf, sx), np.where(np.isnan(sy), np.inf, sy)
    dev = np.abs(ths4 - theta[:, None])
    # σ-scaled deviation: dev·√wt; a side without a fit (wt 0) counts as no deviation (and a
    # chip with no fitted side at all has nan, which no test flags)
    with np.errstate(invalid="ignore"):
        return out, dev, dev * np.sqrt(wt)
