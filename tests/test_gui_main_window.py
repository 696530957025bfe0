"""The first main window: live frames from the simulated station, clean shutdown, screenshot."""

import subprocess
import sys

import numpy as np
import pytest
from PySide6 import QtGui

from ledloc_gui.gui.main_window import MainWindow
from ledloc_gui.hardware.devices import open_devices


@pytest.fixture
def window(qtbot):
    devices = open_devices(preset="default", seed=3)
    win = MainWindow(devices)
    qtbot.addWidget(win)
    win.show()
    yield win
    win.shutdown()


def test_live_view_shows_the_newest_camera_frame(window, qtbot):
    qtbot.waitUntil(lambda: window.frames_shown >= 3, timeout=5000)
    shown = window.live.image.image
    w, h = window.devices.camera.sensor_size
    assert shown.shape == (h, w)
    # the picture is the wafer: bright chips on a dark street
    assert np.percentile(shown, 90) > 120 and np.percentile(shown, 10) < 80
    assert "Simulated station (default, seed 3)" in window.connection_label.text()


def test_status_bar_follows_the_table(window, qtbot):
    window.devices.stage.move_to(151_000, 149_000)
    qtbot.waitUntil(lambda: "X 151.000 mm" in window.position_label.text(), timeout=3000)
    assert "Y 149.000 mm" in window.position_label.text()


def test_on_a_narrow_screen_the_long_status_labels_shorten_first(window, qtbot):
    window.resize(1280, 720)
    long = "calibrated: physical, 12 min old, verified within ±1.14 µm" + " and more words" * 5
    window.calibration_label.setText(long)
    window.drift_label.setText("calibration drifted")
    labels = (window.position_label, window.drift_label, window.fps_label)
    # laid out once the event loop has run (the live labels change meanwhile: wait, do not sleep)
    qtbot.waitUntil(lambda: all(lab.width() >= lab.sizeHint().width() for lab in labels), timeout=3000)
    assert window.calibration_label.width() < window.calibration_label.sizeHint().width()
    assert window.calibration_label.toolTip() == long, "the whole text is in the tooltip"
    window.calibration_label.setText("NOT calibrated (nominal scale)")
    window.drift_label.setText("")
    qtbot.waitUntil(lambda: all(lab.width() <= lab.sizeHint().width() + 2
                                for lab in (window.calibration_label, window.drift_label)), timeout=3000)
    window.report("Select a chip first: click one in the live view, then press Return to centre it.")
    assert len(window.statusBar().currentMessage()) > 25, "a message still has room beside the labels"


def test_closing_stops_the_grabber_thread(window, qtbot):
    qtbot.waitUntil(lambda: window.grabber.running, timeout=2000)
    window.close()
    assert not window.grabber.running


