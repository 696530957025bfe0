"""Runs a Stage off the caller's thread: one worker for commands, one poller for status.

Moves, homing and jogs queue on the worker, so a window never waits for the table.
``stop_now`` and ``jog_cancel`` skip the queue: they drop what is waiting and reach the
stage at once from the caller's thread, because a STOP that waits its turn is no STOP.
Callbacks run on the worker or poller thread; a GUI adapter forwards them as signals.
"""

from __future__ import annotations

import queue
import threading
import time
from typing import Any, Callable

from .errors import DeviceDisconnected, DeviceError
from .position_track import PositionTrack
from .stage import Stage, StageState, StageStatus

POLL_INTERVAL_S = 0.1   # 10 Hz readout
AFTER_STOP_S = 0.03     # a readout this soon after a stop: the table has braked, the view learns it
_MOVING = {StageState.MOVING, StageState.JOG, StageState.HOMING, StageState.HOLD}


class StageController:
    def __init__(self, stage: Stage,
                 on_status: Callable[[StageStatus], None] | None = None,
                 on_error: Callable[[str], None] | None = None,
                 on_busy: Callable[[bool, str], None] | None = None):
        self.stage = stage
        self.on_status = on_status or (lambda s: None)
        self.on_error = on_error or (lambda m: None)
        self.on_busy = on_busy or (lambda b, what: None)
        self._q: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._generation = 0        # bumped by stop_now: queued work from before is dropped
        self._lock = threading.Lock()
        self._worker = threading.Thread(target=self._work, name="stage-worker", daemon=True)
        self._poller = threading.Thread(target=self._poll, name="stage-poller", daemon=True)
        self.last_status: StageStatus | None = None
        self.track = PositionTrack()   # the readouts with their times: where was the table when?
        self._soon = threading.Event()  # set by a stop: read the table again shortly, not in turn
        self.last_error: str | None = None
        self._started = False

    def start(self) -> None:
        if not self._started:
            self._started = True
            self._worker.start()
            self._poller.start()

    # ---- queued commands ----------------------------------------------------------------
    def submit(self, what: str, fn: Callable[..., Any], *args, **kw) -> None:
        with self._lock:
            gen = self._generation
        # asked for now: a STOP from now on drops it, even once it has left the queue
        self._q.put((gen, self.stage.halt_marks(), self._gone(), what, fn, args, kw))

    def _gone(self) -> bool:
        """The poller has seen the controller go (its loss is told by whoever shows the status)."""
        last = self.last_status
        return last is not None and last.state is StageState.DISCONNECTED

    def move_to(self, x_um: float, y_um: float, speed_um_s: float | None = None) -> None:
        self.stage.check_travel(x_um, y_um)   # refused here, before anything is queued or sent
        self.submit(f"move to X {x_um / 1000:.3f} mm, Y {y_um / 1000:.3f} mm",
                    self.stage.move_to, x_um, y_um, speed_um_s)

    def jog(self, dx_um: float, dy_um: float, speed_um_s: float) -> None:
        self.submit("jog", self.stage.jog, dx_um, dy_um, speed_um_s)

    def home(self) -> None:
        self.submit("homing", self.stage.home)

    def unlock(self) -> None:
        self.submit("unlock", self.stage.unlock)

    REAL_TIME = ("feed_hold", "resume")   # the controller acts on these at once, mid-move

    def call(self, what: str, name: str) -> None:
        """An optional stage method (hold, resume, reset) if the stage has it: hold and resume
        go at once (queued behind a move they would arrive after it), the others in turn."""
        fn = getattr(self.stage, name, None)
        if fn is None:
            self.on_error(f"This stage cannot {what}.")
            return
        if name in self.REAL_TIME:
            self._direct(what, fn)
        else:
            self.submit(what, fn)

    # ---- immediate ------------------------------------------------------------------------
    def _drop_queued(self) -> None:
        with self._lock:
            self._generation += 1
        try:
            while True:
                self._q.get_nowait()
        except queue.Empty:
            pass

    def stop_now(self) -> None:
        """Halt the table at once and forget every queued command."""
        self._halt("stop", self.stage.stop)

    def jog_cancel(self) -> None:
        """End a jog now (a held key was released)."""
        self._halt("jog cancel", self.stage.jog_cancel)

    def _halt(self, what: str, fn: Callable[[], Any]) -> None:
        self._drop_queued()
        self.track.stopping(time.monotonic())
        self._direct(what, fn)
        self._soon.set()             # where it came to rest: read soon, not at the next poll

    def _direct(self, what: str, fn: Callable[[], Any]) -> None:
        try:
            fn()
        except DeviceError as exc:
            self._report(f"{what}: {exc}")
        except Exception as exc:  # a driver fault must reach the operator, not kill the caller
            self._report(f"{what} failed: {type(exc).__name__}: {exc}")

    # ---- threads ----------------------------------------------------------------------------
    def _report(self, msg: str) -> None:
        self.last_error = msg
        self.on_error(msg)

    def _work(self) -> None:
        while not self._stop.is_set():
            try:
                gen, marks, gone_when_asked, what, fn, args, kw = self._q.get(timeout=0.1)
            except queue.Empty:
                continue
            if gen != self._generation:
                continue
            self.on_busy(True, what)
            try:
                with self.stage.asked_at(marks):
                    fn(*args, **kw)
            except DeviceDisconnected as exc:
                # asked of a controller already seen gone: told, the operator pressed something. One
                # that went away under it is told once, with the status that shows it gone
                if gone_when_asked:
                    self._report(f"{what.capitalize()}: {exc}")
            except DeviceError as exc:
                # cut short by STOP (or a released jog key) on purpose: that is no fault to report
                if gen == self._generation:
                    self._report(f"{what.capitalize()}: {exc}")
            except Exception as exc:
                self._report(f"{what.capitalize()} failed: {type(exc).__name__}: {exc}")
            finally:
                self.on_busy(False, what)

    def _poll(self) -> None:
        while not self._stop.is_set():
            st = None
            try:
                t0 = time.monotonic()
                st = self.stage.status()
                # the reply describes some moment of the round trip, its middle, unless the
                # stage knows when it read the position (a report shared with other readers)
                at = st.at if st.at is not None else 0.5 * (t0 + time.monotonic())
                self.track.add(at, st.x_um, st.y_um, st.state in _MOVING)
                self.last_status = st
                self.on_status(st)
            except Exception as exc:  # keep polling: a transient fault must not end the readout
                self._report(f"Status: {exc}")
                self._stop.wait(1.0)
            wait = POLL_INTERVAL_S
            age = None if st is None or st.at is None else time.monotonic() - st.at
            if age is not None and age < POLL_INTERVAL_S:
                # the next readout a period after the moment this one describes: a report
                # shared with other readers may be most of a period old already (an older one,
                # the last before a homing that answers nothing, does not hurry the next)
                wait = max(0.02, POLL_INTERVAL_S - age)
            if self._soon.wait(wait):
                self._soon.clear()
                self._stop.wait(AFTER_STOP_S)

    def shutdown(self, timeout_s: float = 2.0) -> bool:
        """Stop the table, end both threads; True if they ended within the timeout. A controller
        already gone has no table to stop (and its loss was told when it went)."""
        if not self._gone():   # from the poller's last readout: asking the controller would delay the halt
            self.stop_now()
        self._stop.set()
        self._soon.set()
        ok = True
        for th in (self._worker, self._poller):
            if th.is_alive():
                th.join(timeout_s / 2)
                ok = ok and not th.is_alive()
        return ok
