"""The simulated station: determinism, the sign conventions, wafer swap, camera and stage plugins."""

import numpy as np
import pytest

from ledloc_gui.hardware.errors import CameraError, TravelLimitError
from ledloc_gui.hardware.sim.camera import SimCamera
from ledloc_gui.hardware.sim.clock import VirtualClock
from ledloc_gui.hardware.sim.presets import PRESETS, preset
from ledloc_gui.hardware.sim.stage import SimStage
from ledloc_gui.hardware.sim.station import SimStation
from ledloc_gui.hardware.stage import StageState


def test_same_seed_gives_identical_frames_and_truth():
    a = SimStation("paper", seed=11, clock=VirtualClock())
    b = SimStation("paper", seed=11, clock=VirtualClock())
    for st in (a, b):
        st.table.move_to(151_000, 149_500)
        st.table.wait_idle()
    ia, ta = a.frame("accurate")
    ib, tb = b.frame("accurate")
    assert np.array_equal(ia, ib)
    assert ta == tb


def test_different_seeds_give_different_wafers():
    a = SimStation("default", seed=1, clock=VirtualClock())
    b = SimStation("default", seed=2, clock=VirtualClock())
    assert not np.allclose(a.wafer.pos[: len(b.wafer.pos)], b.wafer.pos[: len(a.wafer.pos)])


def test_moving_the_table_to_a_chip_centres_it_on_the_localization_point():
    """The convention of DESIGN.md §2: the chip's table position is the displacement that centres it."""
    cfg = preset("paper")
    cfg = cfg.with_(table=cfg.table.with_(repeatability_um=0, accuracy_um=0, ringing_um=0, backlash_um=0),
                    camera=cfg.camera.with_(vibration_um=0))
    st = SimStation(cfg, seed=5, clock=VirtualClock())
    _, truth = st.frame("accurate")
    far = max(truth["chips"], key=lambda c: abs(c["x"] - 640) + abs(c["y"] - 512))
    st.table.move_to(far["wafer_x_um"], far["wafer_y_um"])
    st.table.wait_idle()
    _, truth2 = st.frame("accurate")
    (same,) = [c for c in truth2["chips"] if c["id"] == far["id"]]
    assert same["x"] == pytest.approx(st.camera.centre[0], abs=1e-6)
    assert same["y"] == pytest.approx(st.camera.centre[1], abs=1e-6)


def test_rotation_sign_matches_the_paper_convention():
    """With only alpha: w = R(alpha) s (u, v); e = s(u,v) - w grows top-to-bottom in x (Table 1)."""
    cfg = preset("ideal")
    cfg = cfg.with_(camera=cfg.camera.with_(alpha_deg=2.78))
    st = SimStation(cfg, seed=0, clock=VirtualClock())
    _, truth = st.frame("accurate")
    view = np.array(truth["view_centre_um"])
    s = st.camera.scale_um_per_px
    a = np.deg2rad(2.78)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    uv = np.array([[c["x"], c["y"]] for c in truth["chips"]]) - st.camera.centre
    w = np.array([[c["wafer_x_um"], c["wafer_y_um"]] for c in truth["chips"]]) - view
    assert np.allclose(w, s * uv @ R.T, atol=1e-6)
    e = s * uv - w
    top, bottom = uv[:, 1] < -300, uv[:, 1] > 300
    assert e[top, 0].mean() < 0 < e[bottom, 0].mean()


def test_wafer_swap_moves_alpha_and_loads_a_new_wafer(station):
    before = station.truth_params()
    old_pos = station.wafer.pos.copy()
    change = station.wafer_swap()
    after = station.truth_params()
    assert after["alpha_deg"] - before["alpha_deg"] == pytest.approx(change["alpha_change_deg"])
    assert 0.5 <= abs(change["alpha_change_deg"]) <= 3.0
    assert abs(after["beta_deg"] - before["beta_deg"]) <= 0.05
    assert abs(after["scale_um_per_px"] / before["scale_um_per_px"] - 1) <= 0.02
    assert station.wafer.pos.shape != old_pos.shape or not np.allclose(station.wafer.pos, old_pos)
    station.wafer_swap(chip="35mil")
    assert station.wafer.spec.chip.name == "35mil"
    with pytest.raises(ValueError, match="unknown chip type"):
        station.wafer_swap(chip="10mil")


