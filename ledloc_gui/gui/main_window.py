"""The operator's main window: live view in the centre, docks around it, STOP always in reach."""

from __future__ import annotations

import sys

from PySide6 import QtCore, QtGui, QtWidgets

from .. import __version__
from ..core.settings import Settings
from ..core.words import listing, sentence
from ..hardware.acquisition import FrameGrabber
from ..core.station.calibration_flow import verified_text
from ..core.station.drift import where_to_recalibrate
from ..core.station.live import LiveDetector, OverlayPlacement
from ..hardware.devices import Devices
from ..hardware.sim.camera import SimCamera
from ..hardware.stage import StageState
from ..station_setup import build_station
from .keyjog import KeyJogFilter
from .calibration_menu import CalibrationActions
from .camera_panel import CameraPanel, restore_settings
from .chip_view import ChipViewMixin
from .window_devices import DevicesMixin
from .elided_label import ElidedLabel
from .error_plots import ErrorComparison
from .live_view import LiveView
from .menus import build_menus
from .inspection import InspectionPanel
from .overlay import ChipOverlay
from .recording_ui import RecordingControl
from .screen import fit_to_screen
from .station_actions import StationActions
from .stage_adapter import StageAdapter
from .stage_panel import StagePanel

VIEW_INTERVAL_MS = 15   # poll twice per frame of a 30-60 fps camera; stale frames are skipped
STATION_STATUS_EVERY_S = 30   # the calibration label (its age, the drift) brought up to date this often


