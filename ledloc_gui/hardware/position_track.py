"""Where the table was at a given moment, from its timestamped status readouts.

A frame shown while the table moves was taken somewhere else than the frame the chip
overlay was measured on (detection takes tens of milliseconds and runs a few times a
second). Looking both moments up here tells how far apart they are. Times are host
``time.monotonic()`` seconds: the poller stamps each readout, the grabber each frame.
"""

from __future__ import annotations

import bisect
import threading
from collections import deque

import numpy as np

MAX_EXTRAPOLATION_S = 0.25   # past the newest readout of a moving table: a little over two polls


class PositionTrack:
    def __init__(self, maxlen: int = 300):
        self._t: deque[float] = deque(maxlen=maxlen)
        self._p: deque[tuple[float, float, bool]] = deque(maxlen=maxlen)
        self._lock = threading.Lock()
        self._stop_t = float("-inf")

    def stopping(self, t: float) -> None:
        """A stop was sent at t: a moving table is not carried on past it (it brakes within a few
        ms from there; carried on at full speed until the next readout it would overshoot)."""
        with self._lock:
            self._stop_t = float(t)

    def add(self, t: float, x_um: float, y_um: float, moving: bool) -> None:
        """One readout; readouts older than the newest are ignored (a late reply)."""
        with self._lock:
            if self._t and t <= self._t[-1]:
                return
            self._t.append(float(t))
            self._p.append((float(x_um), float(y_um), bool(moving)))

    @property
    def newest_time(self) -> float | None:
        with self._lock:
            return self._t[-1] if self._t else None

    def motion_around(self, t: float | None) -> tuple[float, bool] | None:
        """How far (µm) the table went between the readouts on either side of t, and whether it
        moved then: at(t) lies on the straight line between them, so for a move that does not
        turn back its error is at most that far (near a start or a stop it can be a good part
        of it; in steady motion it is far less). None when t is not between two readouts,
        except after the last one of a table standing still: (0, False)."""
        if t is None:
            return None
        with self._lock:
            times, pts = list(self._t), list(self._p)
        k = bisect.bisect_right(times, t)
        if k == 0:
            return None
        if k == len(times):
            return (0.0, False) if not pts[-1][2] else None
        (x0, y0, m0), (x1, y1, m1) = pts[k - 1], pts[k]
        span = float(np.hypot(x1 - x0, y1 - y0))
        return span, bool(m0 or m1 or span > 0)

    def at(self, t: float | None) -> np.ndarray | None:
        """(x, y) µm at time t, or None where the track cannot tell: before its first readout,
        or well after the last one of a table that was moving."""
        if t is None:
            return None
        with self._lock:
            times, pts, stop_t = list(self._t), list(self._p), self._stop_t
        if not times or t < times[0]:
            return None
        k = bisect.bisect_right(times, t)
        if k < len(times):                        # between two readouts: straight between them
            t0, t1 = times[k - 1], times[k]
            (x0, y0, _), (x1, y1, _) = pts[k - 1], pts[k]
            f = (t - t0) / (t1 - t0)
            return np.array([x0 + f * (x1 - x0), y0 + f * (y1 - y0)])
        x1, y1, moving = pts[-1]
        dt = (min(t, stop_t) if stop_t > times[-1] else t) - times[-1]
        if not moving or dt <= 0:                 # standing still at the last readout (or at it)
            return np.array([x1, y1])
        if dt > MAX_EXTRAPOLATION_S or len(times) < 2:
            return None
        # moving at the last readout: on at the speed of the last two
        x0, y0, _ = pts[-2]
        span = times[-1] - times[-2]
        return np.array([x1 + (x1 - x0) * dt / span, y1 + (y1 - y0) * dt / span])