def test_app_quits_after_and_saves_a_screenshot(tmp_path):
    shot = tmp_path / "shot.png"
    r = subprocess.run([sys.executable, "-m", "ledloc_gui.app", "--sim", "--quit-after", "1.5",
                        "--screenshot", str(shot)], capture_output=True, text=True, timeout=60,
                       env={**__import__("os").environ, "QT_QPA_PLATFORM": "offscreen"})
    assert r.returncode == 0, r.stderr
    img = QtGui.QImage(str(shot))
    assert not img.isNull() and img.width() >= 640 and img.height() >= 480


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_a_terminate_or_ctrl_c_closes_the_app_as_quit_does(tmp_path, sig):
    """A logout or shutdown (SIGTERM) and Ctrl-C in its terminal close the window cleanly:
    the settings of the session are written, the exit is clean."""
    import os
    import signal
    import time

    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen"}
    p = subprocess.Popen([sys.executable, "-m", "ledloc_gui.app", "--sim", "--quit-after", "120"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        # the station is up once its results store exists (the window is built just after)
        deadline = time.monotonic() + 60
        while not (tmp_path / "data" / "results.sqlite").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert (tmp_path / "data" / "results.sqlite").exists()
        time.sleep(1.0)                    # past the first frames: a session to keep
        p.send_signal(getattr(signal, sig))
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert (tmp_path / "config" / "settings.json").exists()
    assert "Traceback" not in err


def test_app_help_and_bad_arguments():
    r = subprocess.run([sys.executable, "-m", "ledloc_gui.app", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "--screenshot" in r.stdout and "--quit-after" in r.stdout
    r = subprocess.run([sys.executable, "-m", "ledloc_gui.app", "--preset", "moon"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "invalid choice" in r.stderr and "Traceback" not in r.stderr


def test_the_simulated_station_comes_back_as_it_was_set_and_a_bad_saved_preset_is_told():
    from types import SimpleNamespace

    from ledloc_gui.app import build_parser, sim_choice

    msgs = []
    assert sim_choice(build_parser().parse_args([]), {"preset": "paper", "seed": 7}, msgs) == ("paper", 7)
    assert sim_choice(build_parser().parse_args(["--sim"]), {"preset": "paper", "seed": 7}, msgs) == ("paper", 7)
    assert sim_choice(build_parser().parse_args(["--seed", "2"]), {"preset": "paper", "seed": 7}, msgs) == ("paper", 2)
    assert msgs == []
    assert sim_choice(SimpleNamespace(preset=None, seed=None), {"preset": "moon", "seed": -3}, msgs) == ("default", 0)
    assert "'moon'" in msgs[0] and "-3" in msgs[1]


def test_a_bad_preset_in_the_settings_starts_the_app_all_the_same(tmp_path):
    import json
    import os

    cfg = tmp_path / "cfg"
    cfg.mkdir()
    (cfg / "settings.json").write_text(json.dumps({"version": 1, "hardware": {"preset": "moon"}}))
    shot = tmp_path / "shot.png"
    r = subprocess.run([sys.executable, "-m", "ledloc_gui.app", "--quit-after", "1.5", "--screenshot", str(shot)],
                       capture_output=True, text=True, timeout=60,
                       env={**os.environ, "QT_QPA_PLATFORM": "offscreen", "LEDLOC_CONFIG_DIR": str(cfg),
                            "LEDLOC_DATA_DIR": str(tmp_path / "data")})
    assert r.returncode == 0, r.stderr
    assert shot.exists()


def test_the_window_fits_a_laptop_screen_and_the_panels_scroll_instead(window, qtbot):
    # the panels side by side once held the window at 1074 px, taller than a 768 px laptop
    assert window.minimumSizeHint().height() <= 700 and window.minimumSizeHint().width() <= 1024
    window.resize(1366, 700)
    qtbot.waitUntil(lambda: window.height() == 700, timeout=2000)
    assert window.stage_panel.stop_button.isVisibleTo(window)


def test_a_long_message_is_cut_with_an_ellipsis_and_kept_whole(window, qtbot):
    msg = "The calibration has drifted: rotation +2.643°, scale +15606 ppm; recalibrate before chips are misplaced."
    window.report(msg)
    shown = window.statusBar().currentMessage()
    assert shown == msg or shown.endswith("…")
    assert window.statusBar().toolTip() == msg and msg in window.log.toPlainText()


def test_a_settings_file_with_damaged_entries_still_opens_the_window_and_says_so(qtbot):
    import json

    from ledloc_gui.core.settings import Settings, config_dir

    config_dir().mkdir(parents=True, exist_ok=True)
    (config_dir() / "settings.json").write_text(json.dumps(
        {"version": 1, "hardware": {"camera_settings": {"sim": 5}},
         "ui": {"window_state": "é", "jog_speed_um_s": 2_000_000, "jog_step_um": 500.0}}))
    win = MainWindow(open_devices(preset="ideal", seed=1), Settings.load())
    qtbot.addWidget(win)
    try:
        log = win.log.toPlainText()
        assert "holds values that cannot be used" in log and "hardware.camera_settings.sim = 5" in log
        assert win.stage_panel.jog_speed_um_s == 10_000.0, "the default speed, not the table's top speed"
        assert win.stage_panel.step_um == 500.0, "the good values are in use"
    finally:
        win.shutdown()


def test_settings_that_cannot_be_saved_are_told_at_the_start_and_on_the_terminal_at_close(qtbot, tmp_path,
                                                                                         monkeypatch, capsys):
    """The folder is no folder (a read-only profile, a full disk alike): the start says the
    changes will not survive; at close, the failure reaches the terminal, not only the closing
    window's messages."""
    from ledloc_gui.core.settings import Settings

    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    monkeypatch.setenv("LEDLOC_CONFIG_DIR", str(blocker / "config"))
    win = MainWindow(open_devices(preset="ideal", seed=1), Settings.load())
    qtbot.addWidget(win)
    win.show()
    assert "The settings cannot be saved in" in win.log.toPlainText()
    assert "will not be there after a restart" in win.log.toPlainText()
    win.close()
    assert "ledloc-gui: The settings could not be saved to" in capsys.readouterr().err


def test_settings_that_can_be_saved_say_nothing_of_it(qtbot, capsys):
    from ledloc_gui.core.settings import Settings

    win = MainWindow(open_devices(preset="ideal", seed=1), Settings.load())
    qtbot.addWidget(win)
    win.show()
    assert "cannot be saved" not in win.log.toPlainText()
    win.close()
    assert "could not be saved" not in capsys.readouterr().err and Settings.load().path.exists()
