"""Camera controls: exposure and gain where the camera has them (set off the GUI thread,
since an industrial camera may take a moment), and what the camera is."""

from __future__ import annotations

import threading

from PySide6 import QtCore, QtWidgets


class CameraPanel(QtWidgets.QWidget):
    failed = QtCore.Signal(str)

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        form = QtWidgets.QFormLayout(self)
        self.name_label = QtWidgets.QLabel("—")
        self.name_label.setWordWrap(True)
        self.exposure = QtWidgets.QDoubleSpinBox()
        self.exposure.setRange(0.01, 1000.0)
        self.exposure.setDecimals(2)
        self.exposure.setSuffix(" ms")
        self.exposure.setKeyboardTracking(False)
        self.gain = QtWidgets.QDoubleSpinBox()
        self.gain.setRange(0.1, 16.0)
        self.gain.setDecimals(2)
        self.gain.setSuffix(" ×")
        self.gain.setKeyboardTracking(False)
        self.note = QtWidgets.QLabel("")
        self.note.setWordWrap(True)
        self.note.setStyleSheet("color: #757575;")
        form.addRow("Camera", self.name_label)
        form.addRow("Exposure", self.exposure)
        form.addRow("Gain", self.gain)
        form.addRow(self.note)
        self.exposure.valueChanged.connect(lambda v: self._set("exposure_ms", v))
        self.gain.valueChanged.connect(lambda v: self._set("gain", v))
        self.camera = None
        self._loading = False

    def add_recording(self, action, label: QtWidgets.QLabel) -> None:
        """The Record toggle (the window's action, also in the File menu) and its status line."""
        button = QtWidgets.QToolButton()
        button.setDefaultAction(action)
        button.setToolButtonStyle(QtCore.Qt.ToolButtonStyle.ToolButtonTextOnly)
        self.layout().addRow("Recording", button)
        self.layout().addRow(label)
        self.record_button = button

    def set_camera(self, camera) -> None:
        self.camera = camera
        self.name_label.setText(getattr(camera, "name", "camera"))
        try:
            s = camera.settings()
        except Exception:
            s = {}
        self._loading = True
        try:
            for key, box in (("exposure_ms", self.exposure), ("gain", self.gain)):
                has = isinstance(s.get(key), (int, float))
                box.setEnabled(has)
                if has:
                    box.setValue(float(s[key]))
        finally:
            self._loading = False
        missing = [k for k, b in (("exposure", self.exposure), ("gain", self.gain)) if not b.isEnabled()]
        self.note.setText(f"This camera does not let ledloc set its {' or '.join(missing)}." if missing else "")

    def kept(self) -> dict:
        """What to keep for a restart: the values shown (a change may still be on its way to the
        camera), of the settings this camera has."""
        return {k: box.value() for k, box in (("exposure_ms", self.exposure), ("gain", self.gain)) if box.isEnabled()}

    def _set(self, key: str, value: float) -> None:
        if self._loading or self.camera is None:
            return
        cam = self.camera

        def work():
            try:
                cam.set(key, value)
            except Exception as exc:   # a refused setting is told, never raised into the GUI
                self.failed.emit(f"Camera: {key.replace('_ms', '')} could not be set to {value:g}: {exc}")

        threading.Thread(target=work, name=f"camera-set-{key}", daemon=True).start()


KEPT = ("exposure_ms", "gain")


def restore_settings(camera, saved: dict) -> list[str]:
    """Set the exposure and gain saved for this camera (as the operator left them); what the
    camera refuses is returned, in words, and skipped."""
    problems = []
    for key in KEPT:
        v = saved.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            try:
                camera.set(key, float(v))
            except Exception as exc:      # another camera, another range: its own value stays
                problems.append(f"The saved camera {key.replace('_ms', '')} {v:g} could not be set: {exc}")
    return problems
