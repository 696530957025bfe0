"""Where the table was when: the readout track, and how far a moved table moves the chips in
the image (checked against the simulator's own frames)."""

import numpy as np
import pytest

from ledloc_gui.core.station.live import OverlayPlacement
from ledloc_gui.hardware.devices import open_devices
from ledloc_gui.hardware.position_track import MAX_EXTRAPOLATION_S, PositionTrack
from ledloc_gui.hardware.stage import StageState, StageStatus
from ledloc_gui.hardware.stage_worker import StageController


def test_the_track_interpolates_between_readouts_and_knows_nothing_before_them():
    tr = PositionTrack()
    assert tr.at(1.0) is None
    tr.add(1.0, 0.0, 0.0, True)
    tr.add(1.1, 100.0, -50.0, True)
    tr.add(1.2, 200.0, -100.0, False)
    assert tr.at(0.99) is None
    np.testing.assert_allclose(tr.at(1.05), [50.0, -25.0])
    np.testing.assert_allclose(tr.at(1.1), [100.0, -50.0])
    # a table that stood still at its last readout stays there
    np.testing.assert_allclose(tr.at(5.0), [200.0, -100.0])
    assert tr.at(None) is None


def test_a_moving_table_is_extrapolated_only_a_little_past_its_last_readout():
    tr = PositionTrack()
    tr.add(1.0, 0.0, 0.0, True)
    tr.add(1.1, 100.0, 0.0, True)
    np.testing.assert_allclose(tr.at(1.15), [150.0, 0.0])
    assert tr.at(1.1 + MAX_EXTRAPOLATION_S + 0.01) is None


def test_a_table_told_to_stop_is_not_carried_on_past_the_stop():
    tr = PositionTrack()
    tr.add(1.0, 0.0, 0.0, True)
    tr.add(1.1, 100.0, 0.0, True)
    tr.stopping(1.12)
    np.testing.assert_allclose(tr.at(1.11), [110.0, 0.0])
    np.testing.assert_allclose(tr.at(1.2), [120.0, 0.0])
    # a readout after the stop is the truth again
    tr.add(1.2, 121.0, 0.0, False)
    np.testing.assert_allclose(tr.at(1.3), [121.0, 0.0])


def test_late_readouts_are_ignored():
    tr = PositionTrack()
    tr.add(2.0, 10.0, 10.0, False)
    tr.add(1.5, 99.0, 99.0, False)
    np.testing.assert_allclose(tr.at(2.5), [10.0, 10.0])
    assert tr.newest_time == 2.0


class StillStage:
    """Only what the controller's poller reads."""

    def __init__(self):
        self.x = 1000.0

    def status(self):
        return StageStatus(StageState.JOG, self.x, 2000.0)

    def stop(self):
        pass


def test_the_controller_stamps_each_readout_into_its_track(qtbot):
    c = StageController(StillStage())
    c.start()
    try:
        qtbot.waitUntil(lambda: c.track.newest_time is not None, timeout=3000)
        np.testing.assert_allclose(c.track.at(c.track.newest_time), [1000.0, 2000.0])
    finally:
        c.shutdown(1.0)


def test_the_placement_inverts_the_map():
    # 5 µm/px, turned by 30°: a table move of w shows as −M⁻¹·w in the image
    a = np.deg2rad(30.0)
    M = 5.0 * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    track = {1.0: np.array([0.0, 0.0]), 2.0: np.array([50.0, -20.0])}
    pl = OverlayPlacement(track.get, lambda uv: np.asarray(uv) @ M.T + 7.0)   # an offset does not matter
    np.testing.assert_allclose(pl.shift_px(1.0, 2.0), -np.linalg.solve(M, [50.0, -20.0]))
    np.testing.assert_allclose(pl.shift_px(1.0, 1.0), [0.0, 0.0])
    assert pl.shift_px(1.0, 3.0) is None


@pytest.mark.parametrize("preset", ["default", "paper"])
def test_the_shift_is_where_the_simulator_draws_the_chips_after_a_move(preset):
    d = open_devices(preset=preset, seed=2)
    try:
        cam, stage, sim = d.camera, d.stage, d.station
        cam.open()
        stage.move_to(150_000, 150_000)
        a = cam.grab().meta["truth"]
        moved = np.array([600.0, -250.0])
        stage.move_to(150_000 + moved[0], 150_000 + moved[1])
        b = cam.grab().meta["truth"]
        pos = {1.0: np.array(a["table"]["encoder_um"]), 2.0: np.array(b["table"]["encoder_um"])}
        s = sim.camera.scale_um_per_px
        shift = OverlayPlacement(pos.get, lambda uv: s * np.asarray(uv, float)).shift_px(1.0, 2.0)
        before = {c["id"]: (c["x"], c["y"]) for c in a["chips"]}
        seen = [np.subtract((c["x"], c["y"]), before[c["id"]]) for c in b["chips"] if c["id"] in before]
        assert len(seen) > 20
        true_shift = np.median(seen, 0)
        assert np.hypot(*true_shift) > 40                      # the chips did move in the image
        # the nominal map leaves out the camera's turn α: |Δ|·sin α, with a pixel to spare
        tol = np.hypot(*moved) / s * np.sin(np.deg2rad(abs(sim.camera.alpha_deg))) + 1.0
        assert np.hypot(*(shift - true_shift)) < tol
    finally:
        d.close()
