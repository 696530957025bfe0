"""The overlay while the table moves: it was measured on an older frame than the one on
screen, and must still sit on the chips, select them and give their table positions.

The window's own threads are stopped here and the test hands it two frames, taken with the
table at two places, and the readouts that say where it was: no timing enters the checks."""

import time

import numpy as np
import pytest

from ledloc_gui.core.detection import PARTIAL, TOUCHING, detect
from ledloc_gui.core.settings import Settings
from ledloc_gui.core.station.live import LiveResult
from ledloc_gui.gui.main_window import MainWindow
from ledloc_gui.hardware.devices import open_devices
from ledloc_gui.hardware.position_track import PositionTrack

MOVED_UM = np.array([650.0, -300.0])


@pytest.fixture
def window(qtbot):
    win = MainWindow(open_devices(preset="default", seed=5), Settings.load())
    qtbot.addWidget(win)
    win.show()
    qtbot.waitUntil(lambda: win.overlay.result is not None, timeout=20000)
    win._timer.stop()
    win.live_detector.stop()
    win.grabber.stop()
    win.stage.controller.track = track = PositionTrack()
    t0 = time.monotonic() + 1000.0         # later than any readout of the real poller
    frames = []
    for k, (x, y) in enumerate([(150_000.0, 150_000.0), tuple(np.add((150_000.0, 150_000.0), MOVED_UM))]):
        win.devices.stage.move_to(x, y)
        f = win.devices.camera.grab()
        f.host_time_s = t0 + k
        track.add(t0 + k, *f.meta["truth"]["table"]["encoder_um"], False)
        frames.append(f)
    win.test_frames = frames
    yield win
    win.shutdown()


def hand(win, frame_shown, frame_detected):
    res = detect(frame_detected.image, win.station.ctx.chip_size_px)
    win.grabber.latest = lambda: frame_shown
    win.live_detector.latest = lambda: LiveResult(frame_detected.index, res, 0.01, frame_detected.host_time_s)
    win._pull_frame()
    return res


def chip_ids(res, truth):
    """Truth id of each usable detection (nearest truth chip within 2 px), -1 for none."""
    xy = np.array([(c["x"], c["y"]) for c in truth["chips"]])
    ids = np.array([c["id"] for c in truth["chips"]])
    d = np.hypot(res.x[:, None] - xy[None, :, 0], res.y[:, None] - xy[None, :, 1])
    k = d.argmin(1)
    return np.where((d[np.arange(len(res)), k] < 2.0) & (res.flags == 0), ids[k], -1)


def tolerance_px(win):
    # the nominal map leaves the camera's turn out: |Δ|·sin α, and a pixel for the table and detection
    s = win.devices.station.camera.scale_um_per_px
    return np.hypot(*MOVED_UM) / s * np.sin(np.deg2rad(abs(win.devices.station.camera.alpha_deg))) + 1.0


def test_an_older_overlay_is_drawn_where_its_chips_are_in_the_frame_shown(window):
    a, b = window.test_frames
    res = hand(window, b, a)
    assert window.overlay.result is res and window._shown_at == b.host_time_s
    ids = chip_ids(res, a.meta["truth"])
    where_b = {c["id"]: (c["x"], c["y"]) for c in b.meta["truth"]["chips"]}
    both = [k for k in range(len(res)) if ids[k] in where_b]
    assert len(both) > 30
    drawn = np.column_stack([res.x[both], res.y[both]]) + window.overlay.offset
    truth_b = np.array([where_b[ids[k]] for k in both])
    err = np.hypot(*(drawn - truth_b).T)
    assert err.max() < tolerance_px(window)
    # the ids of chips that the move took out of the image are not drawn, the others are
    h, w = b.image.shape
    p = res.centres + window.overlay.offset
    in_view = (p[:, 0] >= -0.5) & (p[:, 0] <= w - 0.5) & (p[:, 1] >= -0.5) & (p[:, 1] <= h - 0.5)
    assert not in_view.all() and np.array_equal(window.overlay.labels.inside(), in_view)
    # and the outlines move with it (drawn unshifted they would be off by the whole move)
    assert np.hypot(*window.overlay.offset) > 40
    assert np.allclose([window.overlay.curves["ok"].pos().x(), window.overlay.curves["ok"].pos().y()],
                       window.overlay.offset)


def test_a_click_on_the_frame_shown_selects_that_chip_and_centres_it_from_the_right_place(window, monkeypatch):
    a, b = window.test_frames
    res = hand(window, b, a)
    ids = chip_ids(res, a.meta["truth"])
    where_b = {c["id"]: (c["x"], c["y"]) for c in b.meta["truth"]["chips"]}
    k = next(k for k in range(len(res)) if ids[k] in where_b)
    xb, yb = where_b[ids[k]]
    calls = []
    monkeypatch.setattr(window.actions_, "centre_at", lambda x, y, origin=None: calls.append((x, y, origin)))
    window.live.chipClicked.emit(xb, yb, True)
    assert window.overlay.selected == k
    # the chip as measured, from the table position of the frame it was measured on
    x, y, origin = calls[-1]
    assert (x, y) == (pytest.approx(res.x[k]), pytest.approx(res.y[k]))
    np.testing.assert_allclose(origin, a.meta["truth"]["table"]["encoder_um"])
    # its table position in the chip table is what the frame shown gives for it
    window.inspection_dock.show()
    window.inspection_dock.raise_()
    window._refresh_inspection(force=True)
    row = next(r for r in window.inspection.model.rows if r[0] == window.overlay.ids[k])
    s = window.devices.station.camera.scale_um_per_px
    from_b = np.array(b.meta["truth"]["table"]["encoder_um"]) + s * (np.array([xb, yb]) - window.station.ctx.point)
    assert np.hypot(row[3] - from_b[0], row[4] - from_b[1]) < s * tolerance_px(window)


