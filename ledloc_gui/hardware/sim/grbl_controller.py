"""A simulated GRBL 1.1 controller: our own implementation of the documented protocol subset,
driving the one simulated table (SimTable) of a station, so the real driver runs unchanged.

Bytes come in through feed(); real-time bytes act at once, lines wait in the receive buffer
until the next tick (as on the board, where a '0x85' sent before its '$J=' line was parsed is
ignored). tick() runs from read() and from the pseudo-terminal server loop. All motion time
is the table's clock; only the host-bound buffer (late acks) uses real time.

Machine space: the table X in [x_min, x_max] µm is MPos X = (x - x_max) / 1000 mm, so home
(the max corner) is MPos 0 and the rest of the travel is negative.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass

import numpy as np

from .grbl_commands import PLANNER_BLOCKS, VERSION, CommandsMixin, system_command
from .grbl_faults import Faults, OutputBuffer
from .grbl_gcode import LINE_MAX, GcodeError, clean, parse_block

BANNER = f"Grbl {VERSION} ['$' for help]"
_OVERFLOW = object()


@dataclass
class _Block:
    target: np.ndarray   # table µm
    speed: float         # µm/s
    jog: bool


def default_settings(params) -> dict[int, float]:
    tr = params.travel
    steps = 1000.0 / params.encoder_resolution_um if params.encoder_resolution_um > 0 else 1000.0
    rate = params.max_speed_um_s * 0.06
    acc = params.accel_um_s2 / 1000.0
    return {0: 10, 1: 25, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0, 10: 1, 11: 0.010, 12: 0.002, 13: 0,
            20: 1, 21: 1, 22: 1, 23: 0, 24: 25.0, 25: params.home_speed_um_s * 0.06, 26: 250, 27: 1.0,
            30: 1000, 31: 0, 32: 0, 100: steps, 101: steps, 102: 250.0, 110: rate, 111: rate, 112: 500.0,
            120: acc, 121: acc, 122: 10.0, 130: (tr.x_max - tr.x_min) / 1000, 131: (tr.y_max - tr.y_min) / 1000,
            132: 0.0}


class SimGrblController(CommandsMixin):
    def __init__(self, station=None, *, table=None, homing_lock: bool = False, faults: Faults | None = None):
        self.table = table if table is not None else station.table
        self.clock = self.table.clock
        self.faults = faults or Faults()
        self._cv = threading.Condition(threading.RLock())
        self.settings = default_settings(self.table.params)
        self._out = OutputBuffer(self.faults)
        self._rx = bytearray()
        self._rx_overflow = False
        self._last_cr = False
        self._lines: collections.deque = collections.deque()
        self._queue: collections.deque[_Block] = collections.deque()
        self.state = "Alarm" if homing_lock else "Idle"
        self.alarm_code: int | None = None
        self.critical = False
        self._jog_cancel = False
        self._dwell_s: float | None = None
        self._dwell_until: float | None = None
        self._reports = 0
        self._alarm_at: float | None = None
        self._disconnect_at: float | None = None
        self.link_epoch = 0
        self.received: collections.deque[str] = collections.deque(maxlen=200)  # lines, for tests
        self.queries: collections.deque[float] = collections.deque(maxlen=1000)  # real times of '?', for tests
        self._reset_modal()
        self._planned = self.table.target

    # ---- the host side -------------------------------------------------------------------
    def connect(self, reset: bool = True) -> int:
        """A host opened the port; with ``reset`` the board restarts as an Arduino does on DTR."""
        with self._cv:
            self.link_epoch += 1
            self._out.clear()
            if reset:
                self._reset()
            self._cv.notify_all()
            return self.link_epoch

    def feed(self, data: bytes) -> None:
        with self._cv:
            for b in self.faults.inbound(data):
                self._byte(b)
            self._cv.notify_all()

    def read(self, n: int, timeout_s: float | None) -> bytes:
        """Up to n host-bound bytes, waiting up to timeout_s real seconds for the first."""
        end = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cv:
            while True:
                self.tick()
                data = self._out.take(n)
                if data:
                    return data
                now = time.monotonic()
                if end is not None and now >= end:
                    return b""
                wait = 0.002 if end is None else min(0.002, end - now)
                self._cv.wait(max(wait, 0.0))

    def waiting(self) -> int:
        with self._cv:
            self.tick()
            return self._out.ready()

    def clear_output(self) -> None:
        with self._cv:
            self._out.clear()

    def tick(self) -> None:
        with self._cv:
            now = self.clock.now()
            self._fault_tick(now)
            self._advance(now)
            self._process_lines()
            self._advance(self.clock.now())

    # ---- bytes ----------------------------------------------------------------------------
    def _byte(self, b: int) -> None:
        if b == 0x3F:
            self.queries.append(time.monotonic())
            self._advance(self.clock.now())
            self._report()
        elif b == 0x21:
            self._feed_hold()
        elif b == 0x7E:
            self._cycle_start()
        elif b == 0x18:
            self._reset()
        elif b == 0x85:
            self._jog_cancel_rt()
        elif b >= 0x80:
            pass  # overrides and safety door: not on this table
        elif b in (10, 13):
            if b == 10 and self._last_cr:
                self._last_cr = False
                return  # CR LF from a terminal is one line end
            self._last_cr = b == 13
            self._lines.append(_OVERFLOW if self._rx_overflow else self._rx.decode("ascii", "replace"))
            self._rx.clear()
            self._rx_overflow = False
        else:
            self._last_cr = False
            if len(self._rx) >= LINE_MAX - 1:
                self._rx_overflow = True
            else:
                self._rx.append(b)

    def _emit(self, line: str, ack: bool = False) -> None:
        self._out.put(line, ack)

    def _ok(self) -> None:
        self._emit("ok", True)

    def _error(self, code: int) -> None:
        self._emit(f"error:{code}", True)

    # ---- geometry ---------------------------------------------------------------------------
    def _mpos(self, p_um: np.ndarray) -> np.ndarray:
        tr = self.table.params.travel
        return (p_um - np.array([tr.x_max, tr.y_max])) / 1000.0

    def _from_mpos(self, m_mm: np.ndarray) -> np.ndarray:
        tr = self.table.params.travel
        return np.array([tr.x_max, tr.y_max]) + np.asarray(m_mm, float) * 1000.0

    def _in_soft_limits(self, m_mm: np.ndarray) -> bool:
        s = self.settings
        return bool(-s[130] - 1e-9 <= m_mm[0] <= 1e-9 and -s[131] - 1e-9 <= m_mm[1] <= 1e-9)

    def _path_speed(self, d_um: np.ndarray, want_um_s: float | None) -> float:
        """Per-axis max rates ($110, $111) cap the path speed, as GRBL's planner does."""
        L = float(np.hypot(*d_um))
        caps = [self.settings[110] / 0.06, self.settings[111] / 0.06]
        v = want_um_s if want_um_s is not None else float("inf")
        for c, di in zip(caps, d_um):
            if L > 0 and abs(di) > 1e-12:
                v = min(v, c * L / abs(di))
        return v if np.isfinite(v) else min(caps)

    # ---- motion -----------------------------------------------------------------------------
    def _start_next(self, now: float) -> None:
        blk = self._queue.popleft()
        try:
            self.table.move_to(float(blk.target[0]), float(blk.target[1]), blk.speed)
        except Exception:  # the table refused (it should not: targets are checked first)
            self._alarm(1, critical=True)
            return
        self.state = "Jog" if blk.jog else "Run"
        self._arm_faults(now)

    def _advance(self, now: float) -> None:
        tb = self.table
        if self.state == "Home":
            if not tb.is_moving(now):
                self.state = "Idle"
                self._planned = tb.target
                self._ok()
        elif self.state in ("Run", "Jog"):
            if not tb.is_moving(now):
                if self._jog_cancel:
                    self._queue.clear()
                    self._jog_cancel = False
                if self._queue:
                    self._start_next(now)
                else:
                    self.state = "Idle"
                    self._planned = tb.target
        if self._dwell_s is not None and self.state == "Idle":
            if self._dwell_until is None:
                self._dwell_until = now + self._dwell_s
            if now >= self._dwell_until:
                self._dwell_s = self._dwell_until = None
                self._ok()

    def _queue_motion(self, target_um: np.ndarray, speed: float, jog: bool) -> None:
        self._queue.append(_Block(target_um, speed, jog))
        self._planned = target_um
        if self.state == "Idle":
            self._start_next(self.clock.now())

    def _blocked(self) -> bool:
        return self.state == "Home" or self._dwell_s is not None or self.critical

    def _process_lines(self) -> None:
        while self._lines and not self._blocked():
            line = self._lines[0]
            if line is not _OVERFLOW and self._needs_room(line) and len(self._queue) >= PLANNER_BLOCKS:
                return  # planner full: the line waits (no ok yet), as on the board
            self._lines.popleft()
            if line is _OVERFLOW:
                self._error(11)
                continue
            self.received.append(line)
            self._execute(clean(line))

    @staticmethod
    def _needs_room(line: str) -> bool:
        s = line.lstrip().upper()
        return not s.startswith("$") or s.startswith("$J=")

    # ---- real-time commands -------------------------------------------------------------------
    def _feed_hold(self) -> None:
        if self.state == "Jog":
            self._jog_cancel_rt()
        elif self.state == "Run":
            self.table.hold()
            self.state = "Hold"
        elif self.state == "Idle":
            self.state = "Hold"

    def _cycle_start(self) -> None:
        if self.state == "Hold":
            self.table.resume()
            self.state = "Run" if (self.table.is_moving() or self._queue) else "Idle"

    def _jog_cancel_rt(self) -> None:
        if self.state == "Jog" and not self._jog_cancel:
            self.table.stop()
            self._queue.clear()
            self._jog_cancel = True

    def _reset(self) -> None:
        tb = self.table
        moving = self.state in ("Run", "Jog", "Home") or (self.state == "Hold" and tb.is_moving())
        code = 6 if self.state == "Home" else 3
        self._rx.clear()
        self._rx_overflow = False        # the line being received starts afresh
        self._last_cr = False
        self._lines.clear()
        self._queue.clear()
        self._jog_cancel = False
        self._dwell_s = self._dwell_until = None
        self._alarm_at = self._disconnect_at = None
        if moving:
            tb.abort(f"reset during motion (ALARM:{code})")
            self.state, self.alarm_code = "Alarm", code
            self._emit(f"ALARM:{code}")
        else:
            tb.stop()
            if self.state != "Alarm":
                self.state = "Idle"
        self.critical = False
        self._reset_modal()
        self._reports = 0
        self._planned = tb.target
        self._emit("")
        self._emit(BANNER)
        if self.state == "Alarm":
            self._emit("[MSG:'$H'|'$X' to unlock]")
        if self.faults.stray_ok_after_reset:
            self._emit("ok")

    def _alarm(self, code: int, critical: bool, stop_dead: bool = True) -> None:
        self._queue.clear()
        self._dwell_s = self._dwell_until = None
        if stop_dead:
            self.table.abort(f"ALARM:{code}")
        else:
            self.table.stop()
        self.state, self.alarm_code = "Alarm", code
        self._emit(f"ALARM:{code}")
        if critical:
            self.critical = True
            self._emit("[MSG:Reset to continue]")

    # ---- faults ------------------------------------------------------------------------------
    def _arm_faults(self, now: float) -> None:
        f = self.faults
        if f.alarm_after_s is not None and self._alarm_at is None:
            self._alarm_at = now + f.alarm_after_s
        if f.disconnect_after_s is not None and self._disconnect_at is None:
            self._disconnect_at = now + f.disconnect_after_s

    def _fault_tick(self, now: float) -> None:
        f = self.faults
        if self._alarm_at is not None and now >= self._alarm_at:
            self._alarm_at = f.alarm_after_s = None
            from ..grbl.codes import CRITICAL_ALARMS

            self._alarm(f.alarm_code, critical=f.alarm_code in CRITICAL_ALARMS)
        if self._disconnect_at is not None and now >= self._disconnect_at:
            self._disconnect_at = f.disconnect_after_s = None
            self.link_epoch += 1  # every open port is now dead; the board keeps running
            self._out.clear()

    # ---- lines -------------------------------------------------------------------------------
    def _reset_modal(self) -> None:
        self._modal = {"motion": 0, "distance": 90, "units": 21, "feed": 0.0}

    def _execute(self, s: str) -> None:
        if not s:
            self._ok()
        elif s.startswith("$"):
            system_command(self, s)
        elif self.state in ("Alarm", "Jog"):
            self._error(9)
        else:
            try:
                self._gcode(parse_block(s))
            except GcodeError as e:
                self._error(e.code)
