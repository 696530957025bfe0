"""Fine positioning against the image noise: each check averages as many frames as the
measured noise calls for, the tolerance is the recipe's, and a run that falls short says why."""

import json

import numpy as np
import pytest

from ledloc_gui.core.recipes import SHIPPED, ProfileStore
from ledloc_gui.core.station.positioning import PositioningResult, PositioningSettings
from ledloc_gui.core.station.station import PositionRun
from stationhelpers import make_station


@pytest.mark.parametrize("sigma,tol,frames", [
    (None, 1.0, 1),       # not measured: one frame, as before
    (0.12, 1.0, 1),       # a good station: the noise is far below the tolerance
    (1.2, 1.0, 13),       # the paper's: 3 σ / √n <= 1 µm takes 13 frames
    (1.2, 2.0, 4),
    (5.0, 1.0, 16),       # hopeless: capped
])
def test_frames_a_check_averages_follow_the_measured_noise(sigma, tol, frames):
    assert PositioningSettings(tolerance_um=tol, image_sigma_um=sigma).frames() == frames


def test_each_check_reads_the_frames_the_noise_calls_for(tmp_path):
    st, sim = make_station(tmp_path)
    st.settings.image_sigma_um = 0.5            # 3 x 0.5 / √n <= 1 µm: 3 frames
    grabs = []
    grab = st.camera.grab
    st.camera.grab = lambda: grabs.append(1) or grab()
    pos = st.positioner()
    _, det = pos.full_frame()
    uv = det.centres[det.nearest(st.ctx.point + (200, 150))] - st.ctx.point
    grabs.clear()
    r = pos.centre(uv)
    assert len(grabs) == 3 * len(r.residuals_um)


def test_the_measured_noise_is_used_and_survives_a_restart(tmp_path):
    st, _ = make_station(tmp_path, "paper", seed=1)
    assert st.settings.image_sigma_um is None
    b, img, tab = st.measure_budget(frames=6, returns=4)
    assert st.settings.image_sigma_um == pytest.approx(img.sigma_um) and st.settings.frames() > 1
    # the verification's check after a coarse move averages that many frames: the budget counts them
    assert b.frames_after == max(3, st.settings.frames())
    assert st.settings.table_sigma_um == (pytest.approx(tab.sigma_um) if tab.sigma_um else None)
    again, _ = make_station(tmp_path, "paper", seed=1)
    assert again.settings.image_sigma_um == pytest.approx(img.sigma_um)
    assert again.settings.table_sigma_um == st.settings.table_sigma_um
    # a budget written before the noise was kept: its systematic error still counts, one frame a check
    path = ProfileStore("25mil", tmp_path / "profiles").budget_path
    d = json.loads(path.read_text())
    del d["image_sigma_um"]
    path.write_text(json.dumps(d))
    old, _ = make_station(tmp_path, "paper", seed=1)
    assert old.systematic_error_um == pytest.approx(b.systematic_error_um) and old.settings.image_sigma_um is None


def test_on_the_papers_station_averaging_centres_more_chips_and_truly(tmp_path):
    """One frame's noise there (about 1.2 µm) is above the 1 µm tolerance: checked on single
    frames, few chips pass and the corrections chase the noise."""
    st, sim = make_station(tmp_path, "paper", seed=0)
    _, img, _ = st.measure_budget(frames=8, returns=4)
    st.systematic_error_um = 20.0       # alpha and scale are map enough for corrections of a few µm
    st.calibrate()                      # saved (in tmp_path): fine positioning uses it
    pos = st.positioner()
    origin = np.asarray(st.stage.position(), float)
    _, det = pos.full_frame()
    ok = np.flatnonzero(det.usable)
    uv_all = (det.centres[ok] - st.ctx.point)[np.argsort(np.hypot(*(det.centres[ok] - st.ctx.point).T))[:20]]
    runs = {}
    for label, sigma in (("one", None), ("averaged", img.sigma_um)):
        st.settings.image_sigma_um = sigma
        out = []
        for uv in uv_all:
            r = pos.centre(uv, origin_um=origin)
            out.append((r.success, sim.centring_error_um()))
        runs[label] = np.array(out)
    one, avg = runs["one"], runs["averaged"]
    assert avg[:, 0].sum() >= 14 and avg[:, 0].sum() > one[:, 0].sum() + 4      # of 20
    assert np.median(avg[:, 1]) < 0.9 and np.median(one[:, 1]) > 1.0
    # of the chips each claims centred, how many truly are: one frame's noise lets many through
    truly = [np.mean(run[run[:, 0] > 0, 1] <= 1.0) for run in (one, avg)]
    assert truly[1] >= max(0.85, truly[0] + 0.15) and avg[avg[:, 0] > 0, 1].max() < 1.6


def test_track_calibration_does_not_need_the_chip_centred_exactly(tmp_path):
    st, sim = make_station(tmp_path, "paper", seed=2, width=1280, height=1024)
    res = st.calibrate(method="track", track_k=4, save=False)
    assert res.step1.params["alpha_deg"] == pytest.approx(sim.truth_params()["alpha_deg"], abs=0.05)
    assert res.passed


