"""The live overlay, chip selection, double-click centring and S-order runs, as an operator uses them."""

import time

import numpy as np
import pytest
from PySide6 import QtCore, QtWidgets

from ledloc_gui.core.settings import Settings
from ledloc_gui.gui.main_window import MainWindow
from ledloc_gui.hardware.devices import open_devices


@pytest.fixture
def window(qtbot):
    win = MainWindow(open_devices(preset="default", seed=4), Settings.load())
    qtbot.addWidget(win)
    win.show()
    qtbot.waitUntil(lambda: win.overlay.result is not None and len(win.overlay.result) > 50, timeout=20000)
    yield win
    win.shutdown()


def widget_point(win, x, y):
    scene = win.live.view.mapViewToScene(QtCore.QPointF(x, y))
    return win.live.mapFromScene(scene)


def test_overlay_outlines_every_chip_in_view(window):
    res = window.overlay.result
    truth = window.devices.camera.grab().meta["truth"]
    assert abs(int(res.whole.sum()) - len(truth["chips"])) <= 3
    x, _ = window.overlay.curves["ok"].getData()
    assert len(x) == 8 * int((res.flags == 0).sum())
    # every whole chip has an id, in reading order on the first frame; chips cut by the border
    # are named only once known whole
    ids = window.overlay.ids[res.whole]
    assert (ids > 0).all() and len(set(ids.tolist())) == len(ids)


def test_the_chip_box_stays_inside_the_image_for_chips_at_its_edges(window, qtbot):
    """The box beside a selected chip goes toward the middle of the image: beside a chip at
    the right or bottom edge it ran out of the view."""
    res = window.overlay.result
    W, H = window.devices.camera.sensor_size
    ok = np.flatnonzero(res.flags == 0)
    for k in (ok[np.argmax(res.x[ok] + res.y[ok])], ok[np.argmin(res.x[ok] + res.y[ok])]):
        window.overlay.select_index(int(k))
        box = window.overlay.info.mapRectToView(window.overlay.info.boundingRect())
        assert box.left() >= -0.5 and box.top() >= -0.5 and box.right() <= W - 0.5 and box.bottom() <= H - 0.5
        assert not box.contains(QtCore.QPointF(float(res.x[k]), float(res.y[k]))), "beside its chip, not on it"


def test_click_selects_and_double_click_centres_the_chip(window, qtbot):
    res = window.overlay.result
    p = window.station.ctx.point
    # a chip well away from the localization point
    k = int(np.argmax(np.where(res.flags == 0, np.hypot(res.x - p[0], res.y - p[1]), -1)))
    cx, cy = float(res.x[k]), float(res.y[k])
    qtbot.mouseClick(window.live.viewport(), QtCore.Qt.MouseButton.LeftButton, pos=widget_point(window, cx, cy))
    chip = window.overlay.selected_chip()
    assert chip is not None and abs(chip["x"] - cx) < 1 and abs(chip["y"] - cy) < 1
    assert f"chip {chip['id']}" in window.overlay.info.textItem.toPlainText()
    # the double click as the view reports it (QTest's synthetic double click does not reach
    # pyqtgraph's click handling offscreen; the single click above went the real way)
    window.live.chipClicked.emit(cx, cy, True)
    qtbot.waitUntil(lambda: window.actions_.last_centring is not None, timeout=20000)
    r = window.actions_.last_centring
    assert r.success and r.final_residual_um <= window.station.settings.tolerance_um
    # the truth: that chip now sits on the localization point
    assert window.devices.station.centring_error_um() < 2.0
    assert "Chip centred" in window.log.toPlainText()
    qtbot.waitUntil(lambda: not window.grabber.paused, timeout=3000)


