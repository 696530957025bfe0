"""The stage panel: position readout, jog buttons and steps, go-to, homing, hold, STOP."""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

from ..core.settings import JOG_STEPS_UM, RANGES
from ..core.words import sentence
from ..hardware.errors import TravelLimitError
from ..hardware.stage import StageState, StageStatus
from .stage_adapter import StageAdapter

STEPS_UM = JOG_STEPS_UM
STATE_TEXT = {
    StageState.IDLE: ("Idle", "#2e7d32"), StageState.MOVING: ("Moving", "#1565c0"),
    StageState.JOG: ("Jogging", "#1565c0"), StageState.HOLD: ("Feed hold", "#ef6c00"),
    StageState.HOMING: ("Homing", "#1565c0"), StageState.ALARM: ("ALARM", "#c62828"),
    StageState.DISCONNECTED: ("Not connected", "#757575"),
}
ALARM_HELP = "The table is locked. Check that nothing is in its way, then Home it (or Unlock if you know where it is)."


def step_label(um: float) -> str:
    return f"{um / 1000:g} mm" if um >= 1000 else f"{um:g} µm"


def stop_button(parent: QtWidgets.QWidget | None = None) -> QtWidgets.QPushButton:
    b = QtWidgets.QPushButton("STOP", parent)
    b.setObjectName("stopButton")
    b.setToolTip("Halt the table at once (Esc)")
    b.setMinimumHeight(44)
    b.setStyleSheet("QPushButton#stopButton { background: #c62828; color: white; font-weight: bold;"
                    " font-size: 16pt; border-radius: 6px; padding: 4px 18px; }"
                    "QPushButton#stopButton:pressed { background: #8e0000; }")
    return b


