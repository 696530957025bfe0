"""The stage panel and keyboard jogging on the simulated station, driven as an operator would."""

import json

import pytest
from PySide6 import QtCore, QtWidgets

from ledloc_gui.core.settings import Settings
from ledloc_gui.gui.main_window import MainWindow
from ledloc_gui.hardware.devices import open_devices
from ledloc_gui.hardware.sim.protocol_simgrbl import board_for
from ledloc_gui.hardware.stage import StageState

Key = QtCore.Qt.Key


def make_window(qtbot, settings=None):
    win = MainWindow(open_devices(preset="ideal", seed=1), settings or Settings.load())
    qtbot.addWidget(win)
    win.show()
    win.activateWindow()
    qtbot.waitUntil(lambda: win.stage.last_status is not None, timeout=3000)
    return win


@pytest.fixture
def window(qtbot):
    win = make_window(qtbot)
    yield win
    win.shutdown()


def table_xy(win):
    return tuple(win.devices.stage.position())


def idle(win):
    return win.devices.stage.status().state is StageState.IDLE


def test_jog_buttons_move_the_table_by_the_step(window, qtbot):
    panel = window.stage_panel
    x0, y0 = table_xy(window)
    panel.set_step_um(500)
    qtbot.mouseClick(panel.jog_buttons["+X"], QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: table_xy(window)[0] == pytest.approx(x0 + 500, abs=0.01) and idle(window), timeout=3000)
    panel.set_step_um(50)
    qtbot.mouseClick(panel.jog_buttons["-Y"], QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: table_xy(window)[1] == pytest.approx(y0 - 50, abs=0.01) and idle(window), timeout=3000)
    assert table_xy(window)[0] == pytest.approx(x0 + 500, abs=0.01)
    qtbot.waitUntil(lambda: f"{(x0 + 500) / 1000:.3f}" in panel.x_label.text(), timeout=2000)


def test_a_held_arrow_key_jogs_and_its_release_stops(window, qtbot):
    panel = window.stage_panel
    panel.speed_spin.setValue(20.0)
    window.live.setFocus()
    x0, _ = table_xy(window)
    qtbot.keyPress(window.live, Key.Key_Right)
    qtbot.waitUntil(lambda: table_xy(window)[0] > x0 + 200, timeout=3000)
    assert window.devices.stage.status().state is StageState.JOG
    qtbot.keyRelease(window.live, Key.Key_Right)
    qtbot.waitUntil(lambda: idle(window), timeout=3000)
    stopped = table_xy(window)[0]
    qtbot.wait(200)
    assert table_xy(window)[0] == stopped, "the table stays where it stopped"
    assert x0 + 200 < stopped < x0 + 100_000


def start_held_jog(window, qtbot, key=Key.Key_Right):
    window.stage_panel.speed_spin.setValue(20.0)
    window.live.setFocus()
    x0, y0 = table_xy(window)
    qtbot.keyPress(window.live, key)
    qtbot.waitUntil(lambda: abs(table_xy(window)[0] - x0) + abs(table_xy(window)[1] - y0) > 200, timeout=3000)


def test_a_held_jog_ends_on_release_even_after_the_focus_moved_to_a_field(window, qtbot):
    start_held_jog(window, qtbot)
    window.stage_panel.go_x.setFocus()          # a number field, where arrows are the field's
    qtbot.keyRelease(window.stage_panel.go_x, Key.Key_Right)
    qtbot.waitUntil(lambda: idle(window), timeout=3000)


def test_a_held_jog_ends_when_the_window_loses_the_keyboard(window, qtbot):
    start_held_jog(window, qtbot)
    QtWidgets.QApplication.sendEvent(window, QtCore.QEvent(QtCore.QEvent.Type.WindowDeactivate))
    qtbot.waitUntil(lambda: idle(window), timeout=3000)