def test_a_chip_not_centred_is_told_with_the_tolerance_and_why(window, qtbot):
    window.station.settings.tolerance_um = 0.001          # below any table's repeatability
    window.station.settings.table_sigma_um = 0.1          # as a measured budget gives it
    res = window.overlay.result
    k = int(np.flatnonzero(res.flags == 0)[0])
    assert window.actions_.centre_at(float(res.x[k]), float(res.y[k]))
    qtbot.waitUntil(lambda: window.actions_.last_centring is not None, timeout=20000)
    assert not window.actions_.last_centring.success
    text = window.log.toPlainText()
    assert "Chip NOT centred" in text and "The tolerance is 0.001 µm" in text
    assert "below what the table repeats" in text and "0.2 µm or more" in text


def test_an_s_order_run_fills_the_error_plots(window, qtbot):
    assert "No positioning run yet: Stage → S-order positioning run (Ctrl+R)" in window.errors.summary.text()
    assert window.errors.before.getPlotItem().titleLabel.text == "No run yet"
    low = window.errors_dock.height()
    assert window.actions_.s_order_run(3)
    qtbot.waitUntil(lambda: len(window.actions_.runs) == 1, timeout=60000)
    qtbot.waitUntil(lambda: window.errors_dock.height() >= min(window.ERROR_PLOTS_MIN_HEIGHT, low + 100), timeout=3000)
    assert len(window.errors.before.arrows.getData()[0]) == 9 * 6
    assert "over 9 chips" in window.errors.summary.text() and "<b>latest</b>" in window.errors.summary.text()
    # the runs as they came, with their times and calibration: not "before" and "after" a calibration
    title = window.errors.before.getPlotItem().titleLabel.text
    assert title.startswith("Latest run (") and title.endswith(", uncalibrated)")
    # the maps fit the dock, axes and units in view: the panel is as tall as the room, no taller
    area = window.errors_dock.widget()
    assert area.verticalScrollBar().maximum() == 0 and window.errors.height() <= area.viewport().height()
    # the histogram's ticks in µm (no ×0.001 prefix) and in whole chips
    hist = window.errors.hist
    assert not hist.getAxis("bottom").autoSIPrefix and not hist.getAxis("left").autoSIPrefix
    assert float(hist.getAxis("left")._tickSpacing[0][0]).is_integer()
    # no budget measured on this station yet: the figure quoted is said to be the recipe's default
    assert "(the recipe's default, not yet measured on this station)" in window.errors.summary.text()
    assert "S-order run: max error" in window.log.toPlainText() and "fine positioning:" in window.log.toPlainText()


def test_no_two_actions_of_the_window_share_a_shortcut(window):
    """A key sequence given twice is ambiguous to Qt: neither action fires."""
    from PySide6 import QtGui

    seen = {}
    for a in window.findChildren(QtGui.QAction):
        for key in a.shortcuts():
            text = key.toString()
            assert text not in seen or seen[text] is a, f"{text}: {seen.get(text) and seen[text].text()!r} and {a.text()!r}"
            seen[text] = a
    assert "Ctrl+R" in seen and "Ctrl+Shift+R" in seen and "Ctrl+Shift+F" in seen


def test_the_far_chips_run_is_in_the_stage_menu_and_titled_as_such(window, qtbot):
    from PySide6 import QtGui

    act = next(a for m in window.menuBar().findChildren(QtWidgets.QMenu) for a in m.actions()
               if "far from the localization point" in a.text())
    assert act.shortcut() == QtGui.QKeySequence("Ctrl+Shift+F")
    act.trigger()
    qtbot.waitUntil(lambda: len(window.actions_.runs) == 1, timeout=60000)
    run = window.actions_.runs[0]
    assert run.far and len(run.results) == 25
    assert window.errors.before.getPlotItem().titleLabel.text.endswith(", far chips)")
    assert "Run of the chips far from the localization point: max error" in window.log.toPlainText()


def test_a_run_the_results_store_cannot_keep_is_shown_and_the_reason_told(window, qtbot, monkeypatch):
    import sqlite3

    def refuse(run):
        raise sqlite3.OperationalError("disk I/O error")

    monkeypatch.setattr(window.station.results, "record", refuse)
    assert window.actions_.s_order_run(2)
    qtbot.waitUntil(lambda: len(window.actions_.runs) == 1, timeout=60000)
    text = window.log.toPlainText()
    assert "S-order run: max error" in text
    assert "could not be recorded" in text and "disk I/O error" in text
    assert window.station.problems == []           # told once


