"""Qt face of the StageController: its callbacks become signals delivered on the GUI thread."""

from __future__ import annotations

from PySide6 import QtCore

from ..hardware.stage import Stage, StageStatus
from ..hardware.stage_worker import StageController


class StageAdapter(QtCore.QObject):
    status = QtCore.Signal(object)        # StageStatus
    error = QtCore.Signal(str)
    busy = QtCore.Signal(bool, str)

    def __init__(self, stage: Stage, parent: QtCore.QObject | None = None):
        super().__init__(parent)
        # signals emitted from worker threads are queued to this object's (the GUI) thread
        self.controller = StageController(stage, self.status.emit, self.error.emit, self.busy.emit)
        self.controller.start()

    @property
    def stage(self) -> Stage:
        return self.controller.stage

    @property
    def last_status(self) -> StageStatus | None:
        return self.controller.last_status

    def shutdown(self, timeout_s: float = 2.0) -> bool:
        return self.controller.shutdown(timeout_s)