def test_a_second_arrow_takes_over_the_jog(window, qtbot):
    start_held_jog(window, qtbot, Key.Key_Right)
    qtbot.keyPress(window.live, Key.Key_Up)        # Right still held
    qtbot.keyRelease(window.live, Key.Key_Right)
    qtbot.wait(300)                                # the first jog has braked by now
    x1, y1 = table_xy(window)
    qtbot.waitUntil(lambda: table_xy(window)[1] < y1 - 200, timeout=3000)
    assert table_xy(window)[0] == pytest.approx(x1), "only the second arrow's direction is jogged"
    qtbot.keyRelease(window.live, Key.Key_Up)
    qtbot.waitUntil(lambda: idle(window), timeout=3000)


def test_arrow_keys_in_the_chip_table_move_through_it_not_the_machine(window, qtbot):
    window.inspection_dock.show()
    window.inspection_dock.raise_()
    window.inspection.table.setFocus()
    before = table_xy(window)
    qtbot.keyPress(window.inspection.table, Key.Key_Down)
    qtbot.wait(300)
    qtbot.keyRelease(window.inspection.table, Key.Key_Down)
    assert table_xy(window) == before and idle(window)


def test_shift_arrow_makes_one_step(window, qtbot):
    window.stage_panel.set_step_um(10)
    window.live.setFocus()
    _, y0 = table_xy(window)
    qtbot.keyPress(window.live, Key.Key_Down, QtCore.Qt.KeyboardModifier.ShiftModifier)
    qtbot.keyRelease(window.live, Key.Key_Down, QtCore.Qt.KeyboardModifier.ShiftModifier)
    qtbot.waitUntil(lambda: table_xy(window)[1] == pytest.approx(y0 + 10, abs=0.01) and idle(window), timeout=3000)


def test_stop_halts_a_long_move(window, qtbot):
    x0, y0 = table_xy(window)
    window.stage.controller.move_to(x0 + 100_000, y0, speed_um_s=50_000)
    qtbot.waitUntil(lambda: table_xy(window)[0] > x0 + 2_000, timeout=3000)
    qtbot.mouseClick(window.toolbar_stop, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: idle(window), timeout=3000)
    x = table_xy(window)[0]
    assert x0 + 2_000 < x < x0 + 20_000
    qtbot.wait(300)
    assert table_xy(window)[0] == x
    assert "STOP: the table was halted." in window.log.toPlainText(), "the stop is on record"


def test_go_to_refuses_targets_outside_the_travel(window, qtbot):
    panel = window.stage_panel
    panel.go_x.setValue(320.0)
    assert not panel.go_button.isEnabled()
    assert "Outside the travel" in panel.limit_label.text()
    panel.go_x.setValue(120.5)
    panel.go_y.setValue(80.25)
    assert panel.go_button.isEnabled()
    qtbot.mouseClick(panel.go_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: table_xy(window) == pytest.approx((120_500, 80_250), abs=0.01) and idle(window),
                    timeout=5000)


def hard_limit_alarm(window, qtbot):
    """The simulated controller raises a hard-limit alarm in the middle of the next move."""
    board = board_for(window.devices.station)
    board.faults.alarm_after_s = 0.05
    x0, y0 = table_xy(window)
    window.stage.controller.move_to(x0 + 50_000, y0)
    qtbot.waitUntil(lambda: "ALARM" in window.stage_panel.state_label.text(), timeout=5000)


def test_an_alarm_is_shown_in_plain_words_and_cleared_by_homing(window, qtbot):
    hard_limit_alarm(window, qtbot)
    assert "Home it" in window.stage_panel.alarm_label.text()
    # the last figures before the alarm are doubtful: greyed, and the tooltip says why
    assert "9e9e9e" in window.stage_panel.x_label.styleSheet()
    assert "may not be there" in window.stage_panel.x_label.toolTip()
    window.stage_panel.jog_step(1, 0)
    qtbot.waitUntil(lambda: "alarm" in window.stage_panel.message.text().lower()
                    and "Jog" in window.stage_panel.message.text(), timeout=3000)
    qtbot.mouseClick(window.stage_panel.home_button, QtCore.Qt.MouseButton.LeftButton)
    # while homing the controller reports nothing: the figures are greyed and the panel says why
    panel = window.stage_panel
    qtbot.waitUntil(lambda: "Homing" in panel.state_label.text(), timeout=5000)
    assert "reports no position until it is done" in panel.alarm_label.text()
    assert "9e9e9e" in panel.x_label.styleSheet() and "homing began" in panel.x_label.toolTip()
    qtbot.waitUntil(lambda: "Idle" in panel.state_label.text(), timeout=10000)
    assert panel.alarm_label.text() == "" and panel.x_label.styleSheet() == ""


