"""Hardware settings: plugin switching, the visible fallback, bad options, settings kept."""

import pytest

from ledloc_gui.core.settings import Settings, parse_options
from ledloc_gui.gui.main_window import MainWindow
from ledloc_gui.hardware import registry
from ledloc_gui.hardware.devices import open_devices
from ledloc_gui.hardware.sim.camera import SimCamera


@pytest.fixture
def window(qtbot):
    win = MainWindow(open_devices(preset="ideal", seed=1), Settings.load())
    qtbot.addWidget(win)
    win.show()
    yield win
    win.shutdown()


@pytest.fixture
def broken_camera_plugin():
    registry.add_entry_point("camera", "acme-cam", "simhelpers:FailingCamera")
    yield "acme-cam"
    registry.remove_entry_point("camera", "acme-cam")


def test_switching_the_simulated_station_preset(window, qtbot):
    window.open_hardware_dialog()
    dlg = window.hardware_dialog
    dlg.preset_combo.setCurrentIndex(dlg.preset_combo.findData("paper"))
    dlg.seed_spin.setValue(5)
    dlg.accept()
    assert window.devices.station.preset_name == "paper" and window.devices.station.seed == 5
    assert "paper, seed 5" in window.connection_label.text()
    qtbot.waitUntil(lambda: window.frames_shown > 0, timeout=5000)
    assert Settings.load().get("hardware", "preset") == "paper", "the choice survives a restart"


def test_a_camera_that_fails_to_open_keeps_the_dialog_open_and_the_station_as_it_was(window, qtbot,
                                                                                   broken_camera_plugin):
    """The operator who has just chosen a camera is told why it failed, in the dialog, and can
    correct the choice: the window goes on with the camera it had, and no setting changes."""
    stage = window.devices.stage
    window.open_hardware_dialog()
    dlg = window.hardware_dialog
    assert dlg.camera_combo.findText(broken_camera_plugin) >= 0, "the dialog lists every registered plugin"
    dlg.camera_combo.setCurrentText(broken_camera_plugin)
    dlg.camera_options.setText("index=3")
    dlg.accept()
    assert dlg.isVisible() and dlg.result() != dlg.DialogCode.Accepted
    assert "camera 3 is not connected" in dlg.error_label.text()
    assert "press OK again" in dlg.error_label.text() and "simulated camera instead" not in dlg.error_label.text()
    assert "camera 3 is not connected" in window.log.toPlainText()
    assert isinstance(window.devices.camera, SimCamera) and window.devices.fell_back == ()
    assert window.devices.stage is stage, "the stage was not opened again"
    assert window.settings.data["hardware"]["camera"] == "sim"
    assert Settings.load().get("hardware", "camera") == "sim"
    frames = window.frames_shown
    qtbot.waitUntil(lambda: window.frames_shown > frames, timeout=5000)    # the camera it had, live again
    dlg.choose_simulator()                                              # ... and the way out
    dlg.accept()
    assert not dlg.isVisible() and not dlg.changed, "the simulator is what runs: nothing to open"


def test_bad_options_are_explained_and_nothing_changes(window):
    before = window.devices
    window.open_hardware_dialog()
    dlg = window.hardware_dialog
    dlg.camera_options.setText("index 0")
    dlg.accept()
    assert dlg.isVisible() and "not of the form name=value" in dlg.error_label.text()
    assert window.devices is before
    dlg.reject()


def test_a_serial_stage_needs_a_port(window, qtbot):
    registry.add_entry_point("stage", "acme-xy", "simhelpers:FailingCamera")
    try:
        window.open_hardware_dialog()
        dlg = window.hardware_dialog
        dlg.stage_combo.setCurrentText("acme-xy")
        assert dlg.port_combo.isEnabled()
        dlg.port_combo.setCurrentText("")
        dlg.accept()
        assert "serial port" in dlg.error_label.text()
        dlg.reject()
    finally:
        registry.remove_entry_point("stage", "acme-xy")


def test_parse_options():
    assert parse_options("index=0, width=1280, path=/dev/video0, mono=yes, gain=1.5") == {
        "index": 0, "width": 1280, "path": "/dev/video0", "mono": True, "gain": 1.5}
    assert parse_options("  ") == {}
    with pytest.raises(ValueError, match="'=3'"):
        parse_options("=3")


