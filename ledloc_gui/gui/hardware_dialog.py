"""Hardware settings: which camera and stage plugins, the serial port, the simulated station."""

from __future__ import annotations

from contextlib import contextmanager

from PySide6 import QtCore, QtGui, QtWidgets

from ..core.settings import Settings, format_options, parse_options
from ..hardware import registry
from ..hardware.sim.presets import PRESETS

BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 250000)


def serial_ports() -> list[str]:
    """Serial devices the system lists, plus the simulated GRBL controller."""
    try:
        from serial.tools import list_ports

        ports = [p.device for p in list_ports.comports()]
    except Exception:  # listing ports must never stop the dialog from opening
        ports = []
    return ports + ["simgrbl://"]


@contextmanager
def _busy_cursor():
    QtWidgets.QApplication.setOverrideCursor(QtGui.QCursor(QtCore.Qt.CursorShape.WaitCursor))
    try:
        yield
    finally:
        QtWidgets.QApplication.restoreOverrideCursor()


class HardwareDialog(QtWidgets.QDialog):
    def __init__(self, settings: Settings, parent: QtWidgets.QWidget | None = None, in_use: dict | None = None,
                 opener=None):
        """in_use: the hardware running now (as MainWindow.hardware_in_use gives it): shown, and
        OK without a change keeps it (changed stays False); default: the settings' choice.
        opener(chosen) -> None, or what went wrong: OK on a change opens the devices chosen
        through it, and the dialog stays open on the error of a device that fails (the settings
        and the station as they were), so the choice can be corrected."""
        super().__init__(parent)
        self.setWindowTitle("Hardware settings")
        self.settings = settings
        self.in_use = in_use
        self.opener = opener
        self.changed = False
        hw = dict(settings.data["hardware"], **(in_use or {}))
        for kind in hw.get("fell_back", ()):          # shown as asked for: OK tries it again
            hw[kind] = settings.data["hardware"][kind]
            hw[kind + "_options"] = settings.data["hardware"][kind + "_options"]
        form = QtWidgets.QFormLayout(self)

        self.camera_combo = QtWidgets.QComboBox()
        self.camera_combo.addItems(list(registry.discover("camera")))
        self.camera_combo.setCurrentText(hw["camera"])
        self.camera_options = QtWidgets.QLineEdit(format_options(hw["camera_options"]))
        self.camera_options.setPlaceholderText("e.g. index=0, width=1280")
        form.addRow("Camera", self.camera_combo)
        form.addRow("Camera options", self.camera_options)

        self.stage_combo = QtWidgets.QComboBox()
        self.stage_combo.addItems(list(registry.discover("stage")))
        self.stage_combo.setCurrentText(hw["stage"])
        self.port_combo = QtWidgets.QComboBox()
        self.port_combo.setEditable(True)
        self.port_combo.addItems(serial_ports())
        self.port_combo.setCurrentText(str(hw["stage_options"].get("port", "")))
        self.baud_combo = QtWidgets.QComboBox()
        self.baud_combo.addItems([str(b) for b in BAUDS])
        self.baud_combo.setCurrentText(str(hw["stage_options"].get("baud", 115200)))
        form.addRow("Stage", self.stage_combo)
        form.addRow("Serial port", self.port_combo)
        form.addRow("Baud", self.baud_combo)

        self.preset_combo = QtWidgets.QComboBox()
        for name, cfg in PRESETS.items():
            self.preset_combo.addItem(f"{name} — {cfg.description}", name)
        self.preset_combo.setCurrentIndex(max(0, self.preset_combo.findData(hw["preset"])))
        self.seed_spin = QtWidgets.QSpinBox()
        self.seed_spin.setRange(0, 2 ** 31 - 1)
        self.seed_spin.setValue(int(hw["seed"]))
        form.addRow("Simulated station", self.preset_combo)
        form.addRow("Seed", self.seed_spin)

        self.error_label = QtWidgets.QLabel("")
        self.error_label.setStyleSheet("color: #c62828;")
        self.error_label.setWordWrap(True)
        form.addRow(self.error_label)
        buttons = QtWidgets.QDialogButtonBox(QtWidgets.QDialogButtonBox.StandardButton.Ok
                                             | QtWidgets.QDialogButtonBox.StandardButton.Cancel)
        self.sim_button = buttons.addButton("Use the simulated station", QtWidgets.QDialogButtonBox.ButtonRole.ActionRole)
        self.sim_button.clicked.connect(self.choose_simulator)
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        form.addRow(buttons)
        self.stage_combo.currentTextChanged.connect(self._serial_enabled)
        self._serial_enabled(self.stage_combo.currentText())

    def _serial_enabled(self, stage: str) -> None:
        for w in (self.port_combo, self.baud_combo):
            w.setEnabled(stage != "sim")

    def choose_simulator(self) -> None:
        self.camera_combo.setCurrentText("sim")
        self.stage_combo.setCurrentText("sim")

    def accept(self) -> None:
        try:
            cam_opts = parse_options(self.camera_options.text())
        except ValueError as exc:
            self._tell(f"Camera options: {exc}.")
            return
        stage = self.stage_combo.currentText()
        stage_opts = {}
        if stage != "sim":
            port = self.port_combo.currentText().strip()
            if not port:
                self._tell("Choose the serial port the motion controller is on.")
                return
            stage_opts = {"port": port, "baud": int(self.baud_combo.currentText())}
        camera = self.camera_combo.currentText()
        if camera == "sim":        # the simulated camera takes no options (as the simulated table)
            cam_opts = {}
        chosen = dict(camera=camera, camera_options=cam_opts, stage=stage,
                      stage_options=stage_opts, preset=self.preset_combo.currentData(), seed=self.seed_spin.value())
        self.changed = self.in_use is None or any(chosen[k] != self.in_use[k] for k in chosen)
        if self.changed and self.opener is not None:
            self.error_label.setStyleSheet("")
            self._tell(f"Opening {self._naming(chosen)} ...")
            self.error_label.repaint()              # shown while a port or a camera takes its time
            with _busy_cursor():
                problem = self.opener(chosen)
            self.error_label.setStyleSheet("color: #c62828;")
            if problem:
                self._tell(f"{problem} Correct the choice and press OK again, press Use the "
                                         "simulated station, or Cancel to keep the station as it is.")
                return
            self._tell("")
        if self.changed:       # OK to a look: the settings keep what they hold (a --sim run's hardware too)
            self.settings.data["hardware"].update(chosen)
        super().accept()

    def _tell(self, text: str) -> None:
        """A line under the form; the dialog grows to show all of it (a wrapped label does not
        make room by itself)."""
        self.error_label.setText(text)
        self.adjustSize()

    @staticmethod
    def _naming(chosen: dict) -> str:
        """The devices chosen in words: "camera opencv and stage grbl on /dev/ttyUSB0"."""
        stage = "the simulated table" if chosen["stage"] == "sim" else \
            f"the {chosen['stage']} stage on {chosen['stage_options']['port']}"
        camera = "the simulated camera" if chosen["camera"] == "sim" else f"the {chosen['camera']} camera"
        return f"{camera} and {stage}"
