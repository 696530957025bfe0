"""Recording the live camera from the window: a dialog for where and how often, and the
control that runs a LiveRecording beside the view (the table can be jogged meanwhile) and
says how far it has got."""

from __future__ import annotations

import time
from pathlib import Path

from PySide6 import QtCore, QtGui, QtWidgets

from ..core.settings import RANGES, data_dir
from ..core.words import plural
from ..hardware.cameras.recording import LiveRecording, RecordingError, TrackPosition
from .dialog_parts import problem_and_buttons


class RecordDialog(QtWidgets.QDialog):
    """Where to record, one frame how often, how many. start(folder, interval_s, count) is
    called on OK and returns '' or why it cannot start; the dialog stays open on a refusal."""

    def __init__(self, parent, folder: str, interval_s: float, count: int, start):
        super().__init__(parent)
        self.setWindowTitle("Record frames")
        self._start = start
        form = QtWidgets.QFormLayout(self)
        row = QtWidgets.QHBoxLayout()
        self.folder = QtWidgets.QLineEdit(folder)
        self.folder.setMinimumWidth(self.folder.fontMetrics().horizontalAdvance("x" * 48))
        browse = QtWidgets.QPushButton("Choose folder…")
        browse.clicked.connect(self._browse)
        row.addWidget(self.folder, 1)
        row.addWidget(browse)
        form.addRow("Folder", row)
        self.interval = QtWidgets.QDoubleSpinBox()
        self.interval.setRange(*RANGES[("ui", "record_interval_s")])
        self.interval.setDecimals(2)
        self.interval.setSuffix(" s")
        self.interval.setSpecialValueText("every frame")
        self.interval.setValue(interval_s)
        form.addRow("One frame every", self.interval)
        self.count = QtWidgets.QSpinBox()
        self.count.setRange(*(int(v) for v in RANGES[("ui", "record_frames")]))
        self.count.setSpecialValueText("until stopped")
        self.count.setValue(count)
        form.addRow("Frames", self.count)
        note = QtWidgets.QLabel("Each frame is saved losslessly (PNG) with its time, exposure, gain and the "
                                "table position when it was taken. The table can be moved meanwhile: a "
                                "frame taken while it moves gets a position between two readouts, and its "
                                "row says so and how far apart they were. Frames that come while one is "
                                "being saved are not kept (the count says how many). File → Open "
                                "recording… replays it.")
        note.setWordWrap(True)
        note.setStyleSheet("color: #757575;")
        form.addRow(note)
        self.problem = problem_and_buttons(self, form, "Start recording")

    def _browse(self) -> None:
        """Where the recording's own folder goes: the chosen folder gets a new one inside it
        (a recording is never mixed into a folder of other files)."""
        current = Path(self.folder.text().strip() or ".")
        d = QtWidgets.QFileDialog.getExistingDirectory(self, "Put the recording in", str(current.parent))
        if d:
            self.folder.setText(str(new_folder(Path(d), current.name or time.strftime("%Y%m%d-%H%M%S"))))

    def accept(self) -> None:
        folder = self.folder.text().strip()
        if not folder:
            self.problem.setText("Choose a folder for the recording.")
            return
        why = self._start(folder, self.interval.value(), self.count.value())
        if why:
            # a long path has no spaces to wrap at: let it wrap after each separator
            self.problem.setText(why.replace("/", "/\u200b"))
            self.adjustSize()
            return
        super().accept()


def new_folder(parent: Path, name: str) -> Path:
    """parent/name, or parent/name-2, -3 … when that exists already (two recordings started
    within the same second)."""
    p, n = parent / name, 2
    while p.exists():
        p, n = parent / f"{name}-{n}", n + 1
    return p


