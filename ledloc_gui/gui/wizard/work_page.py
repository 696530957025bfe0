"""A wizard page whose work runs in a worker: Start, Stop, a progress bar, the result, and
plain words when something goes wrong. Next opens only when the work is done; going Back
keeps the result, and starting again redoes it (the session then clears every later step)."""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

from ...core.calibration import CalibrationError
from ...core.settings import WIZARD_COUNT_RANGE
from ...core.station.positioning import ChipLost
from ...core.words import sentence
from ...hardware.errors import DeviceError, StageAlarm


def advice_for(exc: BaseException | None, msg: str) -> str:
    """What went wrong and what to do, in the words an operator needs."""
    if isinstance(exc, StageAlarm):
        return (f"The table raised an alarm and stopped: {sentence(exc)} Clear it with Stage → Home (or Unlock "
                "once the cause is fixed), then press Start again.")
    if isinstance(exc, ChipLost):
        return (f"A chip was not where it should be: {sentence(exc)} Check that the camera sees the wafer (move "
                "the table with the Stage panel) and that nothing covers the chips, then press Start again.")
    if isinstance(exc, DeviceError):
        return (f"The hardware reported a fault: {sentence(exc)} Check the cables and the controller, then press "
                "Start again.")
    if isinstance(exc, CalibrationError):
        return f"The calibration could not be solved: {sentence(exc)} Go Back and collect the chips again."
    return msg


class WorkPage(QtWidgets.QWizardPage):
    stage = ""                       # the session stage this page runs
    start_text = "Start"
    again_text = "Do it again"

    def __init__(self, wizard, title: str, explain: str):
        super().__init__()
        self.wiz = wizard
        self.setTitle(title)
        self.job = None
        lay = QtWidgets.QVBoxLayout(self)
        self.explain = QtWidgets.QLabel(explain)
        self.explain.setWordWrap(True)
        lay.addWidget(self.explain)
        self.options = QtWidgets.QHBoxLayout()
        lay.addLayout(self.options)
        row = QtWidgets.QHBoxLayout()
        self.start_button = QtWidgets.QPushButton(self.start_text)
        self.start_button.setMinimumHeight(32)
        self.start_button.clicked.connect(self.start)
        self.stop_button = QtWidgets.QPushButton("Stop")
        self.stop_button.setToolTip("Halt the table now and end this step; nothing is saved")
        self.stop_button.setEnabled(False)
        self.stop_button.clicked.connect(self.stop)
        self.progress = QtWidgets.QProgressBar()
        self.progress.setRange(0, 100)
        self.step_label = QtWidgets.QLabel("")
        row.addWidget(self.start_button)
        row.addWidget(self.stop_button)
        row.addWidget(self.progress, 1)
        lay.addLayout(row)
        lay.addWidget(self.step_label)
        self.problem = QtWidgets.QLabel("")
        self.problem.setWordWrap(True)
        self.problem.setStyleSheet("color: #c62828;")
        lay.addWidget(self.problem)
        self.body = QtWidgets.QVBoxLayout()
        lay.addLayout(self.body, 1)
        self.result_label = QtWidgets.QLabel("")
        self.result_label.setWordWrap(True)
        self.result_label.setTextFormat(QtCore.Qt.TextFormat.RichText)
        self.result_label.setAlignment(QtCore.Qt.AlignmentFlag.AlignTop)
        self.body.addWidget(self.result_label, 1)

    def count_option(self, label: str, value: int, suffix: str, setting: str = "") -> QtWidgets.QSpinBox:
        """A count the step takes (frames, moves), shown before its Start button; setting: the
        window's ui setting that keeps the one last used (kept_count stores it)."""
        box = QtWidgets.QSpinBox()
        box.setRange(*WIZARD_COUNT_RANGE)
        kept = self._ui().get(setting, 0) if setting else 0
        box.setValue(kept if isinstance(kept, int) and box.minimum() <= kept <= box.maximum() else value)
        box.setSuffix(suffix)
        self.options.addWidget(QtWidgets.QLabel(label))
        self.options.addWidget(box)
        self.options.addStretch(1)
        return box

    def _ui(self) -> dict:
        settings = getattr(self.wiz.host, "settings", None)
        return settings.data["ui"] if settings is not None else {}

    def kept_count(self, setting: str, value: int) -> int:
        """value, kept as the count last used (it survives a restart)."""
        ui = self._ui()
        if ui.get(setting) != value and setting in ui:
            ui[setting] = value
            self.wiz.host.save_settings()
        return value

    @property
    def session(self):
        return self.wiz.session

    @property
    def host(self):
        return self.wiz.host

    @property
    def running(self) -> bool:
        """From Start until the page has heard how the work ended."""
        return self.job is not None

    # ---- to override ----------------------------------------------------------------------------
    def work(self, progress, cancel):
        raise NotImplementedError

    def show_result(self) -> None:
        """Show what the session holds for this stage (or nothing yet)."""

    def on_progress(self, p) -> None:
        """A view may follow the work (the chips planned and visited)."""

    # ---- running ----------------------------------------------------------------------------------
    def before_start(self) -> None:
        """On the window's thread, before the work starts in the background: take what the
        page's options say (work() must not read widgets or write settings off this thread)."""

    def start(self) -> None:
        self.before_start()
        self.problem.setText("")
        self.step_label.setText("Starting…")
        self.progress.setValue(0)
        job = self.host.actions_.run_job(self.title(), self.work, self._done, self._failed, self._cancelled,
                                         self._progressed)
        if job is None:
            self.problem.setText("Another job is running in the main window; wait for it or press STOP there.")
            self.step_label.setText("")
            return
        self.job = job
        self._set_running(True)

    def stop(self) -> None:
        if self.running:
            self.job.cancel()

    def _set_running(self, on: bool) -> None:
        self.start_button.setEnabled(not on)
        self.stop_button.setEnabled(on)
        self.completeChanged.emit()
        # after it: the wizard sets its buttons on completeChanged, Back enabled among them
        back = self.wiz.button(QtWidgets.QWizard.WizardButton.BackButton)
        back.setEnabled(not on and self.wiz.currentId() != self.wiz.startId())

    def _progressed(self, p) -> None:
        self.progress.setValue(int(100 * p.fraction))
        self.step_label.setText(p.step)
        self.on_progress(p)

    def _done(self, _result) -> None:
        self.job = None
        self.progress.setValue(100)
        self.step_label.setText("Done.")
        self._set_running(False)
        self.show_result()
        self.start_button.setText(self.again_text)

    def _failed(self, msg: str) -> None:
        exc = self.job.exception if self.job is not None else None
        self.job = None
        self.step_label.setText("")
        self.problem.setText(advice_for(exc, msg) + " " + self.wiz.kept_words())
        self._set_running(False)
        self.show_result()

    def _cancelled(self) -> None:
        self.job = None
        self.step_label.setText("")
        self.problem.setText("Stopped: the table was halted. " + self.wiz.kept_words() +
                             " Press Start to do this step again.")
        self._set_running(False)
        self.show_result()

    # ---- QWizardPage ------------------------------------------------------------------------------
    def isComplete(self) -> bool:
        return not self.running and self.session.done(self.stage)

    def initializePage(self) -> None:
        self.problem.setText("")
        done = self.session.done(self.stage)
        self.start_button.setText(self.again_text if done else self.start_text)
        self.progress.setValue(100 if done else 0)
        self.step_label.setText("")
        self.show_result()

    def cleanupPage(self) -> None:
        """Going Back keeps what was measured here (the default would reset the page)."""
