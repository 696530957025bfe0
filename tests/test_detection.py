"""Chip detection: the pipeline's steps, its flags and its accuracy on simulated frames."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.special import ndtr

from ledloc_gui.core.detection import (CHIPPED, LOW_CONTRAST, MISSHAPEN, PARTIAL, TOUCHING, ImageError,
                                       crb_angle_deg, crb_angle_exact_deg, crb_centre, detect, detect_near, repeatability,
                                       roi_around)
from ledloc_gui.core.detection.segment import _otsu, find_seeds, flatten, to_8bit, to_gray
from ledloc_gui.hardware.sim.scenes import DETECTION_SCALE_UM_PER_PX, detection_station
from ledloc_gui.hardware.sim.station import SimStation

SCALE = DETECTION_SCALE_UM_PER_PX
SIZE = (635 / SCALE, 550 / SCALE)


# ---- scenes --------------------------------------------------------------------------------
def sim_station(seed=1, wafer=None, **camera) -> SimStation:
    return detection_station(seed, camera.pop("width", 400), camera.pop("height", 300), wafer, **camera)


def sim_frame(seed=1, offset_um=(0.0, 0.0), wafer=None, **camera):
    st_ = sim_station(seed, wafer, **camera)
    c0 = np.array(st_.config.wafer.centre_um) + np.asarray(offset_um, float)
    st_.table.move_to(*c0)
    st_.table.wait_idle()
    return st_.frame("accurate")


def truth_arrays(truth, key="chips"):
    c = truth[key]
    return (np.array([d["x"] for d in c]), np.array([d["y"] for d in c]), np.array([d["angle_deg"] for d in c]))


def pair(res, truth, tol=2.0):
    """(truth index, result index) of every true whole chip matched by a whole detection, and
    the whole detections (a false chip is one of these left unmatched)."""
    tx, ty, _ = truth_arrays(truth)
    px, py, _ = truth_arrays(truth, "partial_chips")
    ok = np.flatnonzero(res.whole)
    # a chip the truth calls partial (outline within 2 px of the frame) may still be measured
    # whole: the detector keeps chips down to 1 px from the frame; that is not a false chip
    dp = np.hypot(px[:, None] - res.x[ok][None], py[:, None] - res.y[ok][None])
    ok = ok[~(dp <= tol).any(0)] if len(px) else ok
    d = np.hypot(tx[:, None] - res.x[ok][None], ty[:, None] - res.y[ok][None])
    j = np.argmin(d, 1)
    hit = d[np.arange(len(tx)), j] <= tol
    return np.flatnonzero(hit), ok[j[hit]], ok


def render(shape, chips, background=50.0, level=150.0, blur=0.9, noise=0.0, seed=0, bits=8):
    """Blurred, pixel-integrated rectangles (exact, separable in each chip's frame).
    chips: (cx, cy, angle_deg, width, height[, contrast scale])."""
    H, W = shape
    img = np.full(shape, background, float)
    s = np.sqrt(blur ** 2 + 1 / 12)
    Y, X = np.mgrid[0:H, 0:W].astype(float)
    for c in chips:
        cx, cy, ang, w, h = c[:5]
        k = c[5] if len(c) > 5 else 1.0
        a = np.deg2rad(ang)
        u = (X - cx) * np.cos(a) + (Y - cy) * np.sin(a)
        v = -(X - cx) * np.sin(a) + (Y - cy) * np.cos(a)
        box = (ndtr((w / 2 - u) / s) - ndtr((-w / 2 - u) / s)) * (ndtr((h / 2 - v) / s) - ndtr((-h / 2 - v) / s))
        img += k * (level - background) * box
    if noise:
        img += np.random.default_rng(seed).normal(0, noise, shape)
    full = 255 if bits == 8 else 65535
    scale = 1 if bits == 8 else 256
    return np.clip(np.rint(img * scale), 0, full).astype(np.uint8 if bits == 8 else np.uint16)


# ---- the physical limit ------------------------------------------------------------------
def test_cramer_rao_bound_is_the_design_example():
    sx, sy = crb_centre(60, 52, 100, 2, 0.9)
    assert 0.003 < sx < 0.0045 and 0.003 < sy < 0.0045        # "about 0.004 px per axis"
    assert sx > sy                                          # x comes from the shorter sides
    # rotating by 90° swaps the axes; 4x the noise, 4x the bound
    assert crb_centre(60, 52, 100, 2, 0.9, angle_deg=90) == pytest.approx((sy, sx))
    assert crb_centre(60, 52, 100, 8, 0.9, bits=None)[0] == pytest.approx(4 * crb_centre(60, 52, 100, 2, 0.9, bits=None)[0])
    assert 0.005 < crb_angle_deg(60, 52, 100, 2, 0.9) < 0.012


def test_exact_angle_bound_counts_the_corners():
    # the straight-sides formula leaves out the corners, where a turn moves the two blurred
    # edges against each other: the bound of the whole blurred chip is higher
    straight, exact = crb_angle_deg(60, 52, 100, 2, 0.9), crb_angle_exact_deg(60, 52, 100, 2, 0.9)
    assert 1.04 * straight < exact < 1.15 * straight
    # the softer the edge, the more of each side the corners spoil
    r12 = crb_angle_exact_deg(60, 52, 100, 2, 1.2) / crb_angle_deg(60, 52, 100, 2, 1.2)
    assert r12 > exact / straight
    # long sides: the corners matter less and the two agree
    assert crb_angle_exact_deg(400, 350, 100, 2, 0.9) == pytest.approx(crb_angle_deg(400, 350, 100, 2, 0.9), rel=0.02)
    # an isotropic blur: the bound does not depend on the chip's angle; 2x noise, 2x bound
    assert crb_angle_exact_deg(60, 52, 100, 2, 0.9, angle_deg=45) == pytest.approx(exact, rel=0.01)
    assert crb_angle_exact_deg(60, 52, 100, 4, 0.9, bits=None) == pytest.approx(
        2 * crb_angle_exact_deg(60, 52, 100, 2, 0.9, bits=None), rel=1e-6)


# ---- grey conversion and segmentation ----------------------------------------------------
def test_to_gray_accepts_grey_colour_and_depths():
    g = np.random.default_rng(0).integers(0, 255, (20, 30)).astype(np.uint8)
    assert to_gray(g) is not None and to_gray(g).shape == (20, 30)
    bgr = np.repeat(g[:, :, None], 3, 2)
    assert np.array_equal(to_gray(bgr), g)
    assert to_gray(np.dstack([bgr, np.full_like(g, 255)])).shape == (20, 30)
    assert to_gray(g[:, :, None]).dtype == np.uint8
    assert to_gray(g.astype(np.uint16) * 256).dtype == np.uint16
    assert to_gray(g.astype(np.float64)).dtype == np.float32
    assert to_8bit(g.astype(np.uint16) * 256).max() == 255


@pytest.mark.parametrize("bad, words", [
    (np.zeros(50), "2-D"), (np.zeros((20, 20, 2)), "channels"), (np.zeros((4, 4)), "too small"),
    (np.full((20, 20), np.nan), "NaN"), (np.zeros((0, 0)), "too small")])
def test_bad_arrays_are_refused_with_a_reason(bad, words):
    with pytest.raises(ImageError, match=words):
        detect(bad)


@pytest.mark.parametrize("image", [np.zeros((120, 160), np.uint8), np.full((120, 160), 200, np.uint8),
                                   np.random.default_rng(3).normal(80, 3, (120, 160)).clip(0, 255).astype(np.uint8)])
def test_an_image_without_chips_gives_an_empty_result(image):
    for size in (None, (30, 26)):
        res = detect(image, size)
        assert len(res) == 0 and res.chips() == []


def test_otsu_threshold_and_class_means():
    hist = np.zeros(256)
    hist[50], hist[150] = 700, 300
    t, m0, m1, spread = _otsu(hist)
    assert 50 <= t < 150 and m0 == 50 and m1 == 150 and spread == 0


def test_flattening_removes_a_strong_lighting_gradient():
    img = render((240, 320), [(100, 120, 0, 40, 34), (220, 120, 0, 40, 34)])
    ramp = (np.linspace(0, 60, 320)[None, :] + np.zeros((240, 1))).astype(np.uint8)
    half = cv2_half(np.clip(img.astype(int) + ramp, 0, 255).astype(np.uint8))
    flat = flatten(half, 40)
    bg = flat[flat < 60]
    assert bg.size and np.ptp(np.percentile(bg, [5, 95])) < 12       # was 60 grey levels across


def test_flattening_leaves_an_even_background_alone_but_not_a_gradient():
    # the first look at eighth resolution may skip the work only where the lighting is even
    img = render((240, 320), [(100, 120, 0, 40, 34), (220, 120, 0, 40, 34)], noise=2.0, seed=5)
    half = cv2_half(img)
    assert flatten(half, 40, tolerance=10) is half
    ramp = np.linspace(0, 60, 320)[None, :] + np.zeros((240, 1))
    half = cv2_half(np.clip(img + ramp, 0, 255).astype(np.uint8))
    flat = flatten(half, 40, tolerance=10)
    assert flat is not half and np.ptp(np.percentile(flat[flat < 60], [5, 95])) < 12


def test_flattening_keeps_a_chip_cut_by_the_frame_corner():
    # a chip cut by a frame corner is no bigger than the opening's window: it must not pass
    # for background, or flattening erases it and what is left looks like a small whole chip
    img = render((240, 320), [(100, 100, 0, 60, 52), (294, 212, 0, 60, 52)], noise=5.0, seed=2)
    half = cv2_half(img)
    flat = flatten(half, 60)
    corner = flat[-10:, -12:]                      # inside the cut chip
    assert np.median(corner) > 0.7 * (np.median(flat[40:60, 40:60]))


def test_a_chip_cut_by_the_frame_corner_is_partial_not_a_false_chip():
    lit = np.linspace(0, 30, 320)[None, :] + np.zeros((240, 1))          # enough shading to flatten
    img = render((240, 320), [(100, 100, 0, 60, 52), (205, 100, 0, 60, 52), (292, 216, 0, 60, 52)],
                 noise=5.0, seed=4)
    img = np.clip(img + lit, 0, 255).astype(np.uint8)
    res = detect(img, (60, 52))
    whole = np.flatnonzero(res.whole)
    assert len(whole) == 2 and np.all(res.x[whole] < 250)
    cut = np.flatnonzero((res.flags & PARTIAL) != 0)
    assert len(cut) == 1 and res.x[cut[0]] > 270 and res.y[cut[0]] > 195


def cv2_half(img):
    from ledloc_gui.core.detection.segment import _half

    return _half(img)


def test_seeds_keep_chips_drop_dust_and_flag_the_border():
    img = render((200, 300), [(80, 100, 2, 60, 52), (190, 100, -1, 60, 52), (280, 100, 0, 60, 52),
                              (140, 30, 0, 3, 3), (40, 170, 0, 5, 4)])
    seeds = find_seeds(img, (60, 52))
    assert len(seeds) == 3                          # two whole chips and one cut by the border
    assert sorted(seeds.flags.tolist()) == [0, 0, PARTIAL]
    whole = seeds.flags == 0
    o = np.argsort(seeds.cx[whole])
    assert np.allclose(seeds.cx[whole][o], [80, 190], atol=1.5)
    # a seed only needs its corners within about a pixel and a half
    assert np.all(30 * np.abs(seeds.theta[whole][o] - np.deg2rad([2, -1])) < 1.6)
    assert np.allclose(2 * seeds.half_w[whole], 60, atol=3) and np.allclose(2 * seeds.half_h[whole], 52, atol=3)



def test_bounding_boxes_of_all_contours_match_opencv():
    import cv2

    from ledloc_gui.core.detection.segment import _bounding_boxes

    rng = np.random.default_rng(4)
    img = (rng.random((120, 160)) > 0.93).astype(np.uint8) * 255       # specks, lines, single pixels
    img[20:60, 30:90] = 255
    cs, _ = cv2.findContours(img, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    x, y, w, h = _bounding_boxes(cs)
    for k, c in enumerate(cs):
        if len(c) >= 3:
            assert (x[k], y[k], w[k], h[k]) == cv2.boundingRect(c)
        else:
            assert w[k] * h[k] == 0
    assert all(len(v) == 0 for v in _bounding_boxes(()))


def test_histogram_and_areas_match_their_plain_definitions():
    import cv2

    from ledloc_gui.core.detection.segment import _areas, _hist

    rng = np.random.default_rng(5)
    for shape in [(9, 12), (10, 13), (31, 8), (8, 31)]:             # odd and even widths
        img = rng.integers(0, 256, shape).astype(np.uint8)
        assert np.array_equal(_hist(img), np.bincount(img[::2, ::2].ravel(), minlength=256))
    img = (cv2.GaussianBlur(rng.random((120, 160)), (0, 0), 2.0) > 0.5).astype(np.uint8) * 255
    cs, _ = cv2.findContours(img, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    lens = np.array([len(c) for c in cs])
    assert len(cs) > 5 and np.array_equal(_areas(cs, lens), [cv2.contourArea(c) for c in cs])


# ---- accuracy against the simulator --------------------------------------------------------
def test_every_whole_chip_found_at_sub_pixel_accuracy():
    img, truth = sim_frame(1, (137.0, -59.0))
    res = detect(img, SIZE)
    ti, ri, ok = pair(res, truth)
    assert len(ti) == len(truth["chips"]) >= 12          # recall 100 %
    assert len(ok) == len(ti)                            # no false whole chips
    tx, ty, ta = truth_arrays(truth)
    ex, ey = res.x[ri] - tx[ti], res.y[ri] - ty[ti]
    assert np.abs(ex).max() < 0.02 and np.abs(ey).max() < 0.02
    assert np.sqrt(np.mean(ex ** 2 + ey ** 2)) < 0.01    # CRB ≈ 0.005 px radial here
    assert np.abs(res.angle_deg[ri] - ta[ti]).max() < 0.05
    tw = np.array([c["width"] for c in truth["chips"]])[ti]
    assert np.abs(res.width[ri] - tw).max() < 0.05
    assert np.all(res.flags[ri] == 0)
    # the standard errors it reports are the right size
    assert 0.002 < np.median(res.sigma_x[ri]) < 0.008
    assert res.noise_sigma == pytest.approx(2.0, rel=0.15) and res.blur_px == pytest.approx(0.9, abs=0.1)


@pytest.mark.parametrize("noise", [2.0, 10.0])
def test_edge_blur_is_measured_without_bias_even_in_heavy_noise(noise):
    # noise takes σ²/A² off each sample's n(1 − n): the blur (which sets the matched filter and
    # the corners' fall-off) must put it back, not take it off twice (0.5 px for 0.9 at σ 10)
    img, truth = sim_frame(6, (30.0, -40.0), read_noise=noise, width=640, height=512)
    res = detect(img, SIZE)
    assert res.blur_px == pytest.approx(0.9, rel=0.05)
    assert res.noise_sigma == pytest.approx(noise, rel=0.1)


@pytest.mark.parametrize("noise", [2.0, 5.0])
def test_noise_is_measured_without_bias(noise):
    # the median of the sides' background variances, each about its own mean of ~20 samples,
    # is 5 % low in σ unless both are corrected (n − 1, and the χ² median)
    img, _ = sim_frame(6, (30.0, -40.0), read_noise=noise, width=1280, height=1024)
    res = detect(img, SIZE)
    assert res.noise_sigma == pytest.approx(np.sqrt(noise ** 2 + 1 / 12), rel=0.02)    # + 8-bit rounding


def test_the_fast_upper_tail_matches_scipy():
    from ledloc_gui.core.detection.edges import upper_tail

    x = np.linspace(-9, 9, 200001).astype(np.float32)
    got = upper_tail(x)
    assert got.dtype == np.float32 and got.shape == x.shape
    assert np.abs(got - ndtr(-x.astype(np.float64))).max() < 5e-7
    assert upper_tail(np.float32([0.0]))[0] == pytest.approx(0.5, abs=1e-7)


@pytest.mark.parametrize("blur, angle", [(0.9, 0.3), (1.5, 2.0)])
def test_corner_fall_off_of_bundles_equals_the_column_by_column_model(monkeypatch, blur, angle):
    # pass 2 models the fall-off only in the bundles near the ends of each side (EndZone);
    # every column of every side, modelled one by one, must give the same steps
    import ledloc_gui.core.detection as detection

    calls = []

    def spy(pr, p1, mf=None, ends=None):
        out = detection.edges.pass2(pr, p1, mf, ends)
        calls.append((pr, p1, mf, ends, out))
        return out

    monkeypatch.setattr(detection, "pass2", spy)
    img, _ = sim_frame(11, (40.0, 25.0), blur_px=blur, wafer=dict(rotation_deg=angle))
    detect(img, SIZE)
    assert len(calls) == 2 and calls[1][3] is not None          # as read, then with the ends re-placed
    for pr, p1, mf, ends, out in calls:
        assert pr.nsum is not None and pr.zone.flat.shape[1] < pr.nsum.shape[1]   # bundles, a real zone
        m, P = pr.nsum.shape
        hl, dmid, hg = (pr.half_len, np.zeros(m), pr.h) if ends is None else ends
        first = pr.tc[:, 0] - 0.5 * (pr.nsum[:, 0] - 1)         # t of each side's first column
        t = first[:, None] + np.arange(4 * P)
        inside = np.arange(4 * P) < pr.nsum.sum(1)[:, None]
        d_end = hl[:, None] - np.abs(t - dmid[:, None]) / hg[:, None]
        lack = np.where(d_end < 4 * p1.blur, 1 - ndtr(d_end / p1.blur), 0) * inside    # 4 σ: < 3e-5 beyond
        Ac = mf.Ac * (pr.nsum - lack.reshape(m, P, 4).sum(2))
        ok = pr.valid & (Ac > 0)
        r = np.where(ok, (mf.num_b - Ac * mf.half) / np.where(ok, Ac * mf.den, 1) * mf.rscale, 0)
        info = np.where(ok, Ac * Ac * mf.den * mf.kinfo / np.maximum(pr.nsum, 1), 0)
        assert np.abs(out.r - r).max() < 2e-6                   # px
        assert np.allclose(out.info, info, rtol=1e-4, atol=1e-6 * info.max())


def test_the_residual_scale_of_a_side_counts_its_points_only():
    # twice the scatter the noise gives: k ≈ 2 whether or not some of a side's slots are empty
    from ledloc_gui.core.detection.fit import robust_line

    rng = np.random.default_rng(8)
    m, P = 400, 16
    t = np.tile(np.arange(P, dtype=np.float32) - P / 2, (m, 1))
    q = (rng.normal(0, 2, (m, P)) * 0.02).astype(np.float32)
    info = np.full((m, P), 1 / 0.02 ** 2, np.float32)
    info[:200, 8:] = 0
    k = robust_line(t, q, info).k
    assert np.median(k[:200]) == pytest.approx(np.median(k[200:]), rel=0.1)
    assert np.median(k[200:]) == pytest.approx(2.0, rel=0.15)


def test_bundles_of_sides_too_short_for_any_column_give_no_points():
    # a rectangle whose sides are shorter than the corner margin: no bundle anywhere
    from ledloc_gui.core.detection.edges import Pass1, pass2
    from ledloc_gui.core.detection.profiles import build_profiles

    img = np.full((100, 100), 50, np.uint8)
    img[40:60, 40:60] = 150
    one = np.array([0.6])
    pr = build_profiles(img, np.array([50.0]), np.array([50.0]), np.array([0.01]), one, one, 3, margin=1.0,
                        slots_multiple=4, bundle=4, clear_corners=False, zone_px=6.0)
    p1 = Pass1(None, None, np.array([50.0]), np.array([150.0]), 2.0, 1.0, np.zeros((1, 2)))
    out = pass2(pr, p1)
    assert out.r.shape == (4, 0) and out.info.shape == (4, 0)


def test_prescreened_line_fits_equal_the_robust_fits():
    # sides whose plain fit looks like noise keep it: the robust fit accepts all of their points
    # and so returns the same line; the others (outliers, model errors, empty) take the robust fit
    from ledloc_gui.core.detection.fit import robust_line

    rng = np.random.default_rng(5)
    m, P = 300, 20
    f32 = np.float32
    t = np.tile(np.arange(P, dtype=f32) - f32(P / 2), (m, 1))
    sd = (0.02 * (1 + rng.random((m, P)))).astype(f32)
    # offsets from start lines a few hundredths of a pixel off, as pass 2 gets them
    q = (rng.normal(0, 0.03, (m, 1)) + rng.normal(0, 0.001, (m, 1)) * t + rng.normal(0, 1, (m, P)) * sd).astype(f32)
    info = (1 / sd ** 2).astype(f32)
    q[:30, [3, 11]] += 10 * sd[:30, [3, 11]]                 # a notch: two points far out
    q[30:40] += rng.normal(0, 1.7, (10, P)).astype(f32) * sd[30:40]   # twice the scatter the noise gives
    info[40:45, 15:] = 0                                     # short sides
    info[45] = 0                                             # a side without points
    info[46:48, 2:] = 0                                      # sides of 2 points: a line through them fits
    full, pre = robust_line(t, q, info), robust_line(t, q, info, prescreen=True)
    assert np.array_equal(pre.w > 0, full.w > 0)
    assert (full.w[:30, [3, 11]] == 0).all()                 # the notch is out in both
    for a, b in ((pre.a, full.a), (pre.b, full.b), (pre.sw, full.sw), (pre.stt, full.stt)):
        assert np.allclose(a, b, rtol=1e-5, atol=1e-7)
    assert np.allclose(pre.k[:30], full.k[:30])              # the notched took the robust fit, its k too
    assert pre.k[30:40].mean() > 1.4 and (pre.k[48:] <= 1.25).mean() > 0.9


def test_partial_chips_are_flagged_and_not_usable():
    img, truth = sim_frame(2, (211.0, 97.0))
    res = detect(img, SIZE)
    part = (res.flags & PARTIAL) != 0
    assert part.sum() >= len(truth["partial_chips"]) - 2 > 0
    assert not np.any(res.usable & part)
    px, py, _ = truth_arrays(truth, "partial_chips")
    for x, y in zip(res.x[part], res.y[part]):       # each flagged blob is a chip cut by the border
        assert np.min(np.hypot(px - x, py - y)) < 30


@pytest.mark.parametrize("angle", [5.0, 45.0])
def test_rotated_chips(angle):
    img, truth = sim_frame(3, (50.0, 20.0), wafer=dict(rotation_deg=angle))
    res = detect(img, SIZE)
    ti, ri, ok = pair(res, truth)
    assert len(ti) == len(truth["chips"]) > 5 and len(ok) == len(ti)
    tx, ty, ta = truth_arrays(truth)
    assert np.hypot(res.x[ri] - tx[ti], res.y[ri] - ty[ti]).max() < 0.025
    assert np.abs(res.angle_deg[ri] - ta[ti]).max() < 0.06


def test_steep_sides_are_modelled_up_to_their_corners():
    # at 45° each profile's window runs along the side as it crosses it; the windows reach
    # the corners, so the corners' fall-off must be taken at each sample's own place
    img = render((200, 200), [(100.3, 99.6, 45.0, 60, 52)], bits=16)      # noise-free
    res = detect(img, (60, 52))
    assert len(res) == 1 and res.usable[0]
    assert abs(res.angle_deg[0] - 45.0) < 0.0005            # a profile's own fall-off: ~1e-5°
    assert res.residual[0] < 0.0015                          # the model fits to the corners
    assert np.hypot(res.x[0] - 100.3, res.y[0] - 99.6) < 0.003


@pytest.mark.parametrize("angle", [0.0, 2.0])
def test_sharp_edges_have_no_phase_dependent_offset(angle):
    # at blur 0.5 px a side's window holds too few samples across the edge for the model's sum
    # to be the plain half: summed sample by sample, no offset follows the sub-pixel phase
    for fx, fy in [(0.1, 0.2), (0.37, 0.71), (0.55, 0.05), (0.83, 0.44)]:
        img = render((200, 200), [(100 + fx, 99 + fy, angle, 60, 52)], blur=0.5, bits=16)   # noise-free
        res = detect(img, (60, 52))
        assert np.hypot(res.x[0] - 100 - fx, res.y[0] - 99 - fy) < 0.002          # was up to 0.03 px
        assert abs(res.angle_deg[0] - angle) < 0.002                              # was up to 0.016°


@pytest.mark.parametrize("size, angle", [(6, 0.0), (10, 45.0), (16, 45.0)])
def test_chips_too_small_for_their_edge_windows_are_flagged_not_a_crash(size, angle):
    img = render((80, 80), [(40.3, 39.6, angle, size, size)], noise=1.0)
    res = detect(img, (size, size))
    assert len(res) == 1 and not res.usable[0] and res.flags[0] & MISSHAPEN


def test_same_answer_for_8_bit_16_bit_colour_and_without_size():
    img, truth = sim_frame(4, (-80.0, 33.0))
    ref = detect(img, SIZE)
    ref = ref.select(ref.usable)
    assert len(ref) >= 12
    for other in (detect(img.astype(np.uint16) * 257, SIZE), detect(np.dstack([img] * 3), SIZE),
                  detect(img.astype(np.float32), SIZE), detect(img)):
        other = other.select(other.usable)
        assert len(other) == len(ref)
        assert np.allclose(other.x, ref.x, atol=2e-3) and np.allclose(other.y, ref.y, atol=2e-3)
    assert detect(img).chip_size_px == pytest.approx(SIZE, abs=2.5)


def test_notched_chips_are_flagged_and_still_accurate():
    img, truth = sim_frame(5, (10.0, 10.0), wafer=dict(notched_fraction=1.0, notch_depth_um=(10.0, 31.7)))
    res = detect(img, SIZE)
    ti, ri, ok = pair(res, truth)
    assert len(ti) == len(truth["chips"])
    notched = np.array([c["notched"] for c in truth["chips"]])[ti]
    assert notched.all()
    assert np.mean((res.flags[ri] & CHIPPED) != 0) > 0.9
    tx, ty, _ = truth_arrays(truth)
    assert np.hypot(res.x[ri] - tx[ti], res.y[ri] - ty[ti]).max() < 0.05


def speck(img, x, y, radius, amplitude, blur=0.9):
    """img with a blurred disc added (dust: darker or brighter than what it lies on)."""
    H, W = img.shape
    Y, X = np.mgrid[0:H, 0:W]
    out = img + amplitude * ndtr((radius - np.hypot(X - x, Y - y)) / np.sqrt(blur ** 2 + 1 / 12))
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("x, y", [(110, 70), (80, 54), (50, 90)])
def test_a_bright_speck_on_an_edge_is_no_chipping_a_dark_one_is(x, y):
    # chipping takes material away: the edge moves in. A bright speck moves it out; the fit
    # leaves it out either way, and the chip is measured as without it
    img = render((160, 220), [(80, 80, 0.4, 60, 52), (150, 80, -0.3, 60, 52)], noise=1.0, seed=3).astype(float)
    for amplitude, chipped in ((60, False), (-60, True)):
        res = detect(speck(img, x, y, 1.5, amplitude), (60, 52))
        assert len(res) == 2 and res.whole.all()
        assert ((res.flags & CHIPPED) != 0).tolist() == [chipped, False]
        assert abs(res.x[0] - 80) < 0.01 and abs(res.y[0] - 80) < 0.01


def test_dust_makes_no_false_chips():
    img, truth = sim_frame(6, (0.0, 0.0), wafer=dict(dust_per_mm2=8.0))
    res = detect(img, SIZE)
    ti, ri, ok = pair(res, truth)
    assert len(ti) == len(truth["chips"]) and len(ok) == len(ti)
    tx, ty, _ = truth_arrays(truth)
    assert np.hypot(res.x[ri] - tx[ti], res.y[ri] - ty[ti]).max() < 0.05


def test_lighting_gradient_is_measured_and_divided_out():
    img, truth = sim_frame(7, (0.0, 0.0), lighting_gradient=(0.08, -0.05))
    res = detect(img, SIZE)
    assert res.gradient == pytest.approx([0.08 / 400, -0.05 / 300], abs=3e-5)
    ti, ri, _ = pair(res, truth)
    tx, ty, _ = truth_arrays(truth)
    assert abs(np.mean(res.x[ri] - tx[ti])) < 0.004 and abs(np.mean(res.y[ri] - ty[ti])) < 0.004


# ---- flags on hand-made scenes -------------------------------------------------------------
def test_touching_chips_are_flagged_not_positioned():
    img = render((160, 260), [(70, 80, 0, 60, 52), (129, 80, 0, 60, 52), (210, 80, 0, 60, 52)], noise=1.0)
    res = detect(img, (60, 52))
    touching = (res.flags & TOUCHING) != 0
    assert touching.sum() == 1 and abs(res.x[touching][0] - 99.5) < 3
    assert res.usable.sum() == 1 and abs(res.x[res.usable][0] - 210) < 0.05


def test_low_contrast_and_misshapen_chips_are_flagged():
    img = render((160, 360), [(60, 80, 0, 60, 52), (150, 80, 0, 60, 52, 0.6), (250, 80, 0, 70, 52),
                              (320, 80, 0, 40, 46)], noise=1.0)
    res = detect(img, (60, 52))
    order = np.argsort(res.x)
    flags = res.flags[order]
    assert flags[0] == 0
    assert flags[1] & LOW_CONTRAST and not flags[1] & MISSHAPEN
    assert flags[2] & MISSHAPEN and flags[3] & MISSHAPEN
    assert res.x[order][1] == pytest.approx(150, abs=0.05)      # still measured, only flagged


@settings(max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(fx=st.floats(0, 1), fy=st.floats(0, 1), angle=st.floats(-8, 8), w=st.floats(40, 70),
       aspect=st.floats(0.7, 1.0), blur=st.floats(0.7, 1.5))
def test_single_chip_any_phase_angle_and_size(fx, fy, angle, w, aspect, blur):
    # 16-bit with a little noise (0.3 grey level): the bound is then below 0.001 px, so what is
    # left is the estimator's own error (pixel phase, window, corners)
    cx, cy, h = 60 + fx, 55 + fy, w * aspect
    img = render((112, 124), [(cx, cy, angle, w, h)], blur=blur, noise=0.3, seed=int(fx * 1e6), bits=16)
    res = detect(img, (w, h))
    assert res.usable.sum() == 1
    k = int(np.flatnonzero(res.usable)[0])
    assert abs(res.x[k] - cx) < 0.004 and abs(res.y[k] - cy) < 0.004
    assert abs(res.angle_deg[k] - angle) < 0.02
    assert abs(res.width[k] - w) < 0.06 and abs(res.height[k] - h) < 0.06


# ---- region of interest and repeatability ----------------------------------------------------
def test_roi_mode_finds_the_chip_at_the_localization_point():
    img, truth = sim_frame(8, (311.0, -207.0))
    full = detect(img, SIZE)
    centre = ((img.shape[1] - 1) / 2, (img.shape[0] - 1) / 2)
    near, k = detect_near(img, centre, SIZE, pitch_px=(760 / SCALE, 680 / SCALE),
                          blur_px=full.blur_px, gradient=full.gradient)
    j = full.nearest(centre)
    assert k is not None and j is not None
    assert near.blur_px == pytest.approx(full.blur_px, abs=1e-9)    # the whole frame's blur, not 1 chip's
    assert near.x[k] == pytest.approx(full.x[j], abs=2e-3) and near.y[k] == pytest.approx(full.y[j], abs=2e-3)
    x, y, w, h = roi_around(centre, SIZE, img.shape, (760 / SCALE, 680 / SCALE))
    assert w < img.shape[1] and h < img.shape[0]
    # chips cut by the region's border are partial there, and never the answer
    assert np.all((near.flags[near.usable] & PARTIAL) == 0)
    assert all(x - 1 <= cx <= x + w and y - 1 <= cy <= y + h for cx, cy in zip(near.x, near.y))


def test_roi_outside_the_image_is_refused():
    img, _ = sim_frame(8)
    with pytest.raises(ValueError, match="region of interest"):
        detect(img, SIZE, roi=(1000, 1000, 50, 50))


def test_repeatability_of_a_still_scene():
    st_ = sim_station(9)
    frames = [detect(st_.frame("accurate")[0], SIZE) for _ in range(5)]
    rep = repeatability(frames, scale_um_per_px=SCALE)
    assert len(rep.x) >= 10
    s = rep.summary()
    assert 0.001 < s["std_x_px"] < 0.01 and 0.001 < s["std_y_px"] < 0.01      # near the CRB (0.0036)
    assert s["std_x_um"] == pytest.approx(s["std_x_px"] * SCALE)
    with pytest.raises(ValueError):
        repeatability(frames[:1])


def test_wrong_chip_size_says_what_the_blobs_measure():
    img, _ = sim_frame(10)
    res = detect(img, (150, 130))
    assert len(res) == 0 and res.chips() == []
    assert res.warnings and "60 x 52" in res.warnings[0]
    with pytest.raises(ValueError, match="too small"):
        detect(img, (3, 3))
    with pytest.raises(ValueError, match="two numbers"):
        detect(img, "big")


def test_chips_inside_a_bright_outline_are_found():
    """A bright closed outline round the chips (a fixture's edge, a reflection, chips joined in
    a loop) makes them holes of one blob: they must still be found, and the outline be no chip."""
    img, truth = sim_frame(1, (137.0, -59.0))
    ref = detect(img, SIZE)
    ringed = img.copy()
    hi = np.percentile(img, 99.5)
    H, W = img.shape[:2]
    for sl in (np.s_[5:9, 5:W - 5], np.s_[H - 9:H - 5, 5:W - 5], np.s_[5:H - 5, 5:9], np.s_[5:H - 5, W - 9:W - 5]):
        ringed[sl] = hi
    res = detect(ringed, SIZE)
    ti, ri, ok = pair(res, truth)
    inside = [k for k, c in enumerate(truth["chips"]) if 12 < c["x"] < W - 13 and 12 < c["y"] < H - 13]
    assert len(inside) >= 8 and set(inside) <= set(ti.tolist())
    assert len(ok) == len(ti), "the outline is no chip"
    assert int(res.whole.sum()) >= len(inside) and int(ref.whole.sum()) >= len(inside)


def test_a_bright_speck_in_a_dark_spot_on_a_chip_is_no_chip_of_its_own():
    """Every outer boundary is a blob now, those inside a hole too: a dark spot on a chip (a
    hole in its blob) with a bright speck in it gives a blob inside the chip, which must be
    dropped as debris, not measured as a chip nor spoil the chip around it."""
    import cv2

    W, H = SIZE
    chips = [(100.0 + 1.3 * W * i, 90.0 + 1.3 * H * j, 0.4, W, H) for i in range(3) for j in range(2)]
    clean = render((260, 420), chips, noise=1.0)
    img = clean.copy()
    cx, cy = int(chips[0][0]), int(chips[0][1])
    cv2.circle(img, (cx, cy), 12, 50, -1)            # a dark spot, background grey, inside chip 0
    cv2.circle(img, (cx, cy), 4, 150, -1)            # and a bright speck in it
    res = detect(img, SIZE)
    assert int(res.whole.sum()) == len(chips), "no extra chip, none lost"
    d = np.hypot(res.x - chips[0][0], res.y - chips[0][1])
    k = int(np.argmin(d))
    assert d[k] < 0.5 and res.whole[k]


def test_a_float_image_in_huge_units_is_measured_as_the_same_image():
    """float32 squares of levels near 1e18 overflow in the edge statistics: such an image is
    scaled by a power of two first (exact: the edges do not move), without a warning."""
    import warnings

    img, _ = sim_frame(5, (0.0, 0.0))
    ref = detect(img, SIZE)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        big = detect(img.astype(np.float32) * np.float32(3e17), SIZE)
    ok = ref.usable
    assert np.array_equal(big.usable, ok) and ok.sum() > 5
    assert np.abs(big.x[ok] - ref.x[ok]).max() < 1e-4 and np.abs(big.y[ok] - ref.y[ok]).max() < 1e-4