class RecordingControl(QtCore.QObject):
    """The window's one recording: the Record action starts it (after the dialog) and stops it;
    the status line says frames so far; it ends on its own at its count or on a fault, told in
    the messages. Every frame written gets its row before the recording counts as ended."""

    def __init__(self, window):
        super().__init__(window)
        self.w = window
        self.recording: LiveRecording | None = None
        self.dialog: RecordDialog | None = None
        self._why_ended = ""                   # said with the end: why it was stopped, if not by the operator
        self.action = QtGui.QAction("&Record frames…", window)
        self.action.setCheckable(True)
        self.action.setShortcut(QtGui.QKeySequence("Ctrl+Shift+R"))
        self.action.setToolTip("Record the live camera, with the table position of every frame, into a folder")
        self.action.triggered.connect(self._triggered)
        self.label = QtWidgets.QLabel("")          # in the Camera dock: how far, and where
        self.label.setWordWrap(True)
        self.status_label = QtWidgets.QLabel("")   # in the status bar: that it runs, always in sight
        self.status_label.setStyleSheet("color: #c62828; font-weight: bold;")
        self._timer = QtCore.QTimer(self)
        self._timer.timeout.connect(self.refresh)

    def _triggered(self, checked: bool) -> None:
        if not checked:
            self.stop()
            return
        self.action.setChecked(False)          # checked once it runs, not while the dialog is open
        ui = self.w.settings.data["ui"]
        parent = ui.get("record_folder") or str(data_dir() / "recordings")
        dlg = RecordDialog(self.w, str(new_folder(Path(parent), time.strftime("%Y%m%d-%H%M%S"))),
                           float(ui.get("record_interval_s", 0.0)), int(ui.get("record_frames", 0)), self.start)
        self.dialog = dlg
        dlg.open()

    def start(self, folder: str, interval_s: float = 0.0, count: int = 0) -> str:
        """Start recording; '' when it runs, else why not (in words)."""
        if self.recording is not None and self.recording.running:
            if self.recording.stopping:
                return f"The recording into {self.recording.folder} is still ending; try again in a moment."
            return f"A recording into {self.recording.folder} is running; stop it first."
        folder = str(Path(folder).expanduser().absolute())     # not the launch folder's, later
        # a recorded image does not follow the table: where the table is says nothing of its frames
        track = TrackPosition(self.w.stage.controller.track) if self.w.camera_sees_table else None
        try:
            rec = LiveRecording(self.w.grabber, folder, count=count or None, interval_s=interval_s,
                                position=track)
        except (RecordingError, ValueError) as exc:
            return str(exc)
        ui = self.w.settings.data["ui"]
        ui["record_folder"] = str(Path(folder).parent)    # new recordings go beside it
        ui["record_interval_s"], ui["record_frames"] = float(interval_s), int(count)
        self.recording = rec.start()
        self.action.setChecked(True)
        self.action.setText("Stop &recording")
        self.w.report(f"Recording into {rec.folder}" + (f", one frame every {interval_s:g} s" if interval_s else "")
                      + (f", {plural(count, 'frame')}." if count else ", until stopped."))
        self._timer.start(250)
        self.refresh()
        return ""

    def stop(self, why: str = "", wait: bool = False) -> None:
        """Stop the recording. This returns at once: the frames already saved get their rows in
        the recording's own thread (a row waits for the table's next readout, a frame being saved
        for the disk), and refresh() tells the end. wait: until then (at most 5 s), for a camera
        that is going away."""
        rec = self.recording
        if rec is None:
            self.action.setChecked(False)
            return
        if not rec.stopping:                   # a stop already asked for keeps its reason
            self._why_ended = why
        rec.stop(5.0 if wait else 0.0)
        self.refresh()

    def refresh(self) -> None:
        rec = self.recording
        if rec is None:
            return
        frames = plural(rec.frames, "frame")
        skipped = f"; {plural(rec.skipped, 'frame')} came while one was being saved (not kept)" \
            if rec.skipped else ""
        if rec.stopping:
            self.action.setEnabled(False)      # until it has ended: a second stop is no new one
            self.label.setText(f"Stopping the recording: {frames}; the last of them get their rows…\n{rec.folder}")
            self.status_label.setText(f"● REC {rec.frames} stopping")
            return
        if rec.running:
            # a station job takes the camera: the recording waits, and says so
            paused = " (paused: a station job has the camera)" if self.w.grabber.paused else ""
            self.label.setText(f"● Recording: {frames}{skipped}{paused}\n{rec.folder}")
            self.label.setStyleSheet("color: #c62828; font-weight: bold;")
            self.status_label.setText(f"● REC {rec.frames}" + (" paused" if paused else ""))
            self.status_label.setToolTip(str(rec.folder) + paused)
            return
        self._timer.stop()
        self.recording = None
        self.action.setEnabled(True)
        self.action.setChecked(False)
        self.action.setText("&Record frames…")
        self.status_label.setText("")
        if rec.error:
            # kept in sight on the dock (the messages scroll on): a long recording left alone
            self.label.setText(f"The last recording stopped after {frames}: {rec.error}\n{rec.folder}")
            self.label.setStyleSheet("color: #c62828;")
            self.w.report(f"The recording into {rec.folder} stopped after {frames}: {rec.error}")
        else:
            self.label.setText(f"Last recording: {frames} in {rec.folder}")
            self.label.setStyleSheet("")
            why = self._why_ended
            self.w.report(f"Recording ended{f' ({why})' if why else ''}: {frames} in {rec.folder}{skipped}.")
        self._why_ended = ""

    def shutdown(self) -> None:
        """Before the camera goes (a device change, closing the window)."""
        if self.recording is not None:
            self.stop("the camera was closed", wait=True)
