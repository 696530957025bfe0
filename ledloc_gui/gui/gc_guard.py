"""Garbage collection in the GUI thread only, and a short interpreter switch interval.

Python's cycle collector runs in whichever thread happens to allocate. If it frees a Qt
object there while the GUI thread holds the interpreter and waits on a Qt lock, both wait
for ever. So while the window runs, automatic collection is off and a timer in the GUI
thread collects instead."""

from __future__ import annotations

import gc
import sys

from PySide6 import QtCore


FULL_EVERY = 30     # timer ticks between full collections


class MainThreadCollector(QtCore.QObject):
    def __init__(self, interval_ms: int = 1000, parent: QtCore.QObject | None = None):
        super().__init__(parent)
        # workers (camera, detection, serial) hand the interpreter back sooner, so the GUI
        # thread waits at most about a millisecond for it between their steps
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(0.001)
        self._was_enabled = gc.isenabled()
        self._threshold = gc.get_threshold()
        gc.disable()
        self._ticks = 0
        self.timer = QtCore.QTimer(self)
        self.timer.timeout.connect(self.collect)
        self.timer.start(interval_ms)

    def collect(self) -> None:
        """Young generations as gc would; the old one only now and then, since a full pass over
        everything Qt, numpy and scipy brought in would itself stall the window."""
        c0, c1, _ = gc.get_count()
        self._ticks += 1
        if self._ticks % FULL_EVERY == 0:
            gc.collect(2)
        elif c0 > self._threshold[0]:
            gc.collect(1 if c1 > self._threshold[1] else 0)

    def freeze_startup(self) -> None:
        """Move what exists now (modules, the window) out of the collector's way for good."""
        gc.collect()
        gc.freeze()

    def stop(self) -> None:
        self.timer.stop()
        sys.setswitchinterval(self._switch)
        gc.unfreeze()
        gc.collect()
        if self._was_enabled:
            gc.enable()
