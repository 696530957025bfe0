"""Garbage collection in the GUI thread only.

Python's cycle collector runs in whichever thread happens to allocate. If it frees a Qt
object there while the GUI thread holds the interpreter and waits on a Qt lock, both wait
for ever. So while the window runs, automatic collection is off and a timer in the GUI
thread collects instead."""

from __future__ import annotations

import gc

from PySide6 import QtCore


class MainThreadCollector(QtCore.QObject):
    def __init__(self, interval_ms: int = 1000, parent: QtCore.QObject | None = None):
        super().__init__(parent)
        self._was_enabled = gc.isenabled()
        self._threshold = gc.get_threshold()
        gc.disable()
        self.timer = QtCore.QTimer(self)
        self.timer.timeout.connect(self.collect)
        self.timer.start(interval_ms)

    def collect(self) -> None:
        """Collect the generations whose counts passed their thresholds (as gc would)."""
        c0, c1, c2 = gc.get_count()
        if c0 > self._threshold[0]:
            gen = 2 if c2 > self._threshold[2] else 1 if c1 > self._threshold[1] else 0
            gc.collect(gen)

    def stop(self) -> None:
        self.timer.stop()
        gc.collect()
        if self._was_enabled:
            gc.enable()