def test_ok_in_hardware_settings_keeps_the_cameras_exposure_and_gain(window, qtbot):
    """The operator's exposure and gain stay through a device change (and so into the next
    start), not only through a clean close."""
    window.camera_panel.exposure.setValue(7.25)
    window.camera_panel.gain.setValue(2.5)
    qtbot.waitUntil(lambda: (window.devices.camera.settings()["exposure_ms"], window.devices.camera.settings()["gain"])
                    == (7.25, 2.5), timeout=3000)
    before = window.devices
    window.open_hardware_dialog()
    window.hardware_dialog.seed_spin.setValue(2)  # another station: the devices are opened again
    window.hardware_dialog.accept()
    assert window.devices is not before
    cam = window.devices.camera.settings()
    assert (cam["exposure_ms"], cam["gain"]) == (7.25, 2.5)
    assert window.settings.data["hardware"]["camera_settings"]["sim"] == {"exposure_ms": 7.25, "gain": 2.5}


class _HardwareCamera:
    """A hardware camera's stand-in (no SimCamera) that sees the table."""

    def __init__(self, cam):
        self.__dict__["_c"] = cam

    def __getattr__(self, k):
        return getattr(self._c, k)

    def __setattr__(self, k, v):
        setattr(self._c, k, v)


def test_a_device_change_files_the_old_cameras_settings_under_its_own_name(qtbot):
    from ledloc_gui.hardware.devices import Devices

    s = Settings.load()
    s.data["hardware"]["camera"] = "opencv"
    d = open_devices(preset="default", seed=5)
    win = MainWindow(Devices(_HardwareCamera(d.camera), d.stage, d.station, []), s)
    qtbot.addWidget(win)
    win.show()
    try:
        win.camera_panel.exposure.setValue(7.25)
        qtbot.waitUntil(lambda: win.devices.camera.settings()["exposure_ms"] == 7.25, timeout=3000)
        s.data["hardware"]["camera"] = "genicam"        # the dialog names the next camera first
        win.switch_devices(open_devices(preset="default", seed=5))
        cs = s.data["hardware"]["camera_settings"]
        assert "genicam" not in cs and cs["opencv"]["exposure_ms"] == 7.25
    finally:
        win.shutdown()


def test_the_dialog_shows_the_station_in_use_and_ok_unchanged_keeps_it(qtbot):
    # the command line chose another preset and seed than the settings hold (ledloc-gui --sim
    # --preset paper --seed 3): the dialog shows those, and OK without a change keeps the station
    win = MainWindow(open_devices(preset="paper", seed=3), Settings.load())
    qtbot.addWidget(win)
    try:
        assert Settings.load().get("hardware", "preset") == "default"
        before = win.devices
        win.open_hardware_dialog()
        dlg = win.hardware_dialog
        assert dlg.preset_combo.currentData() == "paper" and dlg.seed_spin.value() == 3
        assert dlg.camera_combo.currentText() == "sim" and dlg.stage_combo.currentText() == "sim"
        dlg.accept()
        assert win.devices is before and not dlg.changed, "nothing re-opened"
        assert "Hardware settings applied" not in win.log.toPlainText()
        assert Settings.load().get("hardware", "seed") == 0, "a look and OK change no settings"
        win.open_hardware_dialog()                    # a change is applied, and told
        dlg = win.hardware_dialog
        dlg.seed_spin.setValue(4)
        dlg.accept()
        assert win.devices is not before and win.devices.station.seed == 4
        assert "Hardware settings applied: Simulated station (paper, seed 4)." in win.log.toPlainText()
    finally:
        win.shutdown()


def _window_on(qtbot, camera):
    """A window started on settings that name this camera (as at a start: a camera that does
    not open gives way to the simulator)."""
    s = Settings.load()
    s.data["hardware"]["camera"] = camera
    win = MainWindow(open_devices(camera, preset="ideal", seed=1), s)
    qtbot.addWidget(win)
    win.show()
    return win