@pytest.mark.parametrize("which", ["toolbar", "stage panel"])
def test_stop_cancels_a_running_job_and_halts_the_table(window, qtbot, which):
    """Both STOP buttons look the same and do the same: a job left running would send its next
    move after the halt (and end in a false hardware fault)."""
    assert not window.cancel_action.isEnabled()            # no job: nothing to cancel
    assert window.actions_.s_order_run(5)
    assert window.cancel_action.isEnabled()
    qtbot.waitUntil(lambda: window.devices.stage.status().state.value == "moving", timeout=20000)
    button = window.toolbar_stop if which == "toolbar" else window.stage_panel.stop_button
    qtbot.mouseClick(button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: not window.actions_.busy, timeout=10000)
    assert window.actions_.runs == [] and not window.cancel_action.isEnabled()
    assert "cancelled" in window.log.toPlainText() and "hardware reported a fault" not in window.log.toPlainText()
    qtbot.waitUntil(lambda: window.devices.stage.status().state.value == "idle", timeout=5000)


def test_inspection_table_follows_the_overlay_both_ways_and_exports(window, qtbot, tmp_path):
    window.inspection_dock.raise_()
    qtbot.waitUntil(lambda: window.inspection.model.rowCount() > 50, timeout=10000)
    model = window.inspection.model
    assert model.rowCount() == len(window.overlay.result)
    # table -> overlay
    window.inspection.table.selectRow(10)
    chip = window.overlay.selected_chip()
    assert chip is not None and chip["id"] == model.rows[10][0]
    # overlay -> table
    res = window.overlay.result
    ids = window.overlay.ids
    named = int(np.flatnonzero(ids > 0)[3])
    window._chip_clicked(float(res.x[named]), float(res.y[named]), False)
    row = window.inspection.table.selectionModel().selectedRows()[0].row()
    assert model.rows[row][0] == ids[named]
    # chips not named yet (cut by the border) come last, without an id: not as a shared "0"
    unnamed = int((ids <= 0).sum())
    assert unnamed > 0 and all(r[0] is None for r in model.rows[len(ids) - unnamed:])
    assert all(r[0] is not None for r in model.rows[:len(ids) - unnamed])
    assert model.data(model.index(len(ids) - 1, 0)) == "—"
    # table positions: the chip's centre plus the encoder position, in µm
    st = window.stage.last_status
    k = window.inspection._index_of_row[row]
    uv = res.centres[k] - window.station.ctx.point
    assert model.rows[row][3] == pytest.approx(st.x_um + window.station.pixel_to_table(uv[None])[0][0], abs=0.5)
    assert model.headerData(3, QtCore.Qt.Orientation.Horizontal) == "X (mm, nominal)", "no calibration yet"
    assert model.data(model.index(row, 3)) == f"{model.rows[row][3] / 1000:.4f}", "shown in mm, as the Stage panel"
    assert window.inspection.export_to(str(tmp_path / "chips"))          # .csv added, and told
    out = tmp_path / "chips.csv"
    lines = out.read_text().splitlines()
    assert lines[0].startswith("id,x_px,y_px,table_x_um") and len(lines) == model.rowCount() + 1
    assert lines[-1].startswith(",") and not any(ln.startswith("0,") for ln in lines)
    assert lines[0].endswith(",flags,table_scale") and lines[1].endswith(",nominal"), "no calibration yet: said"
    assert f"Exported {model.rowCount()} chips to {out}." in window.log.toPlainText()


