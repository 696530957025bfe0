"""Station jobs off the GUI thread: progress and results come back as signals, and Cancel
stops the table at once through the job's cancel token."""

from __future__ import annotations

import threading
import traceback
from typing import Any, Callable

from PySide6 import QtCore

from ..core.station.control import CancelToken, Cancelled, Progress


class Job(QtCore.QObject):
    progress = QtCore.Signal(str, float)     # what is being done, fraction done
    progressed = QtCore.Signal(object)       # the whole Progress, with what a view may show
    finished = QtCore.Signal(object)         # the job's return value
    failed = QtCore.Signal(str)              # a plain-words message
    cancelled = QtCore.Signal()

    def __init__(self, name: str, fn: Callable[[Callable[[Progress], None], CancelToken], Any],
                 parent: QtCore.QObject | None = None):
        super().__init__(parent)
        self.name = name
        self.fn = fn
        self.token = CancelToken()
        self.exception: BaseException | None = None    # what failed, for a page that advises on it
        self._thread = threading.Thread(target=self._run, name=f"job-{name}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def cancel(self) -> None:
        self.token.cancel()

    def _run(self) -> None:
        try:
            out = self.fn(self._progress, self.token)
        except Cancelled:
            self.cancelled.emit()
        except Exception as exc:
            self.exception = exc
            if self.token.cancelled:
                # the stop that cancel sent ended the move in progress: that is the cancel, not a fault
                self.cancelled.emit()
                return
            from ..hardware.errors import DeviceError

            msg = str(exc) if isinstance(exc, (DeviceError, ValueError, RuntimeError)) else \
                f"{type(exc).__name__}: {exc}"
            if not isinstance(exc, (DeviceError, ValueError, RuntimeError)):
                traceback.print_exc()
            self.failed.emit(f"{self.name}: {msg}")
        else:
            self.finished.emit(out)

    def _progress(self, p: Progress) -> None:
        self.progress.emit(p.step, p.fraction)
        self.progressed.emit(p)

    def join(self, timeout: float) -> bool:
        self._thread.join(timeout)
        return not self._thread.is_alive()

    @property
    def running(self) -> bool:
        return self._thread.is_alive()
