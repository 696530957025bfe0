"""Fine stage: sub-pixel edges along the normals of every side of every chip, all at once,
from the profiles of profiles.py.

Pass 1 (every fifth profile, every second on steep sides; wide window around the seed):
chip levels, lighting gradient, noise and edge blur, and one edge per profile by the area
method (exact for any symmetric blur); the caller fits robust lines to them.
Pass 2 (every profile, narrow window around the pass-1 rectangle): one matched-filter
(Gauss–Newton) step per profile against the blurred-step model, weighing each pixel by
the edge slope there, which reaches the Cramér–Rao bound; profiles near a corner are
modelled with the neighbouring side's fall-off so the fit can use nearly the whole side
(on steep sides, whose windows run along the side, sample by sample). Sides within a few
degrees of their axis are read in bundles of four columns summed on one window (every later
step then handles a quarter of the profiles); steeper sides are read column by column and
pooled in fours before the line fit. Neither loses information on a straight side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from .fit import median, row_sum
from .profiles import Profiles, _pool

SQRT2PI = float(np.sqrt(2 * np.pi))
NOISE_FLOOR = 0.005    # of the contrast: a noise-free (synthetic) image still gets a sane residual scale
LATTICE_EXACT_HC = 0.78   # sample step over σ√2 above which (blur below ~0.85 px) the model's window
                          # sum is taken sample by sample (it leaves < 3e-4 px below it)


def _side_stats(vals: np.ndarray, w: np.ndarray, var: bool = False):
    """Weighted mean (and variance) over the (k, m, P) values of each side, and the weight.
    In float32, which is exact here: 0/1 weights and integer samples sum to far below 2²⁴;
    the variance is taken about the mean (16-bit squares summed raw would exceed 2²⁴)."""
    k = vals.shape[0] // w.shape[0]
    v = vals.astype(np.float32)
    wsum = row_sum(w).sum(0) * k
    wd = np.maximum(wsum, np.float32(1e-9))
    mean = row_sum(v * w).sum(0) / wd
    if not var:
        return mean, None, wsum
    d = v - mean[:, None]
    return mean, row_sum(d * d * w).sum(0) / wd, wsum


def _chip_median(side_vals: np.ndarray, count: np.ndarray, n: int) -> np.ndarray:
    """Median over each chip's sides that have samples (a side off the frame has none)."""
    v = side_vals.reshape(n, 4)
    have = (count > 0).reshape(n, 4)
    if have.all():
        vs = np.sort(v, 1)
        return 0.5 * (vs[:, 1] + vs[:, 2])
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nan_to_num(np.nanmedian(np.where(have, v, np.nan), 1))


def _light(pr: Profiles, g: np.ndarray) -> np.ndarray | None:
    """Lighting at each profile's edge relative to its chip's centre, 1 + g·(p − c), or None
    when the level changes by less than 1e-5 over a chip (not worth a pass)."""
    gs = g.repeat(4, 0)            # the method: np.repeat's dispatch costs 3 x the work here
    if np.abs(gs).max(initial=0.0) * max(pr.half_len.max(initial=0.0), 1.0) <= 1e-5:
        return None
    # p − c = (side middle − c) + tc·(1, b0) in (t, q); exp(x) ≈ 1 + x for these tiny x
    g_along = np.where(pr.col, gs[:, 0] + gs[:, 1] * pr.b0, gs[:, 1] + gs[:, 0] * pr.b0)
    f0 = 1.0 + gs[:, 0] * pr.off_x + gs[:, 1] * pr.off_y
    return f0.astype(np.float32)[:, None] + g_along.astype(np.float32)[:, None] * pr.tc


