"""The simulated stage plugin: the Stage interface straight on the simulated table.

(The GRBL driver talking to the simulated GRBL controller is the other way to reach the
same table; this one has no serial layer.)
"""

from __future__ import annotations

import numpy as np

from ..errors import DeviceTimeout, StageAlarm, StageStopped
from ..stage import Stage, StageState, StageStatus, Travel
from .clock import RealClock
from .station import SimStation, shared_station
from .table import WAIT_SLICE_S


class SimStage(Stage):
    def __init__(self, station: SimStation | None = None, preset: str = "default", seed: int = 0):
        self._station = station
        self._preset, self._seed = preset, seed
        self._connected = False
        self._jogging = False
        self._stops = self._jog_cancels = 0      # see Stage.halt_marks
        self.name = "simulated table"

    def _check_asked(self, jog: bool) -> None:
        """A command asked for before a stop (or, for a jog, a jog cancel) is dropped."""
        m = self.asked_marks()
        if m[0] != self._stops or (jog and m[1] != self._jog_cancels):
            raise StageStopped("The motion was stopped before it started.")

    @property
    def station(self) -> SimStation:
        if self._station is None:
            self._station = shared_station(self._preset, self._seed)
        return self._station

    @property
    def table(self):
        return self.station.table

    def connect(self) -> None:
        self._connected = True

    def close(self) -> None:
        if self._connected:
            self.table.stop()
        self._connected = False

    @property
    def travel(self) -> Travel:
        return self.table.params.travel

    def status(self) -> StageStatus:
        tb = self.table
        t = tb.clock.now()
        x, y = tb.encoder(t)
        if not self._connected:
            state = StageState.DISCONNECTED
        elif tb.alarm:
            state = StageState.ALARM
        elif tb.is_moving():
            state = StageState.JOG if self._jogging else StageState.MOVING
        elif tb.held:
            state = StageState.HOLD
        else:
            self._jogging = False
            state = StageState.IDLE
        # on wall time the moment of the reading is known exactly (a thread held up between the
        # reading and its reply would otherwise misplace it); a virtual clock's is no host time
        at = t if isinstance(tb.clock, RealClock) else None
        return StageStatus(state, float(x), float(y), float(tb.speed(t)), tb.alarm or "", at=at)

    def _check_alarm(self):
        if self.table.alarm:
            raise StageAlarm(f"The table is in alarm ({self.table.alarm}).", hint="Unlock or home it first.")

    def home(self) -> None:
        self._check_asked(jog=False)
        self.table.home()
        self.wait_idle()

    def unlock(self) -> None:
        self.table.unlock()

    def move_to(self, x_um: float, y_um: float, speed_um_s: float | None = None, wait: bool = True) -> None:
        self._check_alarm()
        self.check_travel(x_um, y_um)
        self._check_asked(jog=False)
        if self.table.is_moving():
            self.wait_idle()
            self._check_asked(jog=False)     # a STOP while it waited for the motion before
        self._jogging = False
        self.table.move_to(x_um, y_um, speed_um_s)
        if wait:
            self.wait_idle()

    def jog(self, dx_um: float, dy_um: float, speed_um_s: float) -> None:
        self._check_alarm()
        self._check_asked(jog=True)
        x, y = self.table.encoder()
        tr = self.travel
        # a jog stops at the travel limit rather than being refused (as GRBL's soft-limit jog does)
        tx = float(np.clip(x + dx_um, tr.x_min, tr.x_max))
        ty = float(np.clip(y + dy_um, tr.y_min, tr.y_max))
        if self.table.is_moving():
            self.table.stop()
            self.table.wait_idle(settle=False)
            self._check_asked(jog=True)
        self._jogging = True
        self.table.move_to(tx, ty, speed_um_s)

    def jog_cancel(self) -> None:
        self._jog_cancels += 1
        self.table.stop()

    def stop(self) -> None:
        self._stops += 1
        self.table.stop()

    def feed_hold(self) -> None:
        self.table.hold()

    def resume(self) -> None:
        self.table.resume()

    def wait_idle(self, timeout_s: float | None = None) -> None:
        """Return when the motion has ended, as a controller reports Idle; the table may still
        ring for its settle time (the station waits that out before it grabs)."""
        tb = self.table
        clock = tb.clock
        t_end = None if timeout_s is None else clock.now() + timeout_s
        while tb.is_moving():
            now = clock.now()
            if t_end is not None and now >= t_end:
                raise DeviceTimeout(f"The table did not stop within {timeout_s:.1f} s.")
            step = min(max(tb.motion_end_time - now, 1e-4), WAIT_SLICE_S)
            if t_end is not None:
                step = min(step, max(t_end - now, 1e-4))
            clock.sleep(step)
