"""The serial link to a GRBL controller: one reader thread sorts every line, commands are
sent one at a time and wait for their own ``ok``/``error:N``, and one ``?`` is outstanding
at most. Reports are shared: a caller content with a recent one gets it without a query of
its own, so the GUI's readout, the driver's poller and a move's wait together keep GRBL's
query rate near 10 Hz. No Qt; usable from a plain script."""

from __future__ import annotations

import collections
import errno
import logging
import threading
import time
from dataclasses import replace
from typing import Callable

from ..errors import DeviceDisconnected, DeviceTimeout, StageError
from .codes import CRITICAL_ALARMS
from .protocol import (STATUS_QUERY, Alarm, Banner, Error, Feedback, GrblAlarm, GrblError,
                       GrblProtocolError, LineSplitter, Ok, Reply, Setting, Status, parse_line)

log = logging.getLogger(__name__)


def _why_gone(exc: BaseException) -> str:
    """Why reading the port failed, in words: pyserial's own for an unplugged device is a guess
    with a question mark ("... returned no data (device disconnected or multiple access on port?)")."""
    text = str(exc)
    if "returned no data" in text or getattr(exc, "errno", None) in (errno.EIO, errno.ENXIO, errno.ENODEV):
        return "the device is gone (unplugged, switched off, or closed by its other end)"
    return text.rstrip(".")


class _Pending:
    def __init__(self, line: str, want_kind: str | None):
        self.line = line
        self.want_kind = want_kind      # acks before this feedback kind are stray (sync handshake)
        self.seen_kind = want_kind is None
        self.result: Reply | Exception | None = None
        self.lines: list[Reply] = []