class StagePanel(QtWidgets.QWidget):
    def __init__(self, adapter: StageAdapter, parent: QtWidgets.QWidget | None = None, stop=None):
        """stop: what the STOP button does (the window's: halt the table and cancel the job
        running; default: halt the table)."""
        super().__init__(parent)
        self.adapter = adapter
        travel = adapter.stage.travel
        lay = QtWidgets.QVBoxLayout(self)

        # readout
        big = QtGui.QFont()
        big.setPointSize(15)
        big.setBold(True)
        self.x_label, self.y_label = QtWidgets.QLabel("X —"), QtWidgets.QLabel("Y —")
        for lab in (self.x_label, self.y_label):
            lab.setFont(big)
            lab.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
        self.state_label = QtWidgets.QLabel("—")
        self.state_label.setAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)
        read = QtWidgets.QGridLayout()
        read.addWidget(self.x_label, 0, 0)
        read.addWidget(self.y_label, 1, 0)
        read.addWidget(self.state_label, 0, 1, 2, 1)
        lay.addLayout(read)
        # right under the readout, not below STOP: at the default window size the dock shows
        # only its top, and these say why a press did nothing
        self.alarm_label = QtWidgets.QLabel("")      # what the state means and what to do
        self.alarm_label.setWordWrap(True)
        self.alarm_label.setStyleSheet("color: #c62828; font-weight: bold;")
        lay.addWidget(self.alarm_label)
        self.message = QtWidgets.QLabel("")          # the last command's error, kept until the next command
        self.message.setWordWrap(True)
        self.message.setStyleSheet("color: #c62828;")
        lay.addWidget(self.message)

        # jog
        jog_box = QtWidgets.QGroupBox("Jog")
        jg = QtWidgets.QGridLayout(jog_box)
        self.step_combo = QtWidgets.QComboBox()
        for s in STEPS_UM:
            self.step_combo.addItem(step_label(s), float(s))
        self.step_combo.setToolTip("Distance of one jog button press or Shift+arrow")
        self.jog_buttons: dict[str, QtWidgets.QToolButton] = {}
        for key, (r, c, dx, dy, arrow) in {
            "+Y": (2, 1, 0, 1, QtCore.Qt.ArrowType.DownArrow), "-Y": (0, 1, 0, -1, QtCore.Qt.ArrowType.UpArrow),
            "-X": (1, 0, -1, 0, QtCore.Qt.ArrowType.LeftArrow), "+X": (1, 2, 1, 0, QtCore.Qt.ArrowType.RightArrow),
        }.items():
            b = QtWidgets.QToolButton()
            b.setArrowType(arrow)
            b.setToolTip(f"Jog {key} by the step")
            b.setMinimumSize(40, 40)
            b.clicked.connect(lambda _=False, dx=dx, dy=dy: self.jog_step(dx, dy))
            jg.addWidget(b, r, c)
            self.jog_buttons[key] = b
        jg.addWidget(self.step_combo, 1, 1)
        self.speed_spin = QtWidgets.QDoubleSpinBox()
        lo, hi = RANGES[("ui", "jog_speed_um_s")]
        self.speed_spin.setRange(lo / 1000.0, hi / 1000.0)
        self.speed_spin.setDecimals(1)
        self.speed_spin.setSuffix(" mm/s")
        self.speed_spin.setValue(10.0)
        self.speed_spin.setToolTip("Jog speed; go-to moves use the rapid rate")
        jg.addWidget(QtWidgets.QLabel("Speed"), 3, 0)
        jg.addWidget(self.speed_spin, 3, 1, 1, 2)
        hint = QtWidgets.QLabel("Arrow keys: hold to jog, release to stop. Shift+arrow: one step.")
        hint.setWordWrap(True)
        hint.setStyleSheet("color: #757575;")
        jg.addWidget(hint, 4, 0, 1, 3)
        lay.addWidget(jog_box)

        # go to
        go_box = QtWidgets.QGroupBox("Go to")
        gg = QtWidgets.QGridLayout(go_box)
        self.go_x, self.go_y = QtWidgets.QDoubleSpinBox(), QtWidgets.QDoubleSpinBox()
        for sp, lo, hi in ((self.go_x, travel.x_min, travel.x_max), (self.go_y, travel.y_min, travel.y_max)):
            sp.setDecimals(3)
            sp.setSuffix(" mm")
            # far past the travel, so that a target out of it (µm typed as mm, say) can be typed
            # whole and is refused visibly, not cut to the digits that fit
            sp.setRange(-1e6, 1e6)
            sp.valueChanged.connect(self._check_target)
        gg.addWidget(QtWidgets.QLabel("X"), 0, 0)
        gg.addWidget(self.go_x, 0, 1)
        gg.addWidget(QtWidgets.QLabel("Y"), 1, 0)
        gg.addWidget(self.go_y, 1, 1)
        self.go_button = QtWidgets.QPushButton("Go")
        self.go_button.clicked.connect(self.go_to)
        gg.addWidget(self.go_button, 0, 2, 2, 1)
        self.limit_label = QtWidgets.QLabel(f"Travel: {travel.describe()}")
        self.limit_label.setWordWrap(True)
        gg.addWidget(self.limit_label, 2, 0, 1, 3)
        lay.addWidget(go_box)

        # machine
        mach = QtWidgets.QGridLayout()
        self.home_button = QtWidgets.QPushButton("Home")
        self.unlock_button = QtWidgets.QPushButton("Unlock")
        self.hold_button = QtWidgets.QPushButton("Hold")
        self.resume_button = QtWidgets.QPushButton("Resume")
        self.home_button.clicked.connect(self.home)
        self.unlock_button.clicked.connect(self.unlock)
        self.hold_button.clicked.connect(lambda: adapter.controller.call("hold", "feed_hold"))
        self.resume_button.clicked.connect(lambda: adapter.controller.call("resume", "resume"))
        for i, b in enumerate((self.home_button, self.unlock_button, self.hold_button, self.resume_button)):
            mach.addWidget(b, i // 2, i % 2)
        lay.addLayout(mach)
        self.stop_button = stop_button(self)
        self.stop_button.clicked.connect(stop or adapter.controller.stop_now)
        lay.addWidget(self.stop_button)

        lay.addStretch(1)

        self._seeded_target = False
        self.job: str | None = None      # a station job moving the table: manual moves wait for it
        self._greyed = ""                  # why the position is shown greyed: "homing", "alarm" (no reports)
        adapter.status.connect(self.show_status)
        adapter.error.connect(self.show_error)
        self._check_target()

    # ---- actions --------------------------------------------------------------------------
    @property
    def step_um(self) -> float:
        return float(self.step_combo.currentData())

    def set_step_um(self, um: float) -> None:
        i = self.step_combo.findData(float(um))
        if i >= 0:
            self.step_combo.setCurrentIndex(i)

    @property
    def jog_speed_um_s(self) -> float:
        return self.speed_spin.value() * 1000.0

    def set_job(self, name: str | None) -> None:
        """A job moves the table from now (name) or no longer (None): jogs, go-to, homing and
        unlock are refused meanwhile (queued, they would run into the job's moves or after it);
        Hold, Resume and STOP stay."""
        if name is None and self.job is not None and self.message.text().startswith(f"{self.job} is moving"):
            self.message.setText("")          # the job that refused a jog has ended: the table is free
        self.job = name
        for b in (*self.jog_buttons.values(), self.home_button, self.unlock_button):
            b.setEnabled(name is None)
        self._check_target()

    def _manual_ok(self) -> bool:
        if self.job is None:
            return True
        self.show_error(f"{self.job} is moving the table: wait for it, or press STOP to end it.")
        return False

    def jog_step(self, dx: int, dy: int) -> None:
        if not self._manual_ok():
            return
        self.message.clear()
        st, t = self.adapter.last_status, self.adapter.stage.travel
        if st is not None:
            axes = [(a, d, v, lo, hi) for a, d, v, lo, hi in
                    (("X", dx, st.x_um, t.x_min, t.x_max), ("Y", dy, st.y_um, t.y_min, t.y_max)) if d]
            # a jog stops at the travel's end: at it already, the step would do nothing unsaid
            blocked = [a for a, d, v, lo, hi in axes if (d > 0 and v >= hi - 1e-3) or (d < 0 and v <= lo + 1e-3)]
            if blocked and len(blocked) == len(axes):
                self.show_error(f"The table is at the end of its {' and '.join(blocked)} travel "
                                f"({t.describe()}).")
                return
            # a step longer than what is left stops at the end: said, or it looks like a short step
            step = self.step_um
            short = [f"{a} {(lo if d < 0 else hi) / 1000:.3f} mm" for a, d, v, lo, hi in axes
                     if not lo <= v + d * step <= hi]
            if short:
                self.message.setText(f"The step stops at the end of the travel ({', '.join(short)}).")
        self.adapter.controller.jog(dx * self.step_um, dy * self.step_um, self.jog_speed_um_s)

    def jog_continuous(self, dx: int, dy: int) -> bool:
        """Jog toward the travel limit until jog_cancel (a held key); False if refused."""
        if not self._manual_ok():
            return False
        t = self.adapter.stage.travel
        far = max(t.x_max - t.x_min, t.y_max - t.y_min)
        self.message.clear()
        self.adapter.controller.jog(dx * far, dy * far, self.jog_speed_um_s)
        return True

    def home(self) -> None:
        if self._manual_ok():
            self.message.clear()
            self.adapter.controller.home()

    def unlock(self) -> None:
        if self._manual_ok():
            self.message.clear()
            self.adapter.controller.unlock()

    def _target_um(self) -> tuple[float, float]:
        return self.go_x.value() * 1000.0, self.go_y.value() * 1000.0

    def _check_target(self) -> bool:
        x, y = self._target_um()
        ok = self.adapter.stage.travel.contains(x, y)
        self.go_button.setEnabled(ok and self.job is None)
        bad = "" if ok else "color: #c62828;"
        self.limit_label.setStyleSheet(bad)
        self.limit_label.setText(("" if ok else "Outside the travel — ") + f"Travel: {self.adapter.stage.travel.describe()}")
        return ok

    def go_to(self) -> None:
        if not self._manual_ok():
            return
        x, y = self._target_um()
        try:
            self.adapter.controller.move_to(x, y)
            self.message.clear()
        except TravelLimitError as exc:
            self.show_error(str(exc))

    # ---- display --------------------------------------------------------------------------
    def show_status(self, st: StageStatus) -> None:
        if not self._seeded_target:
            # start the go-to fields at where the table is, not at a corner of the travel
            self._seeded_target = True
            self.go_x.setValue(st.x_um / 1000)
            self.go_y.setValue(st.y_um / 1000)
        self.x_label.setText(f"X {st.x_um / 1000:10.3f} mm")
        self.y_label.setText(f"Y {st.y_um / 1000:10.3f} mm")
        # GRBL reports nothing while it homes: the figures are where the table was when it began
        # (restyled only when that changes: a style sheet set at every readout re-polishes the label)
        homing = st.state is StageState.HOMING
        # in alarm the figures are doubtful too: after a hard limit the controller is not asked
        # (it answers nothing but a reset) and the steps it counted may not be where the table is
        doubt = "homing" if homing else "alarm" if st.state is StageState.ALARM else ""
        if doubt != self._greyed:
            self._greyed = doubt
            for lab in (self.x_label, self.y_label):
                lab.setStyleSheet("color: #9e9e9e;" if doubt else "")
                lab.setToolTip({"homing": "Where the table was when homing began: the controller reports no "
                                          "position until homing ends.",
                                "alarm": "The last position reported before the alarm: the table may not be "
                                         "there. Homing finds out where it is."}.get(doubt, ""))
        text, colour = STATE_TEXT.get(st.state, (st.state.value, "#757575"))
        self.state_label.setText(text)
        self.state_label.setStyleSheet(f"background: {colour}; color: white; font-weight: bold;"
                                       " padding: 6px; border-radius: 4px;")
        if st.state is StageState.ALARM:
            detail = f" ({st.message})" if st.message else ""
            self.alarm_label.setText(f"Alarm{detail}. {ALARM_HELP}")
        elif homing:
            self.alarm_label.setText("Homing: the table seeks its limit switches; the controller reports "
                                     "no position until it is done (STOP ends it).")
        else:
            # what the controller still says out of alarm: a doubtful position after an unlock,
            # a manual tool change waiting
            self.alarm_label.setText(sentence(st.message))

    def show_error(self, msg: str) -> None:
        self.message.setText(msg)