def test_the_tolerance_is_the_recipes(tmp_path):
    st, _ = make_station(tmp_path)
    assert st.settings.tolerance_um == SHIPPED["25mil"].positioning_tolerance_um == 1.0
    st.recipe = st.recipe.with_(positioning_tolerance_um=3.0)
    st.settings = None
    st.__post_init__()
    assert st.settings.tolerance_um == 3.0
    with pytest.raises(ValueError, match="positioning tolerance"):
        SHIPPED["25mil"].with_(positioning_tolerance_um=float("nan"))


def _run(success):
    rs = [PositioningResult(f"S{k}", (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), [(3.0, 0.0), (1.5, 0.2)], success=s)
          for k, s in enumerate(success)]
    return PositionRun(rs, np.zeros((len(rs), 2)), np.zeros((len(rs), 2)))


def test_a_run_that_falls_short_says_why():
    assert _run([True, True]).centring_line(1.0, "never said") == "fine positioning: all 2 chips centred within 1 µm"
    line = _run([True, False]).centring_line(1.0, "the reason")
    assert "1 of 2 chips centred within 1 µm" in line and "1.51 µm" in line and line.endswith(": the reason")


@pytest.mark.parametrize("settings,calibrated,drifted,says,not_says", [
    # a tolerance the table cannot repeat: first, and no frame count would help (the map still might)
    (dict(tolerance_um=0.05, table_sigma_um=0.1), False, False,
     ["below what the table repeats", "0.2 µm or more", "calibrate the station"], ["noise"]),
    (dict(tolerance_um=0.05, table_sigma_um=0.1, image_sigma_um=0.1), True, False,
     ["below what the table repeats"], ["calibrate", "noise"]),
    (dict(), False, False, ["nominal scale", "calibrate the station", "measure the error budget"], ["table"]),
    (dict(image_sigma_um=0.1), True, True, ["drifted", "recalibrate"], ["table does not"]),
    (dict(), True, False, ["not measured", "measure the error budget"], ["calibrate"]),
    (dict(image_sigma_um=5.0), True, False, ["even 16 frames", "raise the recipe's positioning tolerance"], []),
    (dict(image_sigma_um=0.1, table_sigma_um=0.3), True, False, ["averages 1 frame ", "table does not come to rest"],
     ["calibrate"]),
])
def test_the_shortfall_names_what_the_station_knows(settings, calibrated, drifted, says, not_says):
    why = PositioningSettings(**settings).shortfall(calibrated, drifted)
    assert all(w in why for w in says) and not any(w in why for w in not_says), why


def test_table_repeatability_sees_the_table_through_a_noisy_image(tmp_path):
    """The paper's image noise (about 1.1 µm a frame) is twice the table's random error: seen on
    one frame a return, the table's spread drowns in it and comes out as 0."""
    st, sim = make_station(tmp_path, "paper", seed=1)
    b, img, tab = st.measure_budget(frames=10, returns=10)
    truth = sim.config.table.repeatability_um / 2          # σ of the random part of each move
    assert tab.frames == st.settings.frames() > 1
    assert 0.5 * truth < tab.sigma_um < 1.8 * truth
    assert b.table_sigma_um == tab.sigma_um


def test_fine_positioning_finds_every_chip_in_its_region_of_interest(tmp_path):
    """A region a couple of pitches wide was flattened as a whole frame is: its background window
    saw mostly the dark beyond the border and spoiled the levels, and on the paper preset the
    chip on the localization point went unseen (a calibration failed with "no usable chip")."""
    from ledloc_gui.core.detection import detect, roi_around

    st, _ = make_station(tmp_path, "paper", seed=5, width=1280, height=1024)
    img = st.camera.grab().image
    full = detect(img, st.ctx.chip_size_px)
    lost = []
    for k in np.flatnonzero(full.usable):
        c = full.centres[k]
        r = detect(img, st.ctx.chip_size_px, roi=roi_around(c, st.ctx.chip_size_px, img.shape, st.ctx.pitch_px))
        j = r.nearest(c, usable_only=False)
        if j is None or np.hypot(*(r.centres[j] - c)) > 0.5:
            lost.append(k)
    assert len(full.usable.nonzero()[0]) > 50 and lost == []


def test_the_image_a_run_starts_from_averages_out_the_frames_vibration(tmp_path):
    """A frame's vibration moves every chip in it alike: averaged over the frames, the image
    every move starts from carries no common offset into the run's errors."""
    from ledloc_gui.core.detection import PARTIAL
    from stationhelpers import make_station

    st, _ = make_station(tmp_path)
    pos = st.positioner()
    _, det = pos.full_frame()
    shifts = iter([(1.5, -0.5), (-1.0, 1.0), (-0.5, -0.5), (0.0, 0.0)])

    def shaken():
        dx, dy = next(shifts)
        d = det.select(np.arange(len(det.x)))
        d.x, d.y = d.x + dx, d.y + dy
        if dx < 0 and dy > 0:                       # one frame misses a chip: the others still count
            d.flags = d.flags.copy()
            d.flags[np.flatnonzero(d.usable)[0]] |= PARTIAL
        return None, d

    pos.full_frame = shaken
    _, mean = pos.full_frame_mean(3)
    ok = np.flatnonzero(det.usable)
    assert np.allclose(mean.x[ok[1:]], det.x[ok[1:]]) and np.allclose(mean.y[ok[1:]], det.y[ok[1:]])
    assert mean.x[ok[0]] == pytest.approx(det.x[ok[0]] + 0.5) and mean.y[ok[0]] == pytest.approx(det.y[ok[0]] - 0.5)
    assert pos.last_detection is mean
