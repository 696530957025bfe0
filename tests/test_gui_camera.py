"""Camera controls, opening a recorded image, and closing the window in the middle of a run."""

import threading
import time

import cv2
import numpy as np
import pytest

from ledloc_gui.core.settings import Settings
from ledloc_gui.gui.main_window import MainWindow
from ledloc_gui.hardware.devices import open_devices


@pytest.fixture
def window(qtbot):
    win = MainWindow(open_devices(preset="default", seed=2), Settings.load())
    qtbot.addWidget(win)
    win.show()
    qtbot.waitUntil(lambda: win.frames_shown > 0, timeout=10000)
    yield win
    win.shutdown()


def test_exposure_and_gain_reach_the_camera(window, qtbot):
    panel = window.camera_panel
    assert panel.exposure.isEnabled() and panel.gain.isEnabled()
    panel.exposure.setValue(7.5)
    panel.gain.setValue(2.0)
    qtbot.waitUntil(lambda: window.devices.camera.settings()["exposure_ms"] == 7.5
                    and window.devices.camera.settings()["gain"] == 2.0, timeout=3000)


def test_a_recorded_image_opens_in_place_of_the_camera(window, qtbot, tmp_path):
    img, _ = window.devices.station.frame("accurate")
    path = tmp_path / "wafer.png"
    cv2.imwrite(str(path), img)
    assert window.open_image(str(path))
    qtbot.waitUntil(lambda: window.overlay.result is not None and len(window.overlay.result) > 100, timeout=15000)
    assert "wafer.png" in window.connection_label.text()
    # ids in reading order for the whole chips only: those cut by the border get none, as live
    res, ids = window.overlay.result, window.overlay.ids
    assert (ids[~res.whole] == 0).all() and sorted(ids[res.whole].tolist()) == list(range(1, res.whole.sum() + 1))
    assert not window.open_image(str(tmp_path / "missing.png"))
    assert "Cannot open" in window.log.toPlainText()
    # the table's jobs need the live camera: the image would not follow the moves
    before = tuple(window.devices.stage.position())
    assert not window.actions_.s_order_run(5)
    res = window.overlay.result
    k = int(np.flatnonzero(res.flags == 0)[0])
    window.live.chipClicked.emit(float(res.x[k]), float(res.y[k]), True)
    assert "needs the live camera" in window.log.toPlainText() and not window.actions_.busy
    assert tuple(window.devices.stage.position()) == before
    # and its chips have no table position (where the table is now says nothing about them)
    window.inspection_dock.show()
    window.inspection_dock.raise_()
    window._refresh_inspection(force=True)
    assert all(np.isnan(r[3]) and np.isnan(r[4]) for r in window.inspection.model.rows)


def test_back_to_the_live_camera_from_an_image_keeps_the_station(window, qtbot, tmp_path):
    """File → Back to the live camera, or OK in the hardware settings, leaves the image for the
    camera it stood in for: the same simulated station, its table and wafer, not a new one."""
    station, stage = window.devices.station, window.devices.stage
    img, _ = station.frame("accurate")
    cv2.imwrite(str(tmp_path / "wafer.png"), img)
    assert not window.back_action.isEnabled()
    window.settings.data["hardware"]["camera"] = "folder"     # the settings name another camera than the one in use
    assert window.open_image(str(tmp_path / "wafer.png"))
    assert window.hardware_in_use()["camera"] == "sim", "the dialog names the camera OK brings back"
    assert window.back_to_camera()
    window.settings.data["hardware"]["camera"] = "sim"
    for back in (window.back_action.trigger, lambda: (window.open_hardware_dialog(), window.hardware_dialog.accept())):
        assert window.open_image(str(tmp_path / "wafer.png"))
        assert window.back_action.isEnabled() and not window.camera_sees_table
        assert "File → Back to the live camera" in window.log.toPlainText()
        back()
        assert window.devices.camera_plugin == "sim" and window.camera_sees_table
        assert window.devices.station is station and window.devices.stage is stage
        assert not window.back_action.isEnabled()
        assert window.connection_label.text() == "Simulated station (default, seed 2)"
        assert "Back to the live camera: Simulated station (default, seed 2)." in window.log.toPlainText()
        n = window.frames_shown
        qtbot.waitUntil(lambda: window.frames_shown > n + 2, timeout=10000)     # live frames again
    assert window.actions_.s_order_run(4)                  # the table's jobs work again
    window.actions_.cancel()
    qtbot.waitUntil(lambda: not window.actions_.busy, timeout=10000)


def test_an_image_of_chips_of_another_size_says_so_once(window, qtbot, tmp_path):
    """Frames of another lens (chips 0.6 times the recipe's): the overlay is empty, and the
    messages say why, once, not on every frame; a right image takes the warning away."""
    img, _ = window.devices.station.frame("accurate")
    small = cv2.resize(img, None, fx=0.6, fy=0.6, interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(tmp_path / "small.png"), small)
    cv2.imwrite(str(tmp_path / "right.png"), img)
    assert window.open_image(str(tmp_path / "small.png"))
    qtbot.waitUntil(lambda: "Live detection: no chip of" in window.log.toPlainText(), timeout=15000)
    qtbot.wait(1000)                                   # several detections of the same frame
    assert window.log.toPlainText().count("Live detection:") == 1
    assert "check the chip size" in window.detect_label.toolTip()
    assert window.open_image(str(tmp_path / "right.png"))
    qtbot.waitUntil(lambda: window.overlay.result is not None and len(window.overlay.result) > 100, timeout=15000)
    assert window.detect_label.toolTip() == ""


def test_closing_in_the_middle_of_a_run_stops_the_table_and_joins_every_thread(qtbot):
    win = MainWindow(open_devices(preset="default", seed=2), Settings.load())
    qtbot.addWidget(win)
    win.show()
    qtbot.waitUntil(lambda: win.station is not None and win.frames_shown > 0, timeout=10000)
    before = {t.name for t in threading.enumerate()}
    assert win.actions_.s_order_run(5)
    qtbot.waitUntil(lambda: win.devices.stage.status().state.value == "moving", timeout=20000)
    t0 = time.monotonic()
    win.close()
    took = time.monotonic() - t0
    names = {t.name for t in threading.enumerate() if t.is_alive()}
    leftover = {n for n in names if n.startswith(("job-", "stage-", "live-", "grabber"))}
    assert leftover == set(), f"threads still alive after close: {leftover} (close took {took:.2f} s)"
    assert not win.devices.station.table.is_moving()
    assert before  # the window had its threads running before
