"""Recording the live camera from the window: the dialog, the Record toggle, its status, the
end told in the messages, and the frames with their table positions on disk."""

from __future__ import annotations

import csv

import pytest

from ledloc_gui.core.settings import Settings
from ledloc_gui.gui.main_window import MainWindow
from ledloc_gui.hardware.cameras.recording import INDEX_NAME, save_frame
from ledloc_gui.hardware.camera import Frame
from ledloc_gui.hardware.devices import open_devices

import numpy as np


@pytest.fixture
def window(qtbot):
    win = MainWindow(open_devices(preset="default", seed=3))
    qtbot.addWidget(win)
    win.show()
    yield win
    win.shutdown()


def rows(folder):
    with open(folder / INDEX_NAME, newline="") as fh:
        return list(csv.DictReader(fh))


def open_dialog(win, qtbot):
    win.recording.action.trigger()
    qtbot.waitUntil(lambda: getattr(win.recording, "dialog", None) is not None and win.recording.dialog.isVisible(),
                    timeout=3000)
    return win.recording.dialog


def test_record_while_jogging_then_stop(window, qtbot, tmp_path):
    """The dialog starts a recording; the table moves meanwhile; Stop ends it with a row for
    every frame, the table position of each, and the end told in the messages."""
    dlg = open_dialog(window, qtbot)
    assert not window.recording.action.isChecked()            # not before it runs
    assert str(tmp_path / "data" / "recordings") in dlg.folder.text()   # a new folder of its own, by default
    dlg.folder.setText(str(tmp_path / "rec"))
    dlg.accept()
    assert not dlg.isVisible() and window.recording.action.isChecked()
    assert window.recording.action.text() == "Stop &recording"
    window.stage.controller.move_to(151_000, 150_000, speed_um_s=2_000)
    qtbot.waitUntil(lambda: window.recording.recording is not None and window.recording.recording.frames >= 5,
                    timeout=15_000)
    qtbot.waitUntil(lambda: "REC" in window.recording.status_label.text(), timeout=3000)
    window.recording.action.trigger()                           # Stop recording
    qtbot.waitUntil(lambda: window.recording.recording is None, timeout=5000)
    assert not window.recording.action.isChecked() and window.recording.action.isEnabled()
    assert window.recording.status_label.text() == ""
    got = rows(tmp_path / "rec")
    files = sorted(p.name for p in (tmp_path / "rec").glob("frame_*.png"))
    assert [r["file"] for r in got] == files and len(files) >= 5
    xs = [float(r["table_x_um"]) for r in got]
    assert all(150_000 - 1 <= x <= 151_000 + 1 for x in xs) and xs == sorted(xs)   # the move, in order
    assert f"Recording ended: {len(files)} frames in {tmp_path / 'rec'}" in window.log.toPlainText()
    window.save_ui()
    assert Settings.load().data["ui"]["record_folder"] == str(tmp_path), "new recordings go beside it"


def test_stop_leaves_the_window_free_while_the_last_rows_wait_for_the_table(window, qtbot, tmp_path, monkeypatch):
    """The last frames' rows wait for the table's next readout (or the disk): Stop does not hold
    the window meanwhile, says the recording is ending, and the rows all come."""
    import threading

    from ledloc_gui.hardware.cameras import recording

    readout = threading.Event()
    ready = recording.TrackPosition.ready
    monkeypatch.setattr(recording.TrackPosition, "ready", lambda self, f: readout.is_set() and ready(self, f))
    assert window.recording.start(str(tmp_path / "rec")) == ""
    qtbot.waitUntil(lambda: window.recording.recording.frames >= 3, timeout=15_000)
    window.recording.action.trigger()                           # Stop recording
    rec = window.recording.recording
    assert rec is not None and rec.stopping                     # back at once, the rows still to come
    assert "Stopping the recording" in window.recording.label.text()
    assert "stopping" in window.recording.status_label.text()
    assert not window.recording.action.isEnabled()
    assert "still ending" in window.recording.start(str(tmp_path / "other"))
    window.recording.stop("the camera was closed")              # a second stop meanwhile keeps the first's reason
    readout.set()
    qtbot.waitUntil(lambda: window.recording.recording is None, timeout=5000)
    got = rows(tmp_path / "rec")
    assert len(got) == rec.frames and all(r["table_x_um"] for r in got)
    assert window.recording.action.isEnabled() and not window.recording.action.isChecked()
    assert f"Recording ended: {rec.frames} frames in {tmp_path / 'rec'}" in window.log.toPlainText()
    assert "camera was closed" not in window.log.toPlainText()