@pytest.fixture
def fallen_back(qtbot, broken_camera_plugin):
    """A window started on settings that name a camera that does not open (the simulator stands in)."""
    win = _window_on(qtbot, broken_camera_plugin)
    yield win
    win.shutdown()


def test_ok_tries_a_plugin_that_fell_back_again(fallen_back, broken_camera_plugin):
    window = fallen_back
    assert window.devices.fell_back == ("camera",)
    assert "camera 3 is not connected" in window.log.toPlainText(), "at the start: told, and simulated"
    window.open_hardware_dialog()
    dlg = window.hardware_dialog
    assert dlg.camera_combo.currentText() == broken_camera_plugin, "the plugin asked for, not 'sim'"
    failed = window.log.toPlainText().count("camera 3 is not connected")
    dlg.accept()
    assert dlg.changed and window.log.toPlainText().count("camera 3 is not connected") == failed + 1
    assert dlg.isVisible() and "camera 3 is not connected" in dlg.error_label.text()
    assert window.devices.fell_back == ("camera",), "the simulator still stands in, and is still said"
    dlg.reject()


def test_hardware_and_recordings_wait_for_a_running_job(window, qtbot, tmp_path):
    import cv2
    import numpy as np

    img = tmp_path / "still.png"
    cv2.imwrite(str(img), np.zeros((64, 64), np.uint8))
    assert window.actions_.s_order_run(3)
    try:
        assert not window.open_image(str(img))
        window.open_hardware_dialog()
        log = window.log.toPlainText()
        assert f"Finish or stop what is running before opening {img}" in log
        assert "before changing the hardware" in log
        assert window.actions_.busy, "the run goes on"
    finally:
        window.stop_all()
        qtbot.waitUntil(lambda: not window.actions_.busy, timeout=10000)


def test_a_real_controller_with_the_simulated_camera_is_named_and_its_limits_told(qtbot):
    """One device real, the other simulated: the status bar names the real one, and the window
    says the camera does not see the table that moves."""
    from ledloc_gui.hardware.sim import protocol_simgrbl
    from ledloc_gui.hardware.sim.clock import RealClock
    from ledloc_gui.hardware.sim.station import SimStation

    controller = SimStation("default", seed=9, clock=RealClock())      # stands in for the real one
    url = protocol_simgrbl.url_for(controller)
    win = MainWindow(open_devices("sim", "grbl", None, {"port": url}, preset="ideal", seed=1), Settings.load())
    qtbot.addWidget(win)
    try:
        text = win.connection_label.text()
        assert "Simulated station" not in text
        assert text.startswith("simulated camera (ideal, seed 1) · GRBL on simgrbl://")
        assert "Only the camera is simulated: the camera does not see the table that moves" in win.log.toPlainText()
        # and the jobs that would move the real table by a picture of the simulated one are refused
        assert not win.actions_.s_order_run(3) and not win.actions_.busy
        assert "S-order positioning (3 x 3 chips) is refused. Only the camera is simulated" in win.log.toPlainText()
    finally:
        win.shutdown()
        protocol_simgrbl.release(url)


def test_a_device_that_fell_back_is_said_in_the_status_bar(fallen_back):
    assert "the camera asked for did not open (see Messages)" in fallen_back.connection_label.text()


def test_a_stage_that_fails_to_open_keeps_the_dialog_open_and_the_table_as_it_was(window, tmp_path):
    before = window.devices
    window.open_hardware_dialog()
    dlg = window.hardware_dialog
    dlg.stage_combo.setCurrentText("grbl")
    dlg.port_combo.setCurrentText(str(tmp_path / "ttyACM7"))
    dlg.accept()
    assert dlg.isVisible() and "ttyACM7" in dlg.error_label.text()
    assert window.devices is before and window.devices.stage_plugin == "sim"
    assert Settings.load().get("hardware", "stage") == "sim"
    dlg.reject()