def test_the_selection_stays_on_its_chip_when_the_next_result_comes_from_elsewhere(window):
    a, b = window.test_frames
    res_a = hand(window, a, a)
    ids_a = chip_ids(res_a, a.meta["truth"])
    where_b = {c["id"]: (c["x"], c["y"]) for c in b.meta["truth"]["chips"]}
    k = next(k for k in range(len(res_a)) if ids_a[k] in where_b)
    window.live.chipClicked.emit(float(res_a.x[k]), float(res_a.y[k]), False)
    assert window.overlay.selected == k
    res_b = hand(window, b, b)
    assert np.allclose(window.overlay.offset, 0.0)
    kb = window.overlay.selected
    assert kb is not None and chip_ids(res_b, b.meta["truth"])[kb] == ids_a[k]


def test_a_recorded_image_does_not_follow_the_table(window, tmp_path):
    import cv2

    a, b = window.test_frames
    path = tmp_path / "frame.png"
    cv2.imwrite(str(path), a.image)
    assert window.open_image(str(path))
    window._timer.stop()
    window.live_detector.stop()
    window.grabber.stop()
    hand(window, b, a)                  # the readouts say the table moved between the two
    assert np.allclose(window.overlay.offset, 0.0)
    assert window.overlay_table_position() is None


def overlay_ids_by_truth(win, res, frame):
    truth = chip_ids(res, frame.meta["truth"])
    return {int(t): int(win.overlay.ids[k]) for k, t in enumerate(truth) if t >= 0}


def test_chip_ids_stay_with_their_chips_as_the_table_moves_and_comes_back(window):
    a, b = window.test_frames
    res_a = hand(window, a, a)
    first = overlay_ids_by_truth(window, res_a, a)
    assert window.overlay.stable_ids
    whole = (res_a.flags & (PARTIAL | TOUCHING)) == 0
    assert sorted(window.overlay.ids[whole].tolist()) == list(range(1, whole.sum() + 1))   # reading order
    res_b = hand(window, b, b)
    moved = overlay_ids_by_truth(window, res_b, b)
    both = set(first) & set(moved)
    assert len(both) > 30 and len(set(moved) - set(first)) >= 5
    assert all(moved[t] == first[t] for t in both)
    # the chips the move brought into view take no other chip's id
    owner = {i: t for t, i in first.items()}
    assert all(owner.get(moved[t], t) == t for t in moved)
    named = window.overlay.ids[window.overlay.ids > 0]
    assert len(set(named.tolist())) == len(named) >= ((res_b.flags & (PARTIAL | TOUCHING)) == 0).sum()
    # the chip table shows the same ids
    window.inspection_dock.show()
    window.inspection_dock.raise_()
    window._refresh_inspection(force=True)
    ids = window.overlay.ids
    assert sorted(r[0] for r in window.inspection.model.rows if r[0] is not None) == sorted(ids[ids > 0].tolist())
    assert sum(r[0] is None for r in window.inspection.model.rows) == int((ids <= 0).sum()), "unnamed: no id"
    hand(window, a, a)
    assert overlay_ids_by_truth(window, res_a, a) == first


def test_a_selected_chip_that_leaves_the_view_is_selected_again_when_it_comes_back(window):
    a, b = window.test_frames
    res_a = hand(window, a, a)
    ids_a = chip_ids(res_a, a.meta["truth"])
    in_b = {c["id"] for c in b.meta["truth"]["chips"]}
    k = next(k for k in range(len(res_a)) if ids_a[k] >= 0 and ids_a[k] not in in_b)
    window.live.chipClicked.emit(float(res_a.x[k]), float(res_a.y[k]), False)
    shown = window.overlay.info.textItem.toPlainText()
    # the selected chip's table position, as the stage panel shows positions: mm
    # (uncalibrated: "about", to 10 µm, and said to be the nominal scale's)
    assert "centred at about X" in shown and "mm (nominal scale)" in shown
    x_mm = float(shown.split("centred at about X ")[1].split(",")[0])
    s = window.devices.station.camera.scale_um_per_px
    truth_x = a.meta["truth"]["table"]["encoder_um"][0] + s * (res_a.x[k] - window.station.ctx.point[0])
    assert abs(x_mm * 1000 - truth_x) < s * tolerance_px(window)
    hand(window, b, b)
    assert window.overlay.selected is None and window.overlay.selected_chip() is None
    hand(window, a, a)
    assert window.overlay.selected == k