class GrblLink:
    def __init__(self, ser, *, reply_timeout_s: float = 1.0, name: str = ""):
        self.ser = ser
        self.name = name or getattr(ser, "port", "") or "serial port"
        self.reply_timeout_s = reply_timeout_s
        self._cv = threading.Condition()
        self._wlock = threading.Lock()
        self._cmd_lock = threading.Lock()
        self._pending: _Pending | None = None
        self._running = False
        self._thread: threading.Thread | None = None
        self._splitter = LineSplitter()
        # what the reader has seen (guarded by _cv)
        self.dead: DeviceDisconnected | None = None
        self.banner_seq = 0
        self.banner: str | None = None
        self.alarm_seq = 0
        self.alarm_code: int | None = None
        self.critical = False           # after ALARM:1/2: nothing is answered until a reset
        self.status: Status | None = None
        self.status_seq = 0
        self.wco: tuple[float, ...] | None = None
        self.stray_acks = 0
        self.bad_lines = 0
        self.messages: collections.deque[str] = collections.deque(maxlen=20)
        self._q_sent_at: float | None = None  # real time of the outstanding '?'
        self.asked_at: float | None = None    # real time the newest '?' went out
        self.status_asked_at: float | None = None  # ... the '?' that self.status answers (None: reuse it never)
        self._changed_at = -float("inf")      # real time of the last bytes other than '?' (a command, a stop)

    # ---- lifetime ----------------------------------------------------------------------
    def start(self) -> None:
        self._running = True
        self._thread = threading.Thread(target=self._read_loop, name=f"grbl-reader {self.name}", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._running = False
        try:
            if hasattr(self.ser, "cancel_read"):
                self.ser.cancel_read()
        except Exception:  # the port may already be gone; closing must not fail
            pass
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        try:
            self.ser.close()
        except Exception:
            pass
        with self._cv:
            if self.dead is None:
                self.dead = DeviceDisconnected(f"The link to {self.name} is closed.")
            self._fail_pending(self.dead)
            self._cv.notify_all()

    # ---- reader ----------------------------------------------------------------------------
    def _read_loop(self) -> None:
        while self._running:
            try:
                data = self.ser.read(max(1, self.ser.in_waiting))
            except Exception as exc:  # pyserial raises SerialException/OSError/TypeError when unplugged
                if self._running:
                    self._die(f"The controller on {self.name} went away: {_why_gone(exc)}.")
                return
            if data:
                for raw in self._splitter.feed(data):
                    try:
                        reply = parse_line(raw)
                    except GrblProtocolError as exc:
                        self.bad_lines += 1
                        log.debug("dropped a malformed line: %s", exc)
                        continue
                    self._dispatch(reply)

    def _die(self, msg: str) -> None:
        """The link is lost for good: every caller from now on gets msg (a DeviceDisconnected)."""
        with self._cv:
            self.dead = DeviceDisconnected(msg, hint="Check the cable, then connect again.")
            self._fail_pending(self.dead)
            self._cv.notify_all()

    def _fail_pending(self, exc: Exception) -> None:
        p = self._pending
        if p is not None and p.result is None:
            p.result = exc

    def _dispatch(self, r: Reply) -> None:
        with self._cv:
            p = self._pending
            if isinstance(r, (Ok, Error)):
                if p is not None and p.result is None and p.seen_kind:
                    p.result = r
                else:
                    self.stray_acks += 1
            elif isinstance(r, Status):
                now = time.monotonic()
                self.status = replace(r, at=now if self._q_sent_at is None else 0.5 * (self._q_sent_at + now))
                self.status_seq += 1
                if r.wco is not None:
                    self.wco = r.wco
                self.status_asked_at = self._q_sent_at     # None for a report nobody asked for
                self._q_sent_at = None
            elif isinstance(r, Alarm):
                self.status_asked_at = None                # the state it showed is over
                self.alarm_seq += 1
                self.alarm_code = r.code
                self.critical = self.critical or r.code in CRITICAL_ALARMS
                self._fail_pending(GrblAlarm(r.code, f"While running {p.line!r}" if p else ""))
            elif isinstance(r, Banner):
                self.banner_seq += 1
                self.banner = r.raw
                self.critical = False
                self.wco = None
                self._q_sent_at = None
                self.status_asked_at = None
                self._fail_pending(StageError(f"The controller was reset while running {p.line!r}." if p else ""))
            elif isinstance(r, (Feedback, Setting)):
                if isinstance(r, Feedback) and r.kind == "MSG":
                    self.messages.append(r.text)
                    if r.text.startswith("Reset to continue"):
                        self.critical = True
                if p is not None and p.result is None:
                    p.lines.append(r)
                    if isinstance(r, Feedback) and r.kind == p.want_kind:
                        p.seen_kind = True
            self._cv.notify_all()

    # ---- writing ---------------------------------------------------------------------------
    def write(self, data: bytes) -> None:
        self._write(data, changes=data != STATUS_QUERY)

    def _write(self, data: bytes, changes: bool) -> None:
        if self.dead is not None:
            raise self.dead
        try:
            with self._wlock:
                self.ser.write(data)
                if changes:
                    # anything else may change the state: no report of a '?' sent before it
                    # is written (it may come first on the wire) is reused
                    with self._cv:
                        self._changed_at = time.monotonic()
        except Exception as exc:
            self._die(f"Writing to {self.name} failed: {exc}")
            raise self.dead from exc

    # ---- waiting ---------------------------------------------------------------------------
    def wait_for(self, pred: Callable[[], bool], timeout_s: float, clock=None, step_s: float = 0.1) -> bool:
        """Wait until pred() (checked under the lock) or the link dies (raises). Without a clock
        the timeout is real time; with one it is the clock's time, and the clock is slept in
        steps so simulated motion advances while we wait."""
        if clock is None:
            with self._cv:
                ok = self._cv.wait_for(lambda: pred() or self.dead is not None, timeout_s)
                if self.dead is not None and not pred():
                    raise self.dead
                return bool(ok)
        deadline = clock.now() + timeout_s
        real_deadline = time.monotonic() + timeout_s + 60.0  # a clock that stands still still ends
        while True:
            with self._cv:
                if self._cv.wait_for(lambda: pred() or self.dead is not None, 0.002):
                    if self.dead is not None and not pred():
                        raise self.dead
                    return True
            if clock.now() >= deadline or time.monotonic() > real_deadline:
                return False
            clock.sleep(step_s)

    def command(self, line: str, *, timeout_s: float | None = None, clock=None,
                want_kind: str | None = None, continues: bool = False) -> list[Reply]:
        """Send one line and wait for its ack; returns the push lines that came with it.
        continues: the line carries on a motion under way (the next step of a held-key jog),
        so the reports from before it still describe the state (Jog), and stay usable.
        Raises GrblError (error:N), GrblAlarm, DeviceTimeout, DeviceDisconnected."""
        timeout_s = self.reply_timeout_s if timeout_s is None else timeout_s
        with self._cmd_lock:
            p = _Pending(line, want_kind)
            with self._cv:
                if self.dead is not None:
                    raise self.dead
                self._pending = p
            try:
                self._write(line.encode("ascii") + b"\n", changes=not continues)
                done = self.wait_for(lambda: p.result is not None, timeout_s, clock)
            finally:
                with self._cv:
                    self._pending = None
                    if not continues:
                        # a '?' that trailed the line on the wire is answered before the line is
                        # parsed (real-time bytes come first): no report from before the ack
                        self._changed_at = time.monotonic()
            if not done:
                raise DeviceTimeout(f"The controller on {self.name} did not acknowledge {line!r} "
                                    f"within {timeout_s:.1f} s.", hint="Check the connection.")
            if isinstance(p.result, Exception):
                raise p.result
            if isinstance(p.result, Error):
                raise GrblError(p.result.code, line)
            return p.lines

    def sync(self, timeout_s: float | None = None) -> None:
        """Re-align the ack stream: '$G' answers '[GC:...]' then 'ok'; every ack before the
        '[GC:' line belongs to something older (a stray ok after a reset, a late ack)."""
        self.command("$G", timeout_s=timeout_s, want_kind="GC")

    def poke_status(self) -> int:
        """Send '?' unless one is outstanding; returns the status sequence number to wait past."""
        with self._cv:
            seq = self.status_seq
            now = time.monotonic()
            send = self._q_sent_at is None or now - self._q_sent_at > self.reply_timeout_s
            if send:
                self._q_sent_at = self.asked_at = now
        if send:
            self.write(STATUS_QUERY)
        return seq

    def request_status(self, timeout_s: float | None = None, max_age_s: float = 0.0,
                       newer_than: int | None = None) -> Status | None:
        """A status report, or None if an alarm or reset came first (or none came).

        Fresh by default: the report of a '?' sent after this call. Either relaxes that, for
        reports whose '?' went out after the last command or real-time byte (a move sent since
        makes every earlier report stale): max_age_s, the newest report will do if its '?' went
        out at most this long ago; newer_than, a status_seq: any report after it will do,
        whoever asked for it (a wait that polls)."""
        timeout_s = self.reply_timeout_s if timeout_s is None else timeout_s
        alarms, banners = self.alarm_seq, self.banner_seq
        shared = max_age_s > 0 or newer_than is not None
        with self._cv:
            since = self._changed_at if max_age_s <= 0 else max(time.monotonic() - max_age_s, self._changed_at)

            def usable() -> bool:     # under the lock
                return (shared and self.status_asked_at is not None and self.status_asked_at >= since
                        and (newer_than is None or self.status_seq > newer_than))

            if usable():
                return self.status
            seq = self.status_seq
            out = self._q_sent_at
        if out is not None:  # a '?' is out: its report may do; if not, it must be answered first
            self.wait_for(lambda: self.status_seq > seq or self._q_sent_at is None
                          or self.alarm_seq != alarms or self.banner_seq != banners, timeout_s)
            with self._cv:
                if usable():
                    return self.status
        seq = self.poke_status()
        self.wait_for(lambda: self.status_seq > seq or self.alarm_seq != alarms or self.banner_seq != banners,
                      timeout_s)
        with self._cv:
            if self.status_seq > seq:
                return self.status
            if self._q_sent_at is not None and time.monotonic() - self._q_sent_at >= timeout_s:
                self._q_sent_at = None  # the query or its report was lost: allow a new one
            return None

    def wait_banner(self, seq: int, timeout_s: float) -> bool:
        return self.wait_for(lambda: self.banner_seq > seq, timeout_s)