def test_unlocking_after_a_limit_alarm_shows_the_position_is_doubtful_until_homed(window, qtbot):
    hard_limit_alarm(window, qtbot)
    qtbot.mouseClick(window.stage_panel.unlock_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: "Idle" in window.stage_panel.state_label.text()
                    and "position may be lost" in window.stage_panel.alarm_label.text(), timeout=10000)
    qtbot.mouseClick(window.stage_panel.home_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: "Idle" in window.stage_panel.state_label.text()
                    and window.stage_panel.alarm_label.text() == "", timeout=10000)


def test_settings_survive_a_restart(qtbot):
    win = make_window(qtbot)
    win.stage_panel.set_step_um(5000)
    win.stage_panel.speed_spin.setValue(42.0)
    win.camera_panel.exposure.setValue(7.25)
    win.camera_panel.gain.setValue(2.5)
    win.log_dock.hide()
    win.overlay_action.setChecked(False)
    win.close()
    again = make_window(qtbot)
    try:
        assert again.devices.camera.settings()["exposure_ms"] == pytest.approx(7.25)
        assert again.camera_panel.gain.value() == pytest.approx(2.5)
        assert again.stage_panel.step_um == 5000
        assert again.stage_panel.jog_speed_um_s == pytest.approx(42_000)
        assert again.log_dock.isHidden() and not again.stage_dock.isHidden()
        assert not again.overlay_action.isChecked() and not again.overlay.curves["ok"].isVisible()
        # the offscreen screen is no real one: a placement there must not replace the real one
        assert again.settings.data["ui"]["geometry"] == ""
    finally:
        again.shutdown()


def test_a_damaged_settings_file_is_kept_aside_and_the_app_starts(qtbot):
    path = Settings().path
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('{"version": 1, "ui": {"jog_step_um": ')
    win = make_window(qtbot)
    try:
        assert win.stage_panel.step_um == 100
        kept = list(path.parent.glob("settings.json.damaged-*"))
        assert len(kept) == 1 and kept[0].read_text().startswith('{"version": 1')
        assert "could not be read" in win.log.toPlainText()
    finally:
        win.close()
    assert json.loads(path.read_text())["version"] == 1


def test_manual_moves_are_refused_while_a_job_moves_the_table(window, qtbot):
    import time

    def job(progress, cancel):
        while not cancel.cancelled:
            time.sleep(0.01)
        cancel.check()

    panel = window.stage_panel
    before = table_xy(window)
    assert window.actions_.run_job("Test run", job, lambda *_: None) is not None
    assert not panel.jog_buttons["+X"].isEnabled() and not panel.go_button.isEnabled()
    assert not panel.home_button.isEnabled() and panel.hold_button.isEnabled() and panel.stop_button.isEnabled()
    panel.go_x.setValue(before[0] / 1000 + 5)
    assert not panel.go_button.isEnabled()
    panel.go_to()
    window.live.setFocus()
    qtbot.keyPress(window.live, Key.Key_Right)
    qtbot.wait(300)
    qtbot.keyRelease(window.live, Key.Key_Right)
    assert table_xy(window) == before and idle(window)
    assert "Test run is moving the table" in panel.message.text()
    window.stop_all()                                   # STOP ends the job; manual moves are back
    qtbot.waitUntil(lambda: not window.actions_.busy, timeout=3000)
    assert panel.jog_buttons["+X"].isEnabled() and panel.go_button.isEnabled()
    assert "is moving the table" not in panel.message.text(), "the refusal went with its job"
    panel.go_x.setValue(before[0] / 1000 + 5)
    qtbot.mouseClick(panel.go_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: table_xy(window)[0] == pytest.approx(before[0] + 5000, abs=0.01), timeout=5000)


