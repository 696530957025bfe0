"""Clocks for the simulated station.

Everything in the simulator that takes time asks a Clock. ``RealClock`` is wall time;
``VirtualClock`` jumps forward on ``sleep`` so tests run motion instantly yet keep
time-realistic numbers (move durations, settle, poll rates).
"""

from __future__ import annotations

import threading
import time


class Clock:
    def now(self) -> float:
        raise NotImplementedError

    def sleep(self, seconds: float) -> None:
        raise NotImplementedError

    @property
    def instant(self) -> bool:
        return False


class RealClock(Clock):
    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class VirtualClock(Clock):
    """Simulated time that only moves when someone sleeps (or calls advance)."""

    def __init__(self, start: float = 0.0):
        self._t = float(start)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def sleep(self, seconds: float) -> None:
        self.advance(seconds)
        # let other threads (a serial reader, a poller) run; virtual time stays put meanwhile
        time.sleep(0)

    def advance(self, seconds: float) -> None:
        if seconds > 0:
            with self._lock:
                self._t += float(seconds)

    @property
    def instant(self) -> bool:
        return True
