"""The accurate renderer draws chips where the analytic projection puts them."""

import numpy as np
import pytest

from ledloc_gui.hardware.sim.render import expose, scene_accurate
from simhelpers import intensity_centroid, projected_outline_centre, random_view_offsets, single_chip_station

NO_DUST = np.zeros((0, 4))


@pytest.mark.parametrize("preset_name", ["ideal", "default", "paper"])
def test_accurate_scene_centre_matches_projected_outline(preset_name):
    """Many sub-pixel positions and rotations (0..5° and 45°), tilts, perspective, distortion."""
    errs = []
    rng = np.random.default_rng(1)
    for k, rot in enumerate(list(rng.uniform(-5, 5, 14)) + [45.0, -45.0]):
        st = single_chip_station(preset_name, rotation_deg=float(rot), seed=k)
        for off in random_view_offsets(st, 2, k):
            view = np.asarray(st.config.wafer.centre_um) - off
            lay = st.layout(view)
            assert len(lay) == 1
            scene = scene_accurate(lay, NO_DUST, st.camera, pads=False)
            errs.append(intensity_centroid(scene, st.camera.background) - projected_outline_centre(st, view))
    e = np.array(errs)
    assert np.all(np.abs(e.mean(0)) <= 0.005)
    assert np.all(np.abs(e).max(0) <= 0.005)


def test_accurate_frame_without_noise_is_unbiased_after_quantisation():
    errs = []
    for k in range(12):
        st = single_chip_station("ideal", rotation_deg=float(k) * 0.4, seed=k)
        for off in random_view_offsets(st, 2, 100 + k):
            view = np.asarray(st.config.wafer.centre_um) - off
            lay = st.layout(view)
            img = expose(scene_accurate(lay, NO_DUST, st.camera, pads=False), st.camera, np.random.default_rng(0))
            assert img.dtype == np.uint8
            errs.append(intensity_centroid(img, st.camera.background) - projected_outline_centre(st, view))
    assert np.all(np.abs(np.mean(errs, 0)) <= 0.005)


def test_chip_size_and_angle_in_truth_follow_the_scale():
    st = single_chip_station("ideal", rotation_deg=2.0)
    img, truth = st.frame("accurate")
    (chip,) = truth["chips"]
    W, H = st.wafer.size
    s = st.camera.scale_um_per_px
    assert chip["width"] == pytest.approx(W / s, rel=1e-6)
    assert chip["height"] == pytest.approx(H / s, rel=1e-6)
    assert chip["angle_deg"] == pytest.approx(2.0, abs=1e-6)
    # the chip is bright where the truth says it is, dark away from it
    x, y = int(round(chip["x"])), int(round(chip["y"]))
    assert img[y, x] > st.camera.background + 50
    assert img[5, 5] < st.camera.background + 10


def test_sixteen_bit_frames_keep_the_scale_of_eight_bit():
    st = single_chip_station("ideal", bit_depth=16)
    img, truth = st.frame("accurate")
    assert img.dtype == np.uint16
    (chip,) = truth["chips"]
    assert img[int(chip["y"]), int(chip["x"])] == pytest.approx(st.camera.chip_level * 256, rel=0.01)


def test_fast_mode_draws_the_same_chips_as_the_truth(station):
    img, truth = station.frame("fast")
    p = station.camera
    assert img.shape == (p.height, p.width) and img.dtype == np.uint8
    assert len(truth["chips"]) > 100
    ctr = np.array([[c["x"], c["y"]] for c in truth["chips"]])
    inside = img[np.rint(ctr[:, 1]).astype(int), np.rint(ctr[:, 0]).astype(int)]
    # every chip centre is on chip body or on a pad, never on the dark street
    assert np.all(inside > (p.background + p.chip_level) / 2)


def test_noise_level_follows_the_camera_settings():
    quiet = single_chip_station("ideal", read_noise=0.5, electrons_per_level=0.0)
    loud = single_chip_station("ideal", read_noise=4.0, electrons_per_level=0.0)
    s_q = quiet.frame("accurate")[0][:40, :40].std()
    s_l = loud.frame("accurate")[0][:40, :40].std()
    assert s_q == pytest.approx(np.sqrt(0.5 ** 2 + 1 / 12), rel=0.25)
    assert s_l == pytest.approx(4.0, rel=0.1)


def test_exposure_and_gain_scale_the_image():
    st = single_chip_station("ideal")
    base = st.frame("accurate")[0][:20, :20].mean()
    st.set_camera(exposure_ms=st.camera.nominal_exposure_ms * 2)
    assert st.frame("accurate")[0][:20, :20].mean() == pytest.approx(2 * base, rel=0.02)
    st.set_camera(exposure_ms=st.camera.nominal_exposure_ms, gain=1.5)
    assert st.frame("accurate")[0][:20, :20].mean() == pytest.approx(1.5 * base, rel=0.02)


def test_dust_lies_on_what_is_under_it_in_both_render_modes():
    """A speck adds its own contrast to the chip, pad or street under it, in the live view's
    fast frames as in the accurate ones: a bright speck on a chip is brighter than the chip."""
    from dataclasses import replace

    from ledloc_gui.hardware.sim.layout import dust_layout
    from ledloc_gui.hardware.sim.presets import preset
    from ledloc_gui.hardware.sim.station import SimStation

    cfg = preset("ideal")       # no noise: the same frame twice but for the dust
    cfg = cfg.with_(wafer=cfg.wafer.with_(dust_per_mm2=5.0), camera=cfg.camera.with_(vibration_um=0.0))
    seen = {"bright": 0, "dark": 0}
    for mode in ("accurate", "fast"):
        st = SimStation(cfg, seed=2)
        img, truth = st.frame(mode)
        dust = dust_layout(st.wafer, st.projector, np.array(truth["view_centre_um"]))
        st.wafer = replace(st.wafer, dust=np.zeros((0, 4)))
        st._fast = None
        clean, _ = st.frame(mode)
        for x, y, r, k in dust:
            xi, yi = int(round(x)), int(round(y))
            if r < 0.9 or not (0 <= xi < st.camera.width and 0 <= yi < st.camera.height):
                continue
            if np.count_nonzero(np.hypot(dust[:, 0] - x, dust[:, 1] - y) < 6) > 1:
                continue                                   # another speck on it
            under, v = float(clean[yi, xi]), float(img[yi, xi])
            if not 0 < under + k * 80.0 < 255:
                continue                                   # clipped
            # at least 40 % of its strength at its middle (a pixel's speck is blurred in the
            # accurate frames), to the side its sign says
            assert 0.4 < (v - under) / (k * 80.0) < 1.2, (mode, x, y, k, under, v)
            seen["bright" if k > 0 else "dark"] += under > 100
    assert seen["bright"] >= 4 and seen["dark"] >= 4        # on chips, not only on the street
