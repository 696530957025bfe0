"""The simulated servo X-Y table.

Two positions are kept apart, as on the real machine:
- the *encoder* position: what the controller reports; it follows the commanded
  trajectory and is quantised to the encoder resolution;
- the *true* position: where the table really is; it differs from the encoder by the
  positioning error (drawn afresh for every move), backlash on reversal and the
  ringing while the table settles. The camera renders from the true position.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace

import numpy as np

from ..errors import StageAlarm, StageError, TravelLimitError
from ..stage import Travel
from .clock import Clock, RealClock
from .motion import Segment

WAIT_SLICE_S = 0.01   # how often a waiting thread looks again (simulated seconds)


@dataclass(frozen=True)
class TableParams:
    travel: Travel = Travel()
    max_speed_um_s: float = 500_000.0          # 500 mm/s
    accel_um_s2: float = 5_000_000.0           # 5 m/s²
    settle_s: float = 0.030                    # ringing dies out within this time
    ringing_um: float = 3.0                    # amplitude at the end of a full-speed move
    ringing_hz: float = 120.0
    repeatability_um: float = 2.0              # ± bound of the random part of the positioning error (≈ 2σ)
    accuracy_um: float = 0.0                   # ± bound of the repeatable lead-screw error over the travel
    lead_error_period_um: float = 20_000.0     # its longest wavelength: smooth, so short moves barely see it
    encoder_resolution_um: float = 0.1
    backlash_um: float = 0.0
    home_speed_um_s: float = 50_000.0

    def with_(self, **kw) -> "TableParams":
        return replace(self, **kw)


class SimTable:
    """Time-realistic table on a Clock. Thread-safe; all times are the clock's."""

    def __init__(self, params: TableParams | None = None, clock: Clock | None = None,
                 seed: int = 0, start_um: tuple[float, float] | None = None):
        self.params = params or TableParams()
        self.clock = clock or RealClock()
        self._rng = np.random.default_rng(seed)
        self._lock = threading.RLock()
        tr = self.params.travel
        p = np.array(start_um if start_um is not None else
                     ((tr.x_min + tr.x_max) / 2, (tr.y_min + tr.y_max) / 2), float)
        self._seg = Segment(p, np.array([1.0, 0.0]), 0.0, self.clock.now(), 0.0, 1.0, 1.0)
        self._err_from = np.zeros(2)   # true - encoder at the segment start
        self._err_to = np.zeros(2)     # true - encoder once the segment ends
        self._last_dir = np.zeros(2)
        self._ring_amp = 0.0
        self._held_target: np.ndarray | None = None
        self._held_speed = 0.0
        self.alarm: str | None = None
        self.homed = False
        self.moves = 0
        self._lead_phase = self._rng.uniform(0, 2 * np.pi, 6)

    # ---- queries -------------------------------------------------------------------
    def _now(self, t: float | None) -> float:
        return self.clock.now() if t is None else t

    def commanded(self, t: float | None = None) -> np.ndarray:
        """Trajectory position (not quantised)."""
        with self._lock:
            return self._seg.position(self._now(t))

    def encoder(self, t: float | None = None) -> np.ndarray:
        res = self.params.encoder_resolution_um
        p = self.commanded(t)
        return np.round(p / res) * res if res > 0 else p

    def true_position(self, t: float | None = None) -> np.ndarray:
        with self._lock:
            t = self._now(t)
            seg = self._seg
            frac = seg.progress(t)
            p = seg.position(t) + self._err_from + (self._err_to - self._err_from) * frac
            tau = t - seg.t_end
            if tau > 0 and self._ring_amp > 0:
                decay = math.exp(-4.0 * tau / max(self.params.settle_s, 1e-6))
                p = p + seg.u * (self._ring_amp * decay * math.cos(2 * math.pi * self.params.ringing_hz * tau))
            return p

    def speed(self, t: float | None = None) -> float:
        with self._lock:
            return self._seg.s_v(self._now(t))[1]

    def is_moving(self, t: float | None = None) -> bool:
        with self._lock:
            return self._now(t) < self._seg.t_end

    def is_settled(self, t: float | None = None) -> bool:
        with self._lock:
            return self._now(t) >= self._seg.t_end + (self.params.settle_s if self._ring_amp > 0 else 0.0)

    @property
    def target(self) -> np.ndarray:
        with self._lock:
            return self._seg.end.copy()

    @property
    def motion_end_time(self) -> float:
        with self._lock:
            return self._seg.t_end

    @property
    def held(self) -> bool:
        return self._held_target is not None

    # ---- commands ------------------------------------------------------------------
    def check_travel(self, x: float, y: float) -> None:
        tr = self.params.travel
        if not tr.contains(x, y):
            raise TravelLimitError(
                f"Target X {x / 1000:.3f} mm, Y {y / 1000:.3f} mm is outside the table travel ({tr.describe()}).",
                hint="Choose a target inside the travel.")

    def move_to(self, x: float, y: float, speed_um_s: float | None = None) -> float:
        """Start a move from rest; returns its duration (s) without settle."""
        with self._lock:
            if self.alarm:
                raise StageAlarm(f"Table in alarm ({self.alarm}); unlock or home first.", hint="")
            self.check_travel(x, y)
            t = self.clock.now()
            if self.is_moving(t):
                raise StageError("The table is still moving; wait for it or stop it first.")
            start = self._seg.position(t)
            self._start_segment(start, np.array([x, y], float), t, speed_um_s, draw_error=True)
            self._held_target = None
            return self._seg.duration

    def _start_segment(self, start: np.ndarray, target: np.ndarray, t: float,
                       speed: float | None, draw_error: bool, v0: float = 0.0) -> None:
        P = self.params
        vmax = min(speed or P.max_speed_um_s, P.max_speed_um_s)
        d = target - start
        L = float(np.hypot(*d))
        u = d / L if L > 0 else np.array([1.0, 0.0])
        cur_err = self.true_position(t) - self._seg.position(t)
        self._err_from = cur_err
        if draw_error and L > 0:
            err = self._draw_error(target)
            moving_dirs = np.sign(d) * (np.abs(d) > 1e-9)
            self._last_dir = np.where(moving_dirs != 0, moving_dirs, self._last_dir)
            self._err_to = err - self._last_dir * P.backlash_um / 2
            self.moves += 1
        else:
            self._err_to = cur_err
        self._seg = Segment(start, u, L, t, v0, vmax, P.accel_um_s2)
        self._ring_amp = P.ringing_um * min(1.0, self._seg.vp / P.max_speed_um_s) if L > 0 else 0.0

    def _draw_error(self, target: np.ndarray | None = None) -> np.ndarray:
        """True minus commanded position after a move to target: a fresh random part and the
        repeatable lead-screw error at the target."""
        b = self.params.repeatability_um
        rand = np.clip(self._rng.normal(0.0, b / 2, 2), -b, b) if b > 0 else np.zeros(2)
        return rand + (self.lead_error(target) if target is not None else 0.0)

    def lead_error(self, p: np.ndarray) -> np.ndarray:
        """The repeatable error of the screws and guides at table position p (|e| <= accuracy per axis)."""
        A = self.params.accuracy_um
        if A <= 0:
            return np.zeros(2)
        lam = self.params.lead_error_period_um
        x, y = float(p[0]), float(p[1])
        ph = self._lead_phase
        k = 2 * np.pi / lam
        ex = 0.4 * np.sin(k * x + ph[0]) + 0.35 * np.sin(2.7 * k * x + ph[1]) + 0.25 * np.sin(0.8 * k * y + ph[2])
        ey = 0.4 * np.sin(k * y + ph[3]) + 0.35 * np.sin(2.7 * k * y + ph[4]) + 0.25 * np.sin(0.8 * k * x + ph[5])
        return A * np.array([ex, ey])

    def _brake(self, t: float) -> None:
        """Replace the current segment with braking to rest from the current state."""
        seg = self._seg
        s, v = seg.s_v(t)
        if v <= 0:
            if t < seg.t_end:  # the move has not started yet: nothing to brake, stay put
                err_now = self.true_position(t) - seg.position(t)
                self._err_from = self._err_to = err_now
                self._seg = Segment(seg.position(t), seg.u, 0.0, t, 0.0, 1.0, 1.0)
            return
        L = v * v / (2 * self.params.accel_um_s2)
        p = seg.position(t)
        err_now = self.true_position(t) - p
        new = Segment(p, seg.u, L, t, v, v, self.params.accel_um_s2)
        # freeze the error where it is so the true position stays continuous
        self._err_from = self._err_to = err_now
        self._seg = new

    def stop(self) -> None:
        """Halt: brake to rest at the rated deceleration; the rest of the move is dropped."""
        with self._lock:
            self._held_target = None
            t = self.clock.now()
            if self.is_moving(t):
                self._brake(t)

    def hold(self) -> None:
        """Feed hold: brake to rest but remember the target for resume()."""
        with self._lock:
            t = self.clock.now()
            if self.is_moving(t):
                self._held_target = self._seg.end.copy()
                self._held_speed = self._seg.vmax
                self._brake(t)

    def resume(self) -> None:
        with self._lock:
            if self._held_target is None:
                return
            target, speed = self._held_target, self._held_speed
            self._held_target = None
            t = max(self.clock.now(), self._seg.t_end)
            start = self._seg.position(t)
            self._start_segment(start, target, t, speed, draw_error=False)

    def abort(self, reason: str) -> None:
        """Stop dead (reset or fault during motion): the table stops where it is and the
        controller's notion of position is no longer trusted until re-homed or re-synced."""
        with self._lock:
            t = self.clock.now()
            p = self._seg.position(t)
            err = self.true_position(t) - p
            self._seg = Segment(p, self._seg.u, 0.0, t, 0.0, 1.0, 1.0)
            self._err_from = self._err_to = err
            self._ring_amp = 0.0
            self._held_target = None
            self.alarm = reason

    def unlock(self) -> None:
        with self._lock:
            self.alarm = None

    def home(self) -> float:
        """Drive to the home corner (max X, max Y) at homing speed; clears any alarm."""
        with self._lock:
            self.alarm = None
            tr = self.params.travel
            d = self.move_to(tr.x_max, tr.y_max, self.params.home_speed_um_s)
            # the home switch re-references the axes: only the repeatable screw error remains
            self._err_to = self.lead_error(np.array([tr.x_max, tr.y_max]))
            self.homed = True
            return d

    def wait_idle(self, settle: bool = True) -> None:
        """Sleep the clock until the move (and optionally settle) is over.

        Sleeps in short slices so that a stop() from another thread, which brings the end
        of the motion forward, ends the wait too."""
        while True:
            end = self.motion_end_time + (self.params.settle_s if settle and self._ring_amp > 0 else 0.0)
            dt = end - self.clock.now()
            if dt <= 0:
                return
            self.clock.sleep(min(dt, WAIT_SLICE_S))
