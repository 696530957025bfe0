"""Reading the pixels across every side of every chip at once.

Each side is read as short profiles across it, one per pixel column (sides nearer
horizontal) or row (sides nearer vertical), on the pixel grid itself: no interpolation,
so no pixel-phase bias. Samples of all sides sit in one (window, sides, slots) array:
side j of chip c is row 4c + j. Sides within a few degrees of their axis can be read in
bundles of columns summed on one window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _pool(x: np.ndarray) -> np.ndarray:
    """Sum over the last (short) axis by adding slices: much faster than a reduction."""
    out = x[..., 0].copy()
    for j in range(1, x.shape[-1]):
        out += x[..., j]
    return out


@dataclass
class EndZone:
    """The bundles of each side within reach of its ends, column by column: only there does
    the neighbouring side's fall-off take anything off, so only there is it modelled."""

    flat: np.ndarray       # (m, Z) flat indices of the zone's bundles into the (m, P) arrays
    t: np.ndarray          # (m, Z·bundle) float32 t of each of their columns
    valid: np.ndarray      # (m, Z·bundle) float32 1 for a column of the side, 0 past its end
    nsum: np.ndarray       # (m, Z) float32 columns in each zone bundle
    bundle: int            # columns per bundle


@dataclass
class Profiles:
    """Profiles across the sides of n rectangles: side j of chip c is row 4c + j."""

    S: np.ndarray          # (L, m, P) samples (the image's dtype), outside → inside
    tc: np.ndarray         # (m, P) float32 coordinate along the side axis, from the side's middle
    frac: np.ndarray       # (m, P) float32 rint(line) − line, the line's sub-pixel phase
    valid: np.ndarray      # (m, P) slot holds a profile that reaches its edge inside the frame
    smask: np.ndarray | None   # (L, m, P) sample inside the frame, or None when all are
    dirq: np.ndarray       # (m,) +1/−1: profile-axis step from outside to inside
    col: np.ndarray        # (m,) True: column profiles (profile axis y, side axis x)
    h: np.ndarray          # (m,) |n_q|: normal distance per profile-axis step
    a0: np.ndarray         # (m,) the given side line: q = a0 + b0·tc
    b0: np.ndarray
    mid_t: np.ndarray      # (m,) side-axis coordinate of the side's middle
    half_len: np.ndarray   # (m,)
    off_x: np.ndarray      # (m,) side middle minus chip centre
    off_y: np.ndarray
    K: int
    nsum: np.ndarray | None = None      # (m, P) columns summed into each profile (bundles)
    # bundles near the ends of each side, where the corners' fall-off lies (EndZone)
    zone: EndZone | None = None

    @property
    def L(self) -> int:
        return 2 * self.K + 1


def side_frames(cx, cy, th, hw, hh):
    """Outward normals, offsets n·p = c, half-lengths and middles of the four sides of each
    chip, in the order +width, +height, −width, −height (arrays of 4n)."""
    c, s = np.cos(th), np.sin(th)
    # (4, n) built and transposed: a few µs, where np.stack's checks cost ten times that
    nx = np.array([c, -s, -c, s]).T.ravel()
    ny = np.array([s, c, -s, -c]).T.ravel()
    off = np.array([hw, hh, hw, hh]).T.ravel()
    hl = np.array([hh, hw, hh, hw]).T.ravel()
    px, py = np.asarray(cx).repeat(4), np.asarray(cy).repeat(4)
    return nx, ny, nx * px + ny * py + off, hl, nx * off, ny * off, px, py


def side_ends(pr: Profiles, cx, cy, th, hw, hh):
    """(half-length, shift of the middle along t, |n_q|) of each side of new rectangles, in
    the axes the profiles pr were read in: where the corners' fall-off lies now."""
    nx, ny, _, hl, ox, oy, px, py = side_frames(cx, cy, th, hw, hh)
    mid_t = np.where(pr.col, px + ox, py + oy)
    return hl, mid_t - pr.mid_t, np.abs(np.where(pr.col, ny, nx))