def test_turning_the_overlay_off_leaves_no_old_chips_in_the_table(window, qtbot, monkeypatch):
    """Live detection stops with the overlay: its last chips are not left to pass for what is in
    view after the table moves (in the table, its export, or for Enter to centre)."""
    from PySide6 import QtWidgets

    window.inspection_dock.raise_()
    qtbot.waitUntil(lambda: window.inspection.model.rowCount() > 50, timeout=10000)
    window.overlay.select_index(3)
    before = window.live_detector.latest()
    window.overlay_action.setChecked(False)
    assert window.inspection.model.rowCount() == 0 and window.overlay.result is None
    assert window.overlay.selected is None
    assert "detection is off" in window.inspection.count_label.text()
    assert window.detect_label.text() == "detection off"
    qtbot.wait(600)                                         # frames go by: nothing comes back
    assert window.inspection.model.rowCount() == 0
    window.overlay_action.setChecked(True)
    window._pull_frame()                                    # the first frame after: not the old chips again
    assert window.overlay.result is None or window.overlay.result is not before.result
    qtbot.waitUntil(lambda: window.inspection.model.rowCount() > 50, timeout=10000)
    assert window.overlay.result is not before.result
    # a failed export names the file chosen, not a temporary one beside it
    said = []
    monkeypatch.setattr(QtWidgets.QMessageBox, "warning", staticmethod(lambda p, t, text: said.append(text)))
    assert not window.inspection.export_to("/proc/no-such-dir/chips.csv")
    assert said == ["Could not write /proc/no-such-dir/chips.csv: No such file or directory."]


def test_chip_ids_are_laid_out_once_per_detection_not_per_frame(window, qtbot):
    labels = window.overlay.labels
    window.live_detector.set_enabled(False)         # no new detections: the ids stand still
    qtbot.wait(500)
    r0, p0 = labels.recorded, labels.painted
    shown = window.frames_shown
    qtbot.waitUntil(lambda: window.frames_shown >= shown + 5 and labels.painted >= p0 + 5, timeout=5000)
    assert labels.recorded == r0, "repainting with new frames replays the ids"
    window.live.view.scaleBy((0.5, 0.5))             # zoomed: the ids move on screen, laid out again
    qtbot.waitUntil(lambda: labels.recorded == r0 + 1, timeout=3000)


def test_a_job_started_as_the_last_one_ends_keeps_the_camera_to_itself(window, qtbot):
    """The live view resumes its grabbing a moment after a job ends: a job started in that
    moment (the wizard's next step started at once) must still have the camera to itself, or
    the live view draws frames and detects on them throughout it."""
    seen = []

    def second(progress, cancel):
        frames = window.grabber.frames
        for _ in range(30):               # 0.3 s: well past the resume's 30 ms
            if cancel.cancelled:
                break
            time.sleep(0.01)
            seen.append((window.grabber.paused, window.grabber.frames - frames))
        return None

    def start_second(_):
        assert window.actions_.run_job("second", second, ended.append) is not None
    ended = []
    assert window.actions_.run_job("first", lambda progress, cancel: None, start_second) is not None
    qtbot.waitUntil(lambda: bool(ended), timeout=10000)
    assert seen and all(paused for paused, _ in seen), "the camera was resumed during the second job"
    assert seen[-1][1] <= 1, "the live view grabbed frames during the second job"
    qtbot.waitUntil(lambda: not window.grabber.paused, timeout=3000)    # and resumes after it


def test_the_chip_table_stays_where_it_was_scrolled_while_a_chip_is_selected(window, qtbot):
    """A refresh marks the selected chip again without scrolling back to it (every 0.4 s it did,
    and the other rows could not be read); a chip picked in the view is brought into sight."""
    window.inspection_dock.raise_()
    window.resizeDocks([window.inspection_dock], [300], QtCore.Qt.Orientation.Vertical)
    qtbot.waitUntil(lambda: window.inspection.model.rowCount() > 50, timeout=10000)
    table, bar = window.inspection.table, window.inspection.table.verticalScrollBar()
    table.selectRow(2)
    chip = window.overlay.selected
    assert chip is not None
    qtbot.waitUntil(lambda: bar.maximum() > 0, timeout=3000)
    bar.setValue(bar.maximum())
    window._refresh_inspection(force=True)
    assert bar.value() == bar.maximum(), "left where the operator scrolled it"
    rows = table.selectionModel().selectedRows()
    assert len(rows) == 1 and window.inspection._index_of_row[rows[0].row()] == window.overlay.selected
    assert table.currentIndex().row() == rows[0].row(), "the keys go on from the chip selected"
    res = window.overlay.result
    window._chip_clicked(float(res.x[chip]), float(res.y[chip]), False)
    assert bar.value() < bar.maximum(), "a chip picked in the view: its row comes into sight"