class MainWindow(ChipViewMixin, DevicesMixin, QtWidgets.QMainWindow):
    def __init__(self, devices: Devices, settings: Settings | None = None, title_extra: str = ""):
        super().__init__()
        self.devices = devices
        self.settings = settings or Settings.load()
        self.setWindowTitle(f"ledloc {__version__}" + (f" — {title_extra}" if title_extra else ""))
        self.resize(*self.default_size())

        self.live = LiveView(self)
        self.setCentralWidget(self.live)
        self.overlay = ChipOverlay(self.live.view)
        self.actions_ = StationActions(self)
        self.live.chipClicked.connect(self._chip_clicked)
        self.station = None
        self.live_detector: LiveDetector | None = None
        self.stage_dock = self._dock("Stage", "stageDock", QtWidgets.QWidget(),
                                     QtCore.Qt.DockWidgetArea.RightDockWidgetArea)
        self.camera_panel = CameraPanel()
        self.camera_dock = self._dock("Camera", "cameraDock", self.scrolled(self.camera_panel),
                                      QtCore.Qt.DockWidgetArea.RightDockWidgetArea)
        self.camera_panel.failed.connect(self.report)
        self.recording = RecordingControl(self)
        self._live_camera = devices.camera_plugin     # the camera a recorded image stands in for
        self._drift_told: tuple | None = None         # the drift last told: (recipe, profile, step, error)
        self.camera_panel.add_recording(self.recording.action, self.recording.label)
        self.log = QtWidgets.QPlainTextEdit()
        self.log.setReadOnly(True)
        self.log.setMaximumBlockCount(2000)
        self.log_dock = self._dock("Messages", "messagesDock", self.log, QtCore.Qt.DockWidgetArea.BottomDockWidgetArea)
        self.errors = ErrorComparison()
        self.errors.summary.setText("No positioning run yet: Stage → S-order positioning run (Ctrl+R) makes one "
                                    "and shows its errors here, beside the run before it.")
        self.errors.title_runs(None)
        self.errors_dock = self._dock("Error plots", "errorPlotsDock", self.scrolled(self.errors),
                                      QtCore.Qt.DockWidgetArea.BottomDockWidgetArea)
        self.inspection = InspectionPanel()
        self.inspection_dock = self._dock("Inspection", "inspectionDock", self.inspection,
                                          QtCore.Qt.DockWidgetArea.BottomDockWidgetArea)
        self.inspection.chipSelected.connect(self._chip_chosen_in_table)
        self.inspection.table.doubleClicked.connect(lambda _index: self.centre_selected())
        self.inspection.exported.connect(self.report)
        self.tabifyDockWidget(self.log_dock, self.errors_dock)
        self.tabifyDockWidget(self.log_dock, self.inspection_dock)
        self.log_dock.raise_()
        self.resizeDocks([self.log_dock], [200], QtCore.Qt.Orientation.Vertical)
        self.resizeDocks([self.stage_dock], [300], QtCore.Qt.Orientation.Horizontal)
        build_menus(self)
        self._build_status_bar()
        self.calibration = CalibrationActions(self)

        self.key_jog = KeyJogFilter(None, self)
        QtWidgets.QApplication.instance().installEventFilter(self.key_jog)
        self._timer = QtCore.QTimer(self)
        self._timer.timeout.connect(self._pull_frame)
        self._status_timer = QtCore.QTimer(self)
        self._status_timer.timeout.connect(self._update_status)
        self.frames_shown = 0
        self._det_warning = ""                  # what the live detector last said was wrong (told once)
        self._shut = False
        self._closing = False
        self._station_status_at = 0
        self._attach(devices)
        # the stage panel whole, the camera's below it (a saved layout replaces this)
        self.resizeDocks([self.stage_dock, self.camera_dock], [self.stage_panel.sizeHint().height(),
                                                          self.camera_panel.sizeHint().height()],
                         QtCore.Qt.Orientation.Vertical)
        self._restore_ui()
        for msg in self.settings.messages:
            self.report(msg)
        why = self.settings.cannot_save()
        if why:
            self.report(f"The settings cannot be saved in {self.settings.path.parent} ({why}): what is changed "
                        "now (jog step, recipe, camera settings…) will not be there after a restart. Make the "
                        "folder writable, or set LEDLOC_CONFIG_DIR to one that is.")

    # ---- devices ------------------------------------------------------------------------------
    def _attach(self, devices: Devices, reuse_stage: bool = False) -> None:
        """Wire a set of devices into the window: stage worker and panel, frame grabber, view."""
        self.devices = devices
        if devices.station is not None and not reuse_stage:
            self._resume_swaps(devices.station)
        w, h = devices.camera.sensor_size
        self.live.set_localization_point((w - 1) / 2, (h - 1) / 2)
        self.overlay.set_image_size(w, h)
        self.errors.set_field((w, h))      # laid out now, not in the middle of the first run's results
        if not reuse_stage:
            self.stage = StageAdapter(devices.stage, self)
            # both STOPs the same: the table halted and the running job cancelled (a job left
            # running would send its next move after the halt)
            self.stage_panel = StagePanel(self.stage, stop=self.stop_all)
            self.stage_dock.setWidget(self.scrolled(self.stage_panel))
            self.key_jog.panel = self.stage_panel
            self.stage.error.connect(self.report)
            self._stage_gone = False
            self.stage.status.connect(self._show_stage_status)
        key = self._cam_key = self._camera_key(devices)    # whose settings these are, kept
        if key is not None:
            for m in restore_settings(devices.camera, self.settings.data["hardware"]["camera_settings"].get(key, {})):
                self.report(m)
        self.camera_panel.set_camera(devices.camera)
        self.grabber = FrameGrabber(devices.camera, paced=isinstance(devices.camera, SimCamera))
        self.grabber.start()
        try:
            self.station = self._build_station(devices)
            for m in self.station.messages:
                self.report(m)
        except Exception as exc:   # the live view still works without a station
            self.station = None
            self.report(f"The station could not be set up: {exc}")
        self.live_detector = LiveDetector(self.grabber.latest, self.station.ctx.chip_size_px if self.station else None)
        self.live_detector.set_enabled(self.overlay_action.isChecked())
        self.live_detector.start()
        self._last_det = -1
        self.overlay.clear()
        self.inspection.clear()
        self._det_at = self._shown_at = None    # host times of the overlay's frame and the one shown
        self._placement: OverlayPlacement | None = None
        self.update_station_status()
        self._last_index = -1
        self._shown_frame = None
        self._timer.start(VIEW_INTERVAL_MS)
        self._status_timer.start(250)
        self.connection_label.setText(self._connection_text())
        for msg in devices.messages:
            self.report(msg)
        mixed = self.half_simulated()
        if mixed:
            self.report(mixed)

    def _build_station(self, devices):
        hw = self.settings.data["hardware"]
        try:
            return build_station(devices, hw.get("recipe") or None)
        except ValueError as exc:
            if not hw.get("recipe"):
                raise
            # the recipe chosen last is gone (deleted, or its file damaged): the wafer's own
            # recipe keeps the station usable, and the wizard is where another is chosen
            self.report(f"The recipe {hw['recipe']!r} chosen last cannot be used ({exc}); using the wafer's "
                        f"recipe instead. Choose another in Calibration → Recipe.")
            hw["recipe"] = ""
            return build_station(devices, None)

    def _detach(self, close_stage: bool = True) -> None:
        """Stop the table, join the device threads, close the devices (or only the camera's side)."""
        self._timer.stop()
        self._status_timer.stop()
        self._close_wizard()
        self.actions_.shutdown(1.0)
        self.recording.shutdown()            # every frame written gets its row, from this camera
        if close_stage:
            self.stage.shutdown(0.5)
        if self.live_detector is not None:
            self.live_detector.stop(0.5)
        self.grabber.stop(0.5)
        if self.station is not None and self.station.results is not None:
            self.station.results.close()
        if close_stage:
            self.devices.close()

    def save_settings(self) -> None:
        """The settings to their file; a failure is told (the window goes on with them)."""
        try:
            self.settings.save()
        except OSError as exc:
            msg = f"The settings could not be saved to {self.settings.path}: {exc}"
            self.report(msg)
            if self._closing:              # its messages go with the window: the terminal is told
                print(f"ledloc-gui: {msg}", file=sys.stderr)

    # ---- construction -------------------------------------------------------------------------
    @staticmethod
    def default_size() -> tuple[int, int]:
        """1400 x 1040 px, what every panel needs to show whole, or the screen's room if less
        (the panels scroll then)."""
        return fit_to_screen(1400, 1040)

    @staticmethod
    def scrolled(widget: QtWidgets.QWidget) -> QtWidgets.QScrollArea:
        """A panel that scrolls rather than holding the window taller than a screen (the panels
        side by side needed 1074 px; a laptop has 768)."""
        area = QtWidgets.QScrollArea()
        area.setWidgetResizable(True)
        area.setFrameShape(QtWidgets.QFrame.Shape.NoFrame)
        area.setWidget(widget)
        # it scrolls up and down only: as narrow as the panel can be, never narrower
        area.setHorizontalScrollBarPolicy(QtCore.Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        area.setMinimumWidth(widget.minimumSizeHint().width() + area.verticalScrollBar().sizeHint().width())
        return area

    def _dock(self, title: str, name: str, widget: QtWidgets.QWidget, area) -> QtWidgets.QDockWidget:
        d = QtWidgets.QDockWidget(title, self)
        d.setObjectName(name)      # saveState needs stable names
        d.setWidget(widget)
        self.addDockWidget(area, d)
        return d

    def _build_status_bar(self) -> None:
        sb = self.statusBar()
        # the two long ones shorten first on a narrow screen, whole in their tooltips
        self.connection_label = ElidedLabel("")
        self.position_label = QtWidgets.QLabel("X — mm  Y — mm")
        self.fps_label = QtWidgets.QLabel("camera — fps")
        self.detect_label = QtWidgets.QLabel("detection —")
        self.calibration_label = ElidedLabel("")
        self.drift_label = QtWidgets.QLabel("")
        for lab in (self.connection_label, self.position_label, self.fps_label, self.detect_label,
                    self.calibration_label, self.drift_label, self.recording.status_label):
            lab.setContentsMargins(6, 0, 6, 0)
            sb.addPermanentWidget(lab)

    ERROR_PLOTS_MIN_HEIGHT = 330      # px the dock needs to show its maps whole (it shares its row)

    def show_error_plots(self) -> None:
        """The error plots in front, tall enough to read: under the live view they share a low
        row with the messages, where only a strip of each map showed."""
        d = self.errors_dock
        d.raise_()
        if not d.isFloating() and d.height() < self.ERROR_PLOTS_MIN_HEIGHT:
            self.resizeDocks([d], [self.ERROR_PLOTS_MIN_HEIGHT], QtCore.Qt.Orientation.Vertical)

    def _describe_devices(self) -> str:
        d = self.devices
        if d.camera_plugin == "image":         # the image is named beside this already
            return d.stage.name
        if d.station is None:
            return f"{d.camera.name} · {d.stage.name}"
        sim = f"{d.station.preset_name}, seed {d.station.seed}"
        if d.camera_plugin == "sim" and d.stage_plugin == "sim":
            return f"Simulated station ({sim})"
        # one device real, the other simulated: name the real one, and which is the simulator
        cam = f"simulated camera ({sim})" if d.camera_plugin == "sim" else d.camera.name
        stage = f"simulated table ({sim})" if d.stage_plugin == "sim" else d.stage.name
        return f"{cam} · {stage}"

    def _connection_text(self) -> str:
        """The status bar's devices, and a device asked for that fell back to the simulator."""
        d = self.devices
        kinds = [{"stage": "table controller"}.get(k, k) for k in d.fell_back]
        failed = f" · the {listing(kinds)} asked for did not open (see Messages)" if kinds else ""
        return self._describe_devices() + failed

    def half_simulated(self) -> str:
        """What an operator must know when one device is real and the other simulated (the
        camera does not see the table that moves), or "" when both are real or both simulated.
        The station's jobs are refused then (station_actions)."""
        d = self.devices
        if d.station is None or (d.camera_plugin == "sim") == (d.stage_plugin == "sim") \
                or not getattr(d.camera, "sees_table", True):
            return ""
        sim, real = ("camera", "table") if d.camera_plugin == "sim" else ("table", "camera")
        return (f"Only the {sim} is simulated: the camera does not see the table that moves, so centring, "
                f"S-order runs and the calibration wizard cannot run here. Choose a real {sim} (or the "
                f"simulated {real} too) in Stage → Hardware settings… to run them; jogging works.")

    # ---- settings -----------------------------------------------------------------------------
    def _restore_ui(self) -> None:
        ui = self.settings.data["ui"]
        for key, fn in (("geometry", self.restoreGeometry), ("window_state", self.restoreState)):
            # the offscreen platform's 800 x 600 "screen" would squeeze a saved window onto it
            if ui.get(key) and not (key == "geometry" and QtGui.QGuiApplication.platformName() == "offscreen"):
                fn(QtCore.QByteArray.fromBase64(ui[key].encode("ascii")))
        self.stage_panel.set_step_um(ui["jog_step_um"])
        self.stage_panel.speed_spin.setValue(ui["jog_speed_um_s"] / 1000.0)
        self.overlay_action.setChecked(bool(ui.get("overlay", True)))

    def _camera_key(self, devices) -> str | None:
        """Which camera the saved exposure and gain belong to: the plugin (the simulator when it
        stands in for one that failed); none for a recorded image."""
        if not devices.camera.sees_table:
            return None
        return "sim" if isinstance(devices.camera, SimCamera) else self.settings.data["hardware"]["camera"]

    def _keep_camera_settings(self) -> None:
        """The camera's exposure and gain into the settings: what the next attach (a device
        change, or the next start) restores."""
        # the key of the camera attached (the settings may already name the next one)
        key = getattr(self, "_cam_key", None)
        if key is not None:
            self.settings.data["hardware"]["camera_settings"][key] = self.camera_panel.kept()

    def save_ui(self) -> None:
        self._keep_camera_settings()
        ui = self.settings.data["ui"]
        if QtGui.QGuiApplication.platformName() != "offscreen":    # its screen is no real one
            ui["geometry"] = bytes(self.saveGeometry().toBase64()).decode("ascii")
        ui["window_state"] = bytes(self.saveState().toBase64()).decode("ascii")
        ui["jog_step_um"] = self.stage_panel.step_um
        ui["jog_speed_um_s"] = self.stage_panel.jog_speed_um_s
        ui["overlay"] = self.overlay_action.isChecked()
        self.save_settings()

    def stop_all(self) -> None:
        """STOP: halt the table at once and cancel whatever job is running."""
        busy = self.actions_.busy
        self.actions_.cancel()
        self.stage.controller.stop_now()
        if not busy:    # on record (a job's cancel tells itself): otherwise seen only as the state turning Idle
            self.report("STOP: the table was halted.")

    def show_progress(self, step: str, fraction: float) -> None:
        running = bool(step) and fraction < 1.0
        self.progress_bar.setEnabled(running)
        lab = self.progress_label
        lab.setText(lab.fontMetrics().elidedText(step, QtCore.Qt.TextElideMode.ElideRight, lab.width())
                    if running else "")
        if running:
            self.progress_bar.setValue(int(100 * fraction))
        else:
            self.progress_bar.reset()          # empty, as before the first job (not a "0%")

    def update_station_status(self) -> None:
        self._station_status_at = QtCore.QDateTime.currentSecsSinceEpoch()
        st = self.station
        # the scale bar: the scale positioning uses (the calibration's, or the recipe's nominal
        # one), on the live camera; a recorded image may come from another lens
        self.live.set_scale(st.scale_um_per_px if st is not None and self.camera_sees_table else None)
        nominal = st is not None and not st.calibrated
        self.overlay.nominal = nominal
        self.inspection.model.set_nominal(nominal)
        if st is None:
            self.calibration_label.setText("no station")
            self.calibration.show_drift(False)        # nothing to calibrate, nor to drift
            return
        if st.calibrated:
            f = st.profiles.active_file()
            age = ""
            if f is not None:
                mins = (QtCore.QDateTime.currentSecsSinceEpoch() - int(f.stat().st_mtime)) / 60
                age = f", {mins:.0f} min old" if mins < 120 else f", {mins / 60:.1f} h old"
            fit = {}
            try:
                import json as _json

                fit = _json.loads(f.read_text()).get("verification", {}) if f is not None else {}
            except (OSError, ValueError):
                pass
            resid = verified_text(fit)
            resid = f", {resid}" if resid else ""
            self.calibration_label.setText(f"calibrated: {st.profile.name}{age}{resid}")
            self.calibration_label.setStyleSheet("")
        else:
            self.calibration_label.setText("NOT calibrated (nominal scale)")
            self.calibration_label.setStyleSheet("color: #ef6c00; font-weight: bold;")
        d = st.drift_status()
        drifted = d.recalibrate and st.calibrated          # uncalibrated: the label above says it
        self.drift_label.setText("calibration drifted" if drifted else "")
        self.drift_label.setStyleSheet("color: #c62828; font-weight: bold;" if drifted else "")
        self.calibration.show_drift(d.recalibrate, st.calibrated)
        # told once for the profile in use, not again after every run (the button stays in sight),
        # unless it has come to call for another wizard step or grown by half
        if d.recalibrate:
            key = (st.recipe.name, st.profile.name if st.calibrated else None,
                   where_to_recalibrate(d, st.systematic_error_um)[0])
            last = self._drift_told
            if last is None or last[:3] != key or (d.edge_error_um or 0.0) > 1.5 * last[3]:
                press = "RECALIBRATE…" if st.calibrated else "CALIBRATE…"
                self.report(d.message + f" Press {press} in the status bar to open the wizard.")
                self._drift_told = (*key, d.edge_error_um or 0.0)
        else:
            self._drift_told = None

    def _update_status(self) -> None:
        text = f"camera {self.grabber.fps():.0f} fps"
        f = self._shown_frame
        if f is not None and not self.camera_sees_table:
            # a replay: its frame's own time and table position, not the live table's
            text += f" · frame at {f.timestamp:.2f} s"
            if "table_um" in f.meta:
                x, y = f.meta["table_um"]
                text += f", recorded at X {x / 1000:.3f} mm Y {y / 1000:.3f} mm"
        self.fps_label.setText(text)
        if self.grabber.error:
            self.statusBar().showMessage(f"Camera: {self.grabber.error}", 2000)
        # the calibration's age goes on counting (an engineer judges its freshness by it)
        now = QtCore.QDateTime.currentSecsSinceEpoch()
        if now - self._station_status_at >= STATION_STATUS_EVERY_S:
            self.update_station_status()

    def _show_stage_status(self, st) -> None:
        self.position_label.setText(f"X {st.x_um / 1000:.3f} mm  Y {st.y_um / 1000:.3f} mm  · {st.state.value}")
        gone = st.state is StageState.DISCONNECTED
        if gone and not self._stage_gone:
            # told once, when it happens: not at the next command the operator tries
            self.report(f"{sentence(st.message or 'the table controller is no longer connected')} "
                        "(Stage → Hardware settings…, then OK, connects it again.)")
        self._stage_gone = gone

    def report(self, msg: str) -> None:
        """A message for the operator: the status bar now, the Messages dock for later."""
        sb = self.statusBar()
        # beside the permanent labels the room is short: cut with an ellipsis, whole in the tooltip
        room = sb.width() - sum(w.width() for w in sb.findChildren(
            QtWidgets.QWidget, options=QtCore.Qt.FindChildOption.FindDirectChildrenOnly) if w.isVisible()) - 40
        sb.showMessage(sb.fontMetrics().elidedText(msg, QtCore.Qt.TextElideMode.ElideRight, max(room, 120)), 10000)
        sb.setToolTip(msg)
        stamp = QtCore.QTime.currentTime().toString("HH:mm:ss")
        self.log.appendPlainText(f"{stamp}  {msg}")

    def show_about(self) -> None:
        QtWidgets.QMessageBox.about(
            self, "About ledloc",
            f"<b>ledloc {__version__}</b><p>Station software for LED-chip visual localization: "
            "sub-pixel chip detection, camera-to-table calibration and visual-feedback positioning.</p>")

    # ---- shutdown -------------------------------------------------------------------------------
    def shutdown(self) -> None:
        """Stop the table and join every thread (within 2 s); safe to call twice."""
        if self._shut:
            return
        self._shut = True
        app = QtWidgets.QApplication.instance()
        if app is not None:
            app.removeEventFilter(self.key_jog)
        self._detach()

    def _close_wizard(self) -> None:
        """The wizard works on the devices about to close: it closes first, asking nothing."""
        wiz = getattr(getattr(self, "calibration", None), "wizard", None)
        if wiz is not None and wiz.isVisible():
            wiz.reject(ask=False)

    def closeEvent(self, event) -> None:
        if not self._shut:
            self._closing = True
            self._close_wizard()         # before the settings are saved: it may put the recipe back
            self.save_ui()
        self.shutdown()
        super().closeEvent(event)