def test_paper_preset_has_the_papers_parameters():
    p = PRESETS["paper"].camera
    assert (p.alpha_deg, p.beta_deg, p.gamma_deg, p.scale_um_per_px) == (2.78, 0.18, 0.60, 6.0)
    assert PRESETS["paper"].table.accuracy_um == 2.0
    with pytest.raises(ValueError, match="unknown preset"):
        preset("nope")


def test_paper_preset_image_repeatability_is_about_half_a_pixel():
    """Frame-to-frame spread of one chip's true image position, the paper's §3.1 figure."""
    st = SimStation("paper", seed=2, clock=VirtualClock())
    xs = []
    for _ in range(60):
        centre = st.view_centre()
        lay = st.layout(centre)
        xs.append(lay.centre[np.argmin(np.abs(lay.centre - 640).sum(1))])
    spread = np.ptp(np.array(xs), axis=0)
    assert np.all((spread > 0.3) & (spread < 1.5))


def test_sim_camera_delivers_frames_on_its_frame_clock(station):
    cam = SimCamera(station, mode="fast")
    with pytest.raises(CameraError):
        cam.grab()
    cam.open()
    t0 = station.clock.now()
    frames = [cam.grab() for _ in range(5)]
    assert [f.index for f in frames] == [1, 2, 3, 4, 5]
    dt = np.diff([f.timestamp for f in frames])
    assert np.all(dt >= 1 / station.camera.frame_rate - 1e-9)
    assert frames[0].timestamp >= t0 + station.camera.exposure_ms / 1000
    assert frames[-1].meta["truth"]["chips"]
    cam.set("exposure_ms", 8.0)
    assert cam.settings()["exposure_ms"] == 8.0
    with pytest.raises(ValueError):
        cam.set("exposure_ms", -1)
    with pytest.raises(KeyError):
        cam.set("focus", 1)


def test_sim_stage_moves_jogs_and_stops(station):
    stage = SimStage(station)
    assert stage.status().state is StageState.DISCONNECTED
    stage.connect()
    stage.move_to(120_000, 80_000)
    st = stage.status()
    assert st.state is StageState.IDLE and (st.x_um, st.y_um) == pytest.approx((120_000, 80_000))
    stage.move_by(-1_000, 500)
    assert stage.position() == pytest.approx((119_000, 80_500))
    with pytest.raises(TravelLimitError):
        stage.move_to(-5, 0)
    stage.jog(50_000, 0, 10_000)
    station.clock.sleep(0.5)
    assert stage.status().state is StageState.JOG
    stage.jog_cancel()
    stage.wait_idle()
    x = stage.position()[0]
    assert 119_000 + 4_000 < x < 119_000 + 6_000   # 0.5 s at 10 mm/s plus braking
    stage.jog(1e9, 0, 500_000)   # a jog clips at the travel limit instead of failing
    stage.wait_idle()
    assert stage.position()[0] == pytest.approx(stage.travel.x_max)
    stage.home()
    assert stage.position() == pytest.approx((300_000, 300_000))


def test_a_region_of_interest_is_the_same_pixels_as_the_full_frame():
    cfg = preset("ideal")
    a = SimStation(cfg, seed=3, clock=VirtualClock())
    b = SimStation(cfg, seed=3, clock=VirtualClock())
    full, truth = a.frame("accurate")
    part, truth_roi = b.frame("accurate", roi=(500, 400, 300, 200))
    assert part.shape == (200, 300)
    assert np.array_equal(part, full[400:600, 500:800])
    assert truth_roi["roi"] == [500, 400, 300, 200] and truth_roi["chips"] == truth["chips"]
    with pytest.raises(ValueError, match="outside"):
        a.frame("accurate", roi=(5000, 0, 10, 10))


def test_sim_camera_region_of_interest_sets_the_frame_offset(station):
    cam = SimCamera(station, mode="accurate")
    cam.open()
    cam.set("roi", (-20, 100, 400, 300))     # clipped to the sensor
    f = cam.grab()
    assert f.offset == (0, 100) and f.image.shape == (300, 380)
    cam.set("roi", None)
    g = cam.grab()
    assert g.offset == (0, 0) and g.image.shape == (station.camera.height, station.camera.width)