def test_the_frame_is_drawn_where_the_detector_counts_its_pixels_and_fit_shows_it_whole(window, qtbot):
    """Pixel i covers i − ½ … i + ½ (the centre of the top-left pixel is 0, 0): drawn at 0 … W,
    every outline and the crosshair sat half a pixel up and left of the image."""
    qtbot.waitUntil(lambda: window.live.image_rect() is not None, timeout=5000)
    w, h = window.devices.camera.sensor_size
    r = window.live.image.mapRectToParent(window.live.image.boundingRect())
    assert (r.x(), r.y(), r.width(), r.height()) == (-0.5, -0.5, w, h)
    qtbot.waitUntil(lambda: window.overlay.result is not None, timeout=10000)
    window.live.view.setRange(rect=QtCore.QRectF(100, 100, 50, 50), padding=0.0)     # zoomed in
    window.live.fit_image()
    vr = window.live.view.viewRect()
    # the whole frame in view along its long side, with the chip ids' labels not counted in
    assert vr.left() <= -0.5 and vr.right() >= w - 0.5 and vr.top() <= -0.5 and vr.bottom() >= h - 0.5
    assert min(-0.5 - vr.left(), vr.right() - (w - 0.5)) < 1 or min(-0.5 - vr.top(), vr.bottom() - (h - 0.5)) < 1


def test_the_scale_bar_follows_the_scale_the_station_uses(window, qtbot, tmp_path):
    import cv2

    qtbot.waitUntil(lambda: window.live.image_rect() is not None, timeout=5000)
    st = window.station
    assert not st.calibrated and window.live.um_per_px == st.recipe.nominal_scale_um_per_px
    assert window.live._scale_bar.isVisible()
    img = tmp_path / "other_lens.png"
    cv2.imwrite(str(img), np.zeros((480, 640), np.uint8))
    assert window.open_image(str(img))
    assert window.live.um_per_px is None and not window.live._scale_bar.isVisible(), "another lens, perhaps"
    assert window.back_to_camera()
    assert window.live.um_per_px == window.station.scale_um_per_px


def test_an_uncalibrated_station_gives_chip_positions_as_nominal(window, qtbot):
    qtbot.waitUntil(lambda: window.overlay.result is not None and window.stage.last_status is not None,
                    timeout=10000)
    res = window.overlay.result
    k = int(np.flatnonzero(window.overlay.ids > 0)[0])
    window._chip_clicked(float(res.x[k]), float(res.y[k]), False)
    assert "centred at about X" in window.overlay.info.textItem.toPlainText()
    assert "(nominal scale)" in window.overlay.info.textItem.toPlainText()


def test_enter_on_a_row_of_the_chip_table_centres_that_chip_and_a_detection_off_is_told(window, qtbot,
                                                                                        monkeypatch):
    window.inspection_dock.raise_()
    qtbot.waitUntil(lambda: window.inspection.model.rowCount() > 5, timeout=10000)
    asked = []
    monkeypatch.setattr(window.actions_, "centre_at", lambda x, y, at=None: asked.append((x, y)))
    window.inspection.table.selectRow(3)
    window.inspection.table.setFocus()
    qtbot.waitUntil(lambda: window.inspection.table.hasFocus(), timeout=2000)
    window.return_pressed()
    chip = window.overlay.selected_chip()
    assert asked == [(chip["x"], chip["y"])], "the chip of the row, centred"
    window.overlay_action.setChecked(False)                 # detection off
    window._chip_clicked(100.0, 100.0, True)
    assert "Chip detection is off: View → Chip overlay (O) turns it on" in window.log.toPlainText()