def test_another_camera_on_a_real_controller_keeps_the_controller_open(qtbot):
    """A camera change does not open the controller's port a second time (two readers, and a
    controller reset): the stage stays the same connection."""
    from ledloc_gui.hardware.sim import protocol_simgrbl
    from ledloc_gui.hardware.sim.clock import RealClock
    from ledloc_gui.hardware.sim.station import SimStation

    controller = SimStation("default", seed=9, clock=RealClock())
    url = protocol_simgrbl.url_for(controller)
    s = Settings.load()
    s.data["hardware"].update(stage="grbl", stage_options={"port": url, "baud": 115200})
    win = MainWindow(open_devices("sim", "grbl", None, {"port": url, "baud": 115200}, preset="ideal", seed=1), s)
    qtbot.addWidget(win)
    try:
        stage, camera = win.devices.stage, win.devices.camera
        win.open_hardware_dialog()
        dlg = win.hardware_dialog
        dlg.seed_spin.setValue(2)             # the simulated camera's own station: another seed
        dlg.accept()
        assert not dlg.isVisible() and dlg.changed
        assert win.devices.stage is stage and win.devices.camera is not camera
        assert win.devices.station.seed == 2 and win.devices.stage_plugin == "grbl"
        assert "Hardware settings applied" in win.log.toPlainText()
        assert Settings.load().get("hardware", "seed") == 2
    finally:
        win.shutdown()
        protocol_simgrbl.release(url)


def test_ok_unchanged_keeps_the_station_when_the_settings_hold_options_for_the_simulated_camera(qtbot):
    """An older version kept what was typed as options for the simulated camera; the dialog
    takes none for it, and OK without a change is still no change."""
    s = Settings.load()
    s.data["hardware"]["camera_options"] = {"index": 3}
    win = MainWindow(open_devices(preset="ideal", seed=1), s)
    qtbot.addWidget(win)
    try:
        before = win.devices
        win.open_hardware_dialog()
        dlg = win.hardware_dialog
        dlg.accept()
        assert not dlg.changed and win.devices is before
    finally:
        win.shutdown()


@pytest.fixture
def one_holder_camera():
    from simhelpers import OneHolderCamera

    registry.add_entry_point("camera", "usb-cam", "simhelpers:OneHolderCamera")
    OneHolderCamera.holders = 0
    yield "usb-cam"
    registry.remove_entry_point("camera", "usb-cam")


def test_a_camera_open_to_one_holder_is_closed_before_the_devices_are_opened_again(qtbot, one_holder_camera,
                                                                                  broken_camera_plugin):
    """Another simulated station beside a real camera: the camera is closed, then opened again
    (opened twice it refused, and the change with it); a new camera that fails brings the old one back."""
    win = _window_on(qtbot, one_holder_camera)
    try:
        assert win.devices.camera_plugin == one_holder_camera and win.devices.fell_back == ()
        win.open_hardware_dialog()
        dlg = win.hardware_dialog
        dlg.preset_combo.setCurrentIndex(dlg.preset_combo.findData("default"))
        dlg.accept()
        assert not dlg.isVisible(), dlg.error_label.text()
        assert win.devices.station.preset_name == "default" and win.devices.camera_plugin == one_holder_camera
        win.open_hardware_dialog()
        dlg = win.hardware_dialog
        dlg.camera_combo.setCurrentText(broken_camera_plugin)
        dlg.accept()
        assert dlg.isVisible() and "camera 3 is not connected" in dlg.error_label.text()
        assert win.devices.camera_plugin == one_holder_camera, "the camera it had, open again"
        dlg.reject()
    finally:
        win.shutdown()


def test_a_camera_that_fails_while_a_recorded_image_is_shown_leaves_the_image(window, qtbot, tmp_path,
                                                                             broken_camera_plugin):
    import cv2
    import numpy as np

    img = tmp_path / "frame.png"
    cv2.imwrite(str(img), (np.random.default_rng(0).random((480, 640)) * 255).astype(np.uint8))
    assert window.open_image(str(img))
    window.open_hardware_dialog()
    dlg = window.hardware_dialog
    dlg.camera_combo.setCurrentText(broken_camera_plugin)
    dlg.accept()
    assert dlg.isVisible() and "camera 3 is not connected" in dlg.error_label.text()
    assert window.devices.camera_plugin == "image" and window.back_action.isEnabled()
    dlg.reject()