def test_a_folder_that_holds_a_recording_is_refused_in_the_dialog(window, qtbot, tmp_path):
    save_frame(Frame(np.zeros((8, 8), np.uint8), 0.0, 1.0, 1.0, 0), tmp_path / "used")
    dlg = open_dialog(window, qtbot)
    dlg.folder.setText(str(tmp_path / "used"))
    dlg.accept()
    assert dlg.isVisible() and "already holds a recording of 1 frame" in dlg.problem.text()
    assert window.recording.recording is None and not window.recording.action.isChecked()
    dlg.folder.setText("")
    dlg.accept()
    assert dlg.isVisible() and "Choose a folder" in dlg.problem.text()
    dlg.reject()
    assert not window.recording.action.isChecked()


def test_a_recording_with_a_count_ends_by_itself_and_a_device_change_ends_one_running(window, qtbot, tmp_path):
    assert window.recording.start(str(tmp_path / "three"), interval_s=0.0, count=3) == ""
    qtbot.waitUntil(lambda: window.recording.recording is None, timeout=15_000)
    assert len(rows(tmp_path / "three")) == 3 and not window.recording.action.isChecked()
    assert "Recording ended: 3 frames" in window.log.toPlainText()
    assert window.recording.start(str(tmp_path / "open")) == ""
    qtbot.waitUntil(lambda: window.recording.recording.frames >= 2, timeout=15_000)
    window.switch_devices(open_devices(preset="default", seed=4))
    assert window.recording.recording is None                   # ended with the camera it recorded
    assert len(rows(tmp_path / "open")) == len(list((tmp_path / "open").glob("frame_*.png"))) >= 2


def test_a_recorded_image_is_recorded_without_a_table_position(window, qtbot, tmp_path):
    """An image opened in place of the camera does not follow the table: its frames get no
    position (the table's would be wrong for them)."""
    import cv2

    img, _ = window.devices.station.frame("fast")
    cv2.imwrite(str(tmp_path / "wafer.png"), img)
    assert window.open_image(str(tmp_path / "wafer.png"))
    assert window.recording.start(str(tmp_path / "rec"), count=1) == ""
    qtbot.waitUntil(lambda: window.recording.recording is None, timeout=15_000)
    got = rows(tmp_path / "rec")
    assert len(got) == 1 and got[0]["table_x_um"] == "" and got[0]["table_y_um"] == ""


def test_choose_folder_puts_a_new_folder_inside_the_one_chosen(window, qtbot, tmp_path, monkeypatch):
    from PySide6 import QtWidgets

    save_frame(Frame(np.zeros((8, 8), np.uint8), 0.0, 1.0, 1.0, 0), tmp_path / "recordings")
    dlg = open_dialog(window, qtbot)
    name = dlg.folder.text().rsplit("/", 1)[-1]
    monkeypatch.setattr(QtWidgets.QFileDialog, "getExistingDirectory",
                        staticmethod(lambda *a, **k: str(tmp_path / "recordings")))
    dlg._browse()
    assert dlg.folder.text() == str(tmp_path / "recordings" / name)     # not into the folder itself
    dlg.reject()


def test_a_job_pauses_the_recording_visibly_and_a_fault_stays_in_sight(window, qtbot, tmp_path, monkeypatch):
    assert window.recording.start(str(tmp_path / "rec")) == ""
    qtbot.waitUntil(lambda: window.recording.recording.frames >= 1, timeout=15_000)
    window.grabber.pause()                          # as a station job does
    qtbot.waitUntil(lambda: "paused" in window.recording.status_label.text(), timeout=3000)
    assert "a station job has the camera" in window.recording.label.text()
    import ledloc_gui.hardware.cameras.recording as recording

    def no_space(path, data):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(recording, "write_atomic", no_space)
    window.grabber.resume()
    qtbot.waitUntil(lambda: window.recording.recording is None, timeout=15_000)
    assert "No space left on device" in window.recording.label.text()
    assert "stopped after" in window.log.toPlainText()


def test_a_replayed_recording_shows_each_frames_own_time_and_position(window, qtbot, tmp_path):
    for i in range(3):
        save_frame(Frame(np.full((64, 80), 40 * i, np.uint8), 5.0 + i, 1.0, 1.0, i), tmp_path / "rec",
                   table_um=(152_100.0 + i * 1000, 151_400.0))
    assert window.open_image(str(tmp_path / "rec"))
    qtbot.waitUntil(lambda: "recorded at X 15" in window.fps_label.text(), timeout=5000)
    assert "mm Y 151.400 mm" in window.fps_label.text() and "frame at" in window.fps_label.text()
