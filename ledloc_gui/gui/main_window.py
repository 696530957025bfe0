"""The operator's main window (first version: the live camera view and the status bar)."""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

from .. import __version__
from ..hardware.acquisition import FrameGrabber
from ..hardware.devices import Devices
from .live_view import LiveView

VIEW_INTERVAL_MS = 30


class MainWindow(QtWidgets.QMainWindow):
    def __init__(self, devices: Devices, title_extra: str = ""):
        super().__init__()
        self.devices = devices
        self.setWindowTitle(f"ledloc {__version__}" + (f" — {title_extra}" if title_extra else ""))
        self.resize(1280, 900)
        self.live = LiveView(self)
        self.setCentralWidget(self.live)
        w, h = devices.camera.sensor_size
        self.live.set_localization_point((w - 1) / 2, (h - 1) / 2)
        if devices.station is not None:
            self.live.set_scale(devices.station.camera.scale_um_per_px)

        sb = self.statusBar()
        self.connection_label = QtWidgets.QLabel()
        self.fps_label = QtWidgets.QLabel("camera — fps")
        self.position_label = QtWidgets.QLabel("X — mm  Y — mm")
        for lab in (self.connection_label, self.position_label, self.fps_label):
            lab.setContentsMargins(6, 0, 6, 0)
            sb.addPermanentWidget(lab)
        self.connection_label.setText(self._describe_devices())
        for msg in devices.messages:
            sb.showMessage(msg, 15000)

        self.grabber = FrameGrabber(devices.camera)
        self.grabber.start()
        self._last_index = -1
        self.frames_shown = 0
        self._timer = QtCore.QTimer(self)
        self._timer.timeout.connect(self._pull_frame)
        self._timer.start(VIEW_INTERVAL_MS)
        self._status_timer = QtCore.QTimer(self)
        self._status_timer.timeout.connect(self._update_status)
        self._status_timer.start(200)

    def _describe_devices(self) -> str:
        d = self.devices
        if d.station is not None:
            return f"Simulated station ({d.station.preset_name}, seed {d.station.seed})"
        return f"{d.camera.name} · {d.stage.name}"

    def _pull_frame(self) -> None:
        f = self.grabber.latest()
        if f is None or f.index == self._last_index:
            return
        self._last_index = f.index
        self.live.show_frame(f.image)
        self.frames_shown += 1

    def _update_status(self) -> None:
        self.fps_label.setText(f"camera {self.grabber.fps():.0f} fps")
        if self.grabber.error:
            self.statusBar().showMessage(f"Camera: {self.grabber.error}", 2000)
        try:
            st = self.devices.stage.status()
            self.position_label.setText(f"X {st.x_um / 1000:.3f} mm  Y {st.y_um / 1000:.3f} mm  · {st.state.value}")
        except Exception as exc:  # a stage fault is shown, never raised into the event loop
            self.position_label.setText(f"stage: {exc}")

    def shutdown(self) -> None:
        """Stop the table and every thread; safe to call twice."""
        self._timer.stop()
        self._status_timer.stop()
        try:
            self.devices.stage.stop()
        except Exception:
            pass
        self.grabber.stop(2.0)
        self.devices.close()

    def closeEvent(self, event) -> None:
        self.shutdown()
        super().closeEvent(event)