def test_enter_in_a_go_to_field_goes_there_and_does_not_centre_a_chip(window, qtbot):
    panel = window.stage_panel
    x0, y0 = table_xy(window)
    centred = []
    window.centre_selected = lambda: centred.append(True)
    panel.go_x.setFocus()
    panel.go_x.selectAll()
    qtbot.keyClicks(panel.go_x, f"{x0 / 1000 + 2:.3f}")
    qtbot.keyClick(panel.go_x, Key.Key_Return)
    qtbot.waitUntil(lambda: table_xy(window)[0] == pytest.approx(x0 + 2000, abs=0.01) and idle(window), timeout=5000)
    assert not centred
    window.live.setFocus()
    qtbot.keyClick(window.live, Key.Key_Return)          # elsewhere Enter centres the selected chip
    assert centred


def test_a_target_typed_in_um_by_mistake_is_refused_not_cut_short(window, qtbot):
    panel = window.stage_panel
    panel.go_x.setFocus()
    panel.go_x.selectAll()
    qtbot.keyClicks(panel.go_x, "150000")
    assert panel.go_x.value() == pytest.approx(150000)
    assert not panel.go_button.isEnabled() and "Outside the travel" in panel.limit_label.text()


def test_a_jog_step_past_the_end_of_the_travel_is_told(window, qtbot):
    t = window.devices.stage.travel
    window.devices.stage.move_to(t.x_max, 150_000)
    qtbot.waitUntil(lambda: window.stage.last_status is not None
                    and window.stage.last_status.x_um == pytest.approx(t.x_max), timeout=3000)
    window.stage_panel.jog_step(1, 0)
    assert "end of its X travel" in window.stage_panel.message.text()
    # where the operator sees it in the default window, under the readout (not below the fold)
    msg = window.stage_panel.message
    assert not msg.visibleRegion().isEmpty(), "the refusal is inside the visible part of the dock"
    window.stage_panel.jog_step(-1, 0)                 # back in is fine
    qtbot.waitUntil(lambda: table_xy(window)[0] < t.x_max - 1 and idle(window), timeout=3000)


def test_a_jog_step_longer_than_what_is_left_of_the_travel_says_it_stops_at_the_end(window, qtbot):
    t = window.devices.stage.travel
    window.devices.stage.move_to(t.x_min + 2_000, 150_000)
    qtbot.waitUntil(lambda: window.stage.last_status is not None
                    and window.stage.last_status.x_um == pytest.approx(t.x_min + 2_000), timeout=3000)
    panel = window.stage_panel
    panel.set_step_um(5_000)
    panel.jog_step(-1, 0)
    assert f"The step stops at the end of the travel (X {t.x_min / 1000:.3f} mm)" in panel.message.text()
    qtbot.waitUntil(lambda: idle(window) and table_xy(window)[0] == pytest.approx(t.x_min, abs=1), timeout=5000)


def test_a_controller_that_goes_away_is_told_once_when_it_goes(window, qtbot):
    board = board_for(window.devices.station)
    board.faults.disconnect_after_s = 0.05
    x0, y0 = table_xy(window)
    window.stage.controller.move_to(x0 + 20_000, y0)
    qtbot.waitUntil(lambda: "went away" in window.log.toPlainText(), timeout=5000)
    qtbot.wait(500)                  # the move's own failure, had it been told too
    log = window.log.toPlainText()
    assert log.count("went away") == 1 and "Hardware settings…, then OK, connects it again" in log
    # a command asked of the controller once it is seen gone is told (the press did nothing)
    window.stage.controller.move_to(x0, y0)
    qtbot.waitUntil(lambda: window.log.toPlainText().count("went away") == 2, timeout=5000)
    assert "returned no data" not in log and "multiple access" not in log
    assert "Not connected" in window.stage_panel.state_label.text()