def build_profiles(img: np.ndarray, cx, cy, th, hw, hh, K: int, margin: float, stride: int = 1,
                   slots_multiple: int = 1, bundle: int = 1, clear_corners: bool = True,
                   zone_px: float | None = None) -> Profiles:
    """Read 2K+1 pixels across every side of every rectangle, centred on the side line,
    every stride-th column (or row), stopping margin px short of the corners.

    bundle > 1 sums that many neighbouring columns into one profile, on one window placed
    on their mean line position: for a side within a few degrees of its axis the columns'
    edges differ by less than a few tenths of a pixel, symmetrically, so the sum is the
    blurred step at the mean position with all of the columns' information, and every
    later step handles a quarter of the profiles.

    clear_corners: keep every sample of a slanted profile (one not along the side's normal)
    margin px short of the corners; False lets the windows run up to that margin from their
    edge point, for a caller that models the corners' fall-off sample by sample. Bundles
    (sides within a few degrees of their axis, whose windows barely run along the side) always
    stop margin px short; zone_px: how far from each end of a side (in columns) the bundles
    are listed for the corners' fall-off (EndZone; None: all of them)."""
    if bundle > 1:
        return _build_bundles(img, cx, cy, th, hw, hh, K, margin, bundle, zone_px)
    W = img.shape[1]
    f32, i32 = np.float32, np.int32
    col, h, dirq, mid_t, a0, b0, reach, tmax, qmax, hl, ox, oy = _side_lines(img.shape, cx, cy, th, hw, hh,
                                                                            K if clear_corners else 0, margin)
    lo = np.ceil(mid_t - reach)
    lo = lo + np.maximum(np.ceil(-lo / stride), 0) * stride             # first slot inside the frame
    hi = np.minimum(np.floor(mid_t + reach), tmax)
    cnt = np.maximum(np.floor((hi - lo) / stride) + 1, 0)
    P = int(cnt.max()) if len(cnt) else 0
    P = -(-P // slots_multiple) * slots_multiple          # empty slots at the end pad a row
    slot = np.arange(P, dtype=f32)
    tc = (lo - mid_t).astype(f32)[:, None] + f32(stride) * slot
    # the line's integer part kept apart, so float32 holds the fraction to 1e-5 px
    a_int = np.floor(a0 + b0 * (lo - mid_t))
    qf = (a0 - a_int).astype(f32)[:, None] + b0.astype(f32)[:, None] * tc
    qr = np.rint(qf)
    frac = qr - qf
    qi = qr.astype(i32) + (a_int - dirq * K).astype(i32)[:, None]            # sample 0
    valid = slot < cnt.astype(f32)[:, None]
    # sides whose window may leave the frame (rare): check them slot by slot
    smask = _frame_edges(valid, qi, a0, b0, lo, lo + stride * (cnt - 1), mid_t, cnt, dirq, qmax, K)
    ip = np.intp               # np.take converts any other index type first, at a cost
    sq = np.where(col, W, 1).astype(ip)
    st = np.where(col, 1, W).astype(ip)
    base = qi.astype(ip) * sq[:, None] + (lo.astype(ip)[:, None] + stride * np.arange(P, dtype=ip)) * st[:, None]
    # one sample of every window at a time, so that the index array stays in cache (as in
    # _build_bundles); samples outside the frame are left out by smask
    S = np.empty((2 * K + 1,) + base.shape, img.dtype)
    step = (dirq * sq).astype(ip)[:, None]
    flat = img.ravel()
    for i in range(2 * K + 1):
        np.take(flat, base, mode="wrap", out=S[i])
        base += step
    return Profiles(S, tc, frac, valid, smask, dirq, col, h, a0, b0, mid_t, hl, ox, oy, K)


def _frame_edges(valid, qi, a0, b0, t_first, t_last, mid_t, cnt, dirq, qmax, K: int):
    """Sides whose window may leave the frame (rare), checked slot by slot: slots whose edge
    falls outside are made invalid in place; returns the (L, m, P) mask of samples inside the
    frame where a valid window is cut by it, else None."""
    q_ends = a0[:, None] + b0[:, None] * (np.array([t_first, t_last]).T - mid_t[:, None])
    edge = ((q_ends.min(1) < 2 * K + 1) | (q_ends.max(1) > qmax - 2 * K - 1)) & (cnt > 0)
    if not edge.any():
        return None
    lo_q = np.where(dirq > 0, -K, 2 * K)[edge, None]
    hi_q = np.where(dirq > 0, qmax - 2 * K, qmax + K)[edge, None]
    valid[edge] &= (qi[edge] >= lo_q) & (qi[edge] <= hi_q)
    i_lo = np.where((dirq > 0)[:, None], -qi, qi - qmax[:, None])     # first sample in the frame
    if (valid & (i_lo > 0)).any():
        return (np.arange(2 * K + 1)[:, None, None] >= i_lo[None]) & valid[None]
    return None


def _side_lines(shape, cx, cy, th, hw, hh, K: int, margin: float):
    """Each side as a line q = a0 + b0 t in its own axes (t along the side, q across it, on
    the pixel axis nearest the normal), the sampling direction, and how far along it
    profiles may reach."""
    H, W = shape
    nx, ny, cst, hl, ox, oy, px, py = side_frames(cx, cy, th, hw, hh)
    col = np.abs(ny) >= np.abs(nx)
    nq = np.where(col, ny, nx)
    h = np.abs(nq)
    dirq = np.where(nq > 0, -1, 1)
    mid_t = np.where(col, px + ox, py + oy)
    b0 = -np.where(col, nx, ny) / nq
    a0 = cst / nq + b0 * mid_t
    # a profile slanted to the normal drifts along the side by sin(tilt) per step: keep its
    # whole window clear of the neighbouring side
    reach = np.maximum(hl - margin - K * np.sqrt(np.maximum(1.0 - h * h, 0.0)), 0.0) * h
    tmax = np.where(col, W - 1, H - 1)
    qmax = np.where(col, H - 1, W - 1)
    return col, h, dirq, mid_t, a0, b0, reach, tmax, qmax, hl, ox, oy


def _end_zone(lo, mid_t, cnt, nsum, nb: int, zone_px: float | None) -> EndZone:
    """The first and last E bundles of each side (all of them when a side has no more)."""
    m, G = nsum.shape
    E = G if zone_px is None else max(1, int(np.ceil(zone_px / nb)))
    if 2 * E >= G:
        zb = np.broadcast_to(np.arange(G), (m, G))
    else:
        # a side of fewer than 2E bundles: its right zone starts after the left one, and what
        # lies past its last bundle is empty (no columns)
        g_last = (np.ceil(cnt / nb) - 1).astype(np.intp)
        zb = np.empty((m, 2 * E), np.intp)
        zb[:, :E] = np.arange(E)
        zb[:, E:] = np.maximum(E, g_last - E + 1)[:, None] + np.arange(E)
    zc = ((nb * zb)[:, :, None] + np.arange(nb)).reshape(m, -1)
    flat = zb + G * np.arange(m)[:, None]
    valid = (zc < cnt[:, None]).astype(np.float32)
    return EndZone(flat, ((lo - mid_t)[:, None] + zc).astype(np.float32), valid, nsum.ravel()[flat], nb)


def _build_bundles(img, cx, cy, th, hw, hh, K: int, margin: float, nb: int, zone_px: float | None) -> Profiles:
    W = img.shape[1]
    f32, i32 = np.float32, np.int32
    col, h, dirq, mid_t, a0, b0, reach, tmax, qmax, hl, ox, oy = _side_lines(img.shape, cx, cy, th, hw, hh, K, margin)
    lo = np.maximum(np.ceil(mid_t - reach), 0)
    hi = np.minimum(np.floor(mid_t + reach), tmax)
    cnt = np.maximum(hi - lo + 1, 0)
    m = len(h)
    G = -(-int(cnt.max()) // nb) if m else 0
    # bundle g holds columns nb·g ... nb·g + nsum − 1 of its side: t is their mean
    g0 = f32(nb) * np.arange(G, dtype=f32)
    nsum = np.minimum(np.maximum(cnt.astype(f32)[:, None] - g0, 0), f32(nb))    # np.clip: 4 x the time
    valid = nsum > 0
    tc = ((lo - mid_t).astype(f32)[:, None] + g0 + f32(0.5) * (nsum - 1)) * valid
    a_int = np.floor(a0 + b0 * (lo - mid_t))
    qf = (a0 - a_int).astype(f32)[:, None] + b0.astype(f32)[:, None] * tc
    qr = np.rint(qf)
    frac = qr - qf
    qi = qr.astype(i32) + (a_int - dirq * K).astype(i32)[:, None]          # sample 0 of each bundle
    smask = _frame_edges(valid, qi, a0, b0, lo, hi, mid_t, cnt, dirq, qmax, K)
    ip = np.intp
    sq = np.where(col, W, 1).astype(ip)
    st = np.where(col, 1, W).astype(ip)
    dq = dirq.astype(ip) * sq
    # sample (column k, step i) of bundle g: base of g + k·(column step) + i·(profile step)
    base = qi.astype(ip) * sq[:, None] + (lo.astype(ip)[:, None] + nb * np.arange(G, dtype=ip)) * st[:, None]
    flat = img.ravel()
    # column k of a bundle counts where the bundle holds more than k columns (a side's last
    # bundle may hold fewer): 0/1 factors
    has = (nsum > np.arange(nb, dtype=f32)[:, None, None]).view(np.uint8)
    # one column of every bundle at a time: its index array (a quarter of the 2 MB of all of
    # them) stays in cache, which saves a seventh of the gather; it is made once and moved on by
    # a column in place (made afresh per column, as a broadcast sum, it cost a tenth more). "wrap"
    # is the cheapest bounds mode; a sample it wraps lies outside the frame, and smask leaves it
    # out. 8-bit samples are summed exactly in 16 bits (SIMD-fast) and converted once.
    acc = np.zeros((2 * K + 1,) + nsum.shape, np.uint16 if img.dtype == np.uint8 else f32)
    idx = base[None] + (np.arange(2 * K + 1, dtype=ip)[:, None] * dq)[..., None]     # column 0: (L, m, G)
    xk = np.empty(idx.shape, img.dtype)
    for k in range(nb):
        if k:
            idx += st[:, None]
        np.take(flat, idx, mode="wrap", out=xk)
        xk *= has[k]
        acc += xk
    acc = acc.astype(f32, copy=False)
    return Profiles(acc, tc, frac, valid, smask, dirq, col, h, a0, b0, mid_t, hl, ox, oy, K,
                    nsum=nsum, zone=_end_zone(lo, mid_t, cnt, nsum, nb, zone_px))