def _noise_from_sides(var: np.ndarray, count: np.ndarray) -> float:
    """Noise σ from the background samples' variance on each side (about the side's mean): the
    median over the sides (a speck of dust spoils one side, not the estimate), made unbiased.
    A side's variance of n samples about their own mean is (n − 1)/n of σ², and the median of
    such variances is (1 − 2/(9ν))³ of their mean (χ² with ν = n − 1; 4 % in σ for the ~20
    samples of a side)."""
    ok = count > 1
    if not ok.any():
        return 0.0
    n = count[ok]
    nu = median(n) - 1.0
    return float(np.sqrt(median(var[ok] * n / (n - 1)) / (1.0 - 2.0 / (9.0 * nu)) ** 3))


def _gradients(g, n: int) -> np.ndarray:
    """(n, 2) per-chip gradients from None, one (2,) gradient for the frame, or (n, 2)."""
    if g is None:
        return np.zeros((n, 2))
    g = np.asarray(g, float)
    if g.ndim != 1:
        return g
    out = np.empty((n, 2))             # not np.broadcast_to: its checks cost 5 x this
    out[:] = g
    return out


def _lstsq(X: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted least squares by the normal equations, X as (columns, points): a handful of
    well-scaled columns, so (k, n) @ (n, k) products and one small solve."""
    Xw = X * w
    try:
        return np.linalg.solve(Xw @ X.T, Xw @ y)
    except np.linalg.LinAlgError:
        r = np.sqrt(w)
        return np.linalg.lstsq((X * r).T, y * r, rcond=None)[0]


def fit_light_gradient(level: np.ndarray, cx, cy) -> np.ndarray:
    """Lighting gradient (of log level, 1/px) at each chip from the chip levels over the frame.

    A quadratic in (x, y) fitted robustly to log(level) of all chips: the lever arm is the
    whole frame, and what is the same on every chip (pads, the chip's own pattern) cannot
    pose as a gradient. Returns (n, 2); zeros when there are too few chips to tell.
    """
    n = len(level)
    ok = np.isfinite(level) & (level > 0)
    n_ok = int(np.count_nonzero(ok))
    if n_ok < 12:
        return np.zeros((n, 2))
    x0, x1, y0, y1 = cx.min(), cx.max(), cy.min(), cy.max()
    sc = max(x1 - x0, y1 - y0, 1.0)
    x, y = (cx - 0.5 * (x0 + x1)) / sc, (cy - 0.5 * (y0 + y1)) / sc
    # too few chips for curvature: a plane
    X = np.array([np.ones(n), x, y, x * x, x * y, y * y] if n_ok >= 30 else [np.ones(n), x, y])
    lg = np.log(np.where(ok, level, 1.0))
    keep = ok
    for _ in range(3):                  # chips that differ (defects, dust) do not bend the field
        c = _lstsq(X, lg, keep.astype(float))
        r = np.abs(lg - c @ X)
        new = ok & (r < 4 * (1.4826 * median(r[keep]) + 1e-9))
        if np.array_equal(new, keep):   # the same chips again: the same fit
            break
        keep = new
    g = np.empty((n, 2))
    if len(c) > 3:
        g[:, 0] = c[1] + 2 * c[3] * x + c[4] * y
        g[:, 1] = c[2] + c[4] * x + 2 * c[5] * y
    else:
        g[:, 0], g[:, 1] = c[1], c[2]
    return g / sc


@dataclass
class Pass1:
    r: np.ndarray          # (m, P) float32 edge offset from the seed line, along q
    info: np.ndarray       # (m, P) 1 for a usable point, 0 otherwise
    level_b: np.ndarray    # (n,) per chip, at the chip centre's lighting
    level_c: np.ndarray
    noise: float
    blur: float            # edge σ (PSF and pixel), px
    gradient: np.ndarray   # (n, 2) lighting gradient of log level at each chip, 1/px


def pass1(pr: Profiles, n: int, cx, cy, blur_guess: float, gradient=None, fit_gradient: bool = True,
          blur_known: bool = False) -> Pass1:
    """Levels, noise and blur, and one edge per profile by the area method. blur_known: the
    caller's blur_guess (edge σ) was measured on a whole frame: keep it rather than measure it
    again on these few chips."""
    K, L, S = pr.K, pr.L, pr.S
    vw = pr.valid.astype(np.float32)
    w_end = vw[None] if pr.smask is None else pr.smask[:2] * vw[None]
    w_in = vw[None] if pr.smask is None else pr.smask[L - 2:] * vw[None]
    inner, _, nin = _side_stats(S[L - 2:], w_in)
    outer, var_out, nout = _side_stats(S[:2], w_end, var=True)
    # per chip: the median of its four sides (a speck of dust spoils one side, not the chip)
    lb, lc = _chip_median(outer, nout, n), _chip_median(inner, nin, n)
    if gradient is not None:
        g = _gradients(gradient, n)
    elif fit_gradient:
        # the brighter of background and chip carries the lighting best (dark field: the chips)
        g = fit_light_gradient(lb if median(lb) > 0.5 * median(lc) else lc, cx, cy)
    else:
        g = np.zeros((n, 2))
    noise = _noise_from_sides(var_out, nout)
    B = lb.repeat(4).astype(np.float32)[:, None]
    A = np.maximum(lc - lb, 1e-6).repeat(4).astype(np.float32)[:, None]
    f = _light(pr, g)
    if f is not None:
        B, A = B * f, A * f
    Sf = S if pr.smask is None else np.where(pr.smask, S, B[None])
    # area method: the normalised samples sum to L − ½ − e (e in sample index units)
    e = (np.float32(L - 0.5) + L * B / A) - Sf.sum(0, dtype=np.float32) / A
    r = pr.frac + pr.dirq.astype(np.float32)[:, None] * (e - np.float32(K))
    info = (pr.valid & (np.abs(e - K) < K - 1.0)).astype(np.float32)
    if blur_known:
        return Pass1(r, info, lb, lc, noise, blur_guess, g)
    # blur from the transition width over a sample of sides: Σ n(1 − n)·h = s/√π, and noise
    # takes (σ/A)² off every sample's n(1 − n) on average (E[n²] = n̄² + var): put it back
    m = min(len(pr.h), 160)
    nrm = (Sf[:, :m] - B[None, :m]) / A[None, :m]
    width = (nrm * (1.0 - nrm)).sum(0) + L * (noise / A[:m]) ** 2
    sel = (info[:m] > 0) & (np.abs(e[:m] - K) < K - 2.5)
    blur = float(np.sqrt(np.pi) * median((width * pr.h[:m, None])[sel])) if sel.any() else blur_guess
    if not np.isfinite(blur) or blur <= 0.3:
        blur = blur_guess
    return Pass1(r, info, lb, lc, noise, blur, g)


@dataclass
class Pass2:
    """Edge points of pass 2, one per group of GROUP neighbouring profiles, as offsets from the
    side lines it started from."""

    r: np.ndarray          # (m, G) float32 edge offset from the start line, along q
    info: np.ndarray       # (m, G) float32 inverse variance along q (0: no point)
    t: np.ndarray          # (m, G) float32 side-axis coordinate (from the side's middle)
    n: np.ndarray          # (m, G) profiles in the group


def _matched_sums(S: np.ndarray, x: np.ndarray, e0: np.ndarray, hc: np.ndarray, K: int):
    """Σφᵢ·Sᵢ, Σφᵢ and Σφᵢ² per profile for φᵢ = exp(−(e0 + (i − K)·hc)²), without building
    φ per sample: φᵢ = exp(−e0²)·xʲ·cⱼ with x = exp(−2·e0·hc), cⱼ = exp(−(j·hc)²), j = i − K,
    so each sum is a polynomial in x, evaluated by Horner's rule on (sides, slots) arrays."""
    f32 = np.float32
    L = 2 * K + 1
    x2 = x * x
    cj = [np.exp(-(f32(i - K) * hc) ** 2) for i in range(L)]      # (m, 1) each
    acc_s = cj[L - 1] * S[L - 1]
    acc_1 = np.empty_like(x)
    acc_1[:] = cj[L - 1]
    acc_2 = np.empty_like(x)
    acc_2[:] = cj[L - 1] ** 2
    for i in range(L - 2, -1, -1):
        acc_s *= x
        acc_s += cj[i] * S[i]
        acc_1 *= x
        acc_1 += cj[i]
        acc_2 *= x2
        acc_2 += cj[i] ** 2
    scale = np.exp(-e0 * e0 + f32(2 * K) * e0 * hc)                # exp(−e0²)·x^−K
    return acc_s * scale, acc_1 * scale, acc_2 * (scale * scale)


def _half_window(sphi: np.ndarray, x: np.ndarray, e0: np.ndarray, hc: np.ndarray, K: int) -> np.ndarray:
    """Σφᵢ·Φᵢ over the window, for the model's step Φ at the start edge.

    Over all samples Σφ·(Φ − ½) vanishes while the samples are dense across the edge (an odd
    function on a lattice of step hc ≲ 0.8; matched() sums sharper edges exactly), so over the
    window it is minus the samples just outside it, where Φ is 0 or 1 to within 0.6 %:
    Σ_window φΦ = ½·(Σ_window φ − Σ_{j>K} (φⱼ − φ₋ⱼ)). Three samples on each side are enough
    (the next ones weigh < 1e-5). With this the window can be as narrow as the information
    allows, whatever the edge's sub-pixel phase. x: exp(−2·e0·hc), as for _matched_sums."""
    f32 = np.float32
    p = np.exp(f32(-2 * (K + 1)) * e0 * hc)        # x^(K+1)
    q = f32(1.0) / p
    tail = np.zeros(np.broadcast_shapes(e0.shape, hc.shape), f32)
    for j in range(K + 1, K + 4):
        tail += np.exp(-(f32(j) * hc) ** 2) * (p - q)
        p, q = p * x, q / x
    return f32(0.5) * (sphi - np.exp(-e0 * e0) * tail)


def _sample_u(e0: np.ndarray, hc: np.ndarray, K: int) -> np.ndarray:
    """(2K + 1, ...) u of every sample of windows whose middle sample is at e0, in steps hc
    (u: inward distance over σ√2, so that φ = exp(−u²) and the step is Φ = ndtr(√2·u))."""
    i = np.arange(2 * K + 1, dtype=np.float32) - np.float32(K)
    return hc[None] * i.reshape((-1,) + (1,) * hc.ndim) + e0[None]


# Abramowitz & Stegun 7.1.26: erfc(z) = t·P(t)·exp(−z²), t = 1/(1 + p·z), z ≥ 0, within 1.5e-7
_AS_P = np.float32(0.3275911)
_AS_A = tuple(np.float32(v) for v in (0.254829592, -0.284496736, 1.421413741, -1.453152027, 1.061405429))


def upper_tail(x: np.ndarray) -> np.ndarray:
    """1 − Φ(x) of float32 x, to 3e-7: a quarter of scipy's ndtr time (13 ns a value), cheap
    enough to take over whole arrays instead of picking the few values that matter."""
    f32 = np.float32
    z = np.abs(x) * f32(1 / np.sqrt(2))
    t = f32(1) / (f32(1) + _AS_P * z)
    p = _AS_A[4] * t
    for a in _AS_A[3::-1]:
        p += a
        p *= t
    y = f32(0.5) * p * np.exp(-z * z)
    return y + (x < 0) * (f32(1) - f32(2) * y)


def falloff(d_end: np.ndarray, s: float) -> np.ndarray:
    """The neighbouring side's blurred step at distance d_end (px, float32) inside a side's end:
    the share of the chip's level left there, Φ(d_end / σ)."""
    return 1 - upper_tail(d_end * np.float32(1.0 / s))


GROUP = 4   # profiles pooled into one edge point: the line fit then handles a quarter of the points


@dataclass
class Matched:
    """What pass 2 needs of the samples and levels, whatever the corners' fall-off."""

    num_b: np.ndarray      # (m, P) Σφ·S minus the background's share, B·Σφ
    half: np.ndarray       # (m, P) Σφ·Φ of the model per unit chip level (about ½·Σφ)
    den: np.ndarray        # (m, P) Σφ²
    Ac: np.ndarray         # (m, P) or (m, 1) chip contrast at each profile (lighting, no fall-off)
    kinfo: np.ndarray      # (m, 1) information per unit (A²·Σφ²)
    rscale: np.ndarray     # (m, 1) from the normalised step to the edge offset along q
    Bc: np.ndarray         # (m, P) or (m, 1) background at each profile (lighting; × columns in bundles)
    e0: np.ndarray         # (m, P) u of each window's middle sample (_sample_u)
    hc: np.ndarray         # (m, 1) step of u from sample to sample
    plain: tuple | None = None   # bundles: (r, info) of pass 2 without any fall-off (both solves share it)


def _bundle_step(num_b, half, den, Ac, valid, nsum, kinfo, rscale):
    """The matched-filter step and information of bundles (Ac: the chip level times the
    columns' summed fall-off)."""
    # masks as 0/1 factors: np.where costs six times a multiplication on float32 arrays
    ok = (valid & (Ac > 0)).astype(np.float32)
    Acd = Ac * ok + (1 - ok)               # 1 where there is no point: the quotient stays finite
    r = (num_b - Ac * half) / (Acd * den) * rscale * ok
    info = Ac * Ac * den * kinfo / np.maximum(nsum, 1) * ok
    return r, info


def matched(pr: Profiles, p1: Pass1) -> Matched:
    """The matched-filter sums of every profile (Σφ·S, Σφ, Σφ² and, for profiles cut by the
    frame, Σφ·(Φ − ½)) and the levels: everything of pass 2 that reads the samples."""
    f32 = np.float32
    s, K, h, dirq = p1.blur, pr.K, pr.h, pr.dirq
    c = 1.0 / (s * np.sqrt(2.0))                      # u = distance/(σ√2), so that φ = exp(−u²)
    hc = (h * c).astype(f32)[:, None]
    e0 = (pr.frac * (dirq * h * c).astype(f32)[:, None])
    x = np.exp(f32(-2.0) * e0 * hc)
    num, sphi, den = _matched_sums(pr.S, x, e0, hc, K)
    half = _half_window(sphi, x, e0, hc, K)
    sharp = (hc[:, 0] > LATTICE_EXACT_HC).nonzero()[0]
    if len(sharp):
        # a sharp edge: too few samples across it for Σφ·(Φ − ½) to vanish on the lattice (it
        # would leave an offset that follows the sub-pixel phase, 0.003 px at blur 0.7 and 0.03
        # px at 0.5): the exact sum, sample by sample
        u = _sample_u(e0[sharp], hc[sharp], K)
        half[sharp] = (np.exp(-u * u) * ndtr(u * f32(np.sqrt(2.0)))).sum(0)
    if pr.smask is not None:
        # profiles cut by the frame: sum over the samples inside only, and since the window is
        # no longer symmetric about the edge, keep the exact Σφ·(Φ − ½) term of the model
        cut = pr.valid & ~pr.smask.all(0)
        j = np.nonzero(cut)
        u = _sample_u(e0[j], np.broadcast_to(hc, cut.shape)[j], K)
        msk = pr.smask[:, j[0], j[1]]
        phi = np.exp(-u * u) * msk
        num[j] = (phi * pr.S[:, j[0], j[1]]).sum(0)
        sphi[j] = phi.sum(0)
        den[j] = (phi * phi).sum(0)
        half[j] = (phi * ndtr(u * f32(np.sqrt(2.0)))).sum(0)
    # levels at each profile: lighting gradient (the fall-off near the corners comes in pass2)
    Ac = np.maximum(p1.level_c - p1.level_b, 1e-6).repeat(4).astype(f32)[:, None]
    Bc = p1.level_b.repeat(4).astype(f32)[:, None]
    f = _light(pr, p1.gradient)
    if f is not None:
        Ac, Bc = Ac * f, Bc * f
    if pr.nsum is not None:
        Bc = Bc * pr.nsum                              # bundles: n columns summed
    noise = max(p1.noise, NOISE_FLOOR * median(p1.level_c - p1.level_b), 1e-6)
    kinfo = (h * h / (2 * np.pi * noise ** 2 * s * s)).astype(f32)[:, None]
    rscale = (f32(-s * SQRT2PI) * (dirq / h).astype(f32))[:, None]
    num_b = num - Bc * sphi
    plain = None if pr.nsum is None else _bundle_step(num_b, half, den, Ac * pr.nsum, pr.valid, pr.nsum, kinfo, rscale)
    return Matched(num_b, half, den, Ac, kinfo, rscale, Bc, e0, hc, plain)


SLANT_EXACT_PX = 0.2   # profiles whose window runs further along the side get the fall-off per sample


def _slanted_corners(pr: Profiles, mf: Matched, s: float, j, tcs, hl, hg, s1p, a2d) -> None:
    """Matched-filter sums of the profiles j near a corner whose window runs along the side
    (steep sides): the fall-off g is taken at each sample's own place along the side, and the
    samples weighed by g·φ (the model's derivative), so these profiles can reach the corners.
    Writes their A·num' and A²·den into s1p and a2d."""
    f32 = np.float32
    K, L = pr.K, pr.L
    r, k = j
    u = _sample_u(mf.e0[j], mf.hc[r, 0], K)
    i = np.arange(L, dtype=f32)[:, None] - f32(K)
    dq = pr.frac[j][None] + pr.dirq[r].astype(f32)[None] * i          # sample q minus the line's q
    tau = tcs[j][None] / hg[r].astype(f32)[None] + dq * (pr.b0[r] * pr.h[r]).astype(f32)[None]
    g = falloff(hl[r].astype(f32)[None] - np.abs(tau), s)
    phi = np.exp(-u * u)
    if pr.smask is not None:
        phi = phi * pr.smask[:, r, k]
    A = np.broadcast_to(mf.Ac, s1p.shape)[j]
    B = np.broadcast_to(mf.Bc, s1p.shape)[j]
    gphi = g * phi
    w1 = (gphi * (pr.S[:, r, k] - B[None])).sum(0)
    mm = (gphi * g * ndtr(u * f32(np.sqrt(2.0)))).sum(0)
    qq = (gphi * gphi).sum(0)
    s1p[j] = A * w1 - A * A * mm
    a2d[j] = A * A * qq


FALLOFF_REACH_SIGMA = 4.0   # the corners' fall-off is modelled this many edge σ from a side's end


def _pass2_bundles(pr: Profiles, mf: Matched, s: float, hl, dmid, hg) -> Pass2:
    """pass2 for bundles: every bundle as if no fall-off, once per Matched; then the bundles
    near the sides' ends (pr.zone) again with the fall-off taken column by column."""
    f32 = np.float32
    z = pr.zone
    zt = z.t if dmid is None else z.t - dmid.astype(f32)[:, None]
    d_end = hl.astype(f32)[:, None] - np.abs(zt) / hg.astype(f32)[:, None]
    # 1 − Φ: what the fall-off takes (nothing on columns past the side's end, and below 3e-5
    # beyond its reach: left out so that the far bundles match the plain step exactly)
    lack = upper_tail(d_end * f32(1.0 / s)) * ((d_end < FALLOFF_REACH_SIGMA * s) * z.valid)
    gsum = z.nsum - _pool(lack.reshape(z.nsum.shape + (z.bundle,)))
    Az = mf.Ac * gsum if mf.Ac.shape[1] == 1 else mf.Ac.ravel()[z.flat] * gsum

    def at(x):
        return x.ravel()[z.flat]

    rz, iz = _bundle_step(at(mf.num_b), at(mf.half), at(mf.den), Az, at(pr.valid), z.nsum, mf.kinfo, mf.rscale)
    r, info = mf.plain[0].copy(), mf.plain[1].copy()
    r.ravel()[z.flat.ravel()] = rz.ravel()
    info.ravel()[z.flat.ravel()] = iz.ravel()
    return Pass2(r, info, pr.tc, pr.nsum)


def pass2(pr: Profiles, p1: Pass1, mf: Matched | None = None, ends=None) -> Pass2:
    """One matched-filter step per profile from the given side lines, pooled in groups.

    The model of a profile is B + A·g·Φ(u), u the inward distance over the blur σ, g the
    fall-off near the side's ends (the chip is a product of blurred steps). With the start
    line within a few hundredths of a pixel, one Gauss–Newton step is the maximum-likelihood
    edge; Σφ·Φ over the window comes from the samples just outside it (_half_window), so only
    exp() is evaluated per sample, except for sharp edges and the corners of steep sides. Pooling GROUP
    neighbouring profiles with their information as weights loses nothing on a straight side
    (the slope information lost is ~3/L² of it), and a notch still shows as outlying groups.
    mf: matched(pr, p1), when already computed. ends: (half-length, shift of the middle
    along t, |n_q|) of each side for the fall-off g, when a better rectangle than the one
    the profiles were read on is known (default: that one).
    """
    f32 = np.float32
    s, h = p1.blur, pr.h
    mf = matched(pr, p1) if mf is None else mf
    hl, dmid, hg = (pr.half_len, None, h) if ends is None else ends
    if pr.nsum is not None:
        return _pass2_bundles(pr, mf, s, hl, dmid, hg)
    tcs = pr.tc if dmid is None else pr.tc - dmid.astype(f32)[:, None]
    d_end = hl.astype(f32)[:, None] - np.abs(tcs) / hg.astype(f32)[:, None]
    # a profile slanted to the normal runs along the side by up to this over its window
    drift = (np.abs(pr.b0) * h * pr.K).astype(f32)[:, None]
    near = (d_end - drift < FALLOFF_REACH_SIGMA * s) & pr.valid
    Ac = mf.Ac
    slanted = near & (drift > SLANT_EXACT_PX)
    plain = near & ~slanted
    if plain.any():
        gc = np.ones(pr.tc.shape, f32)
        gc[plain] = falloff(d_end[plain], s)
        Ac = Ac * gc
    num = mf.num_b - Ac * mf.half
    # pool: δ = Σ A·num' / Σ A²·den (the information-weighted mean of the profiles' δ)
    m, P = num.shape
    G = -(-P // GROUP)
    pad = G * GROUP - P
    Aw = Ac * pr.valid
    a2d = Aw * Aw * mf.den
    s1p = Aw * num
    if slanted.any():
        _slanted_corners(pr, mf, s, np.nonzero(slanted), tcs, hl, hg, s1p, a2d)
    parts = [s1p, a2d, a2d * pr.tc, pr.valid.astype(f32)]
    if pad:                              # build_profiles(slots_multiple=GROUP) avoids this copy
        parts = [np.pad(x, ((0, 0), (0, pad))) for x in parts]
    s1, s2, st, cnt = (_pool(x.reshape(m, G, GROUP)) for x in parts)
    ok = (s2 > 0).astype(f32)
    s2d = s2 * ok + (1 - ok)
    return Pass2(s1 / s2d * mf.rscale * ok, s2 * mf.kinfo, st / s2d, cnt)
