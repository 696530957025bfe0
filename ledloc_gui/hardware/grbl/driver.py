"""GrblStage: the Stage interface on a GRBL 1.1 (or grblHAL) motion controller over serial.

Table coordinates are µm in [x_min, x_max]; GRBL machine space is mm and negative after
homing (home = the max corner = MPos 0): x_um = x_max + 1000 * MPos_x. Moves are sent in
machine coordinates (G53) with 3 decimals and count as done when the controller is Idle with
the reported position within tolerance of the target (the coarse move by encoder).

Waits on motion use the clock (a simulated port hands us its station's clock, so motion in
tests takes no real time); waits on replies are real time and short.
"""

from __future__ import annotations

import errno
import math
import os
import re
import socket
import threading
import time
from urllib.parse import urlsplit

import serial

from ..errors import DeviceDisconnected, DeviceNotFound, DeviceTimeout, StageAlarm, StageError, StageStopped
from ..sim.clock import Clock, RealClock
from ..stage import Stage, StageState, StageStatus, Travel, move_time
from .codes import POSITION_LOST_ALARMS
from .jogging import JoggingMixin
from .link import GrblLink
from .protocol import CYCLE_START, FEED_HOLD, SOFT_RESET, Feedback, GrblAlarm, Setting, Status, mm

# grblHAL's Tool (an M6 manual tool change) holds the program until cycle start, as a feed hold
# does: Resume (~) goes on, nothing new is run meanwhile
_STATES = {"Idle": StageState.IDLE, "Run": StageState.MOVING, "Jog": StageState.JOG, "Hold": StageState.HOLD,
           "Door": StageState.HOLD, "Tool": StageState.HOLD, "Home": StageState.HOMING,
           "Alarm": StageState.ALARM, "Check": StageState.IDLE, "Sleep": StageState.ALARM}
_PAUSED = ("Hold", "Tool")   # motion suspended by the operator or the controller, not failed
# what a move asked for while a program is held is told (and nothing is sent)
_HELD = {"Hold": ("The controller is in feed hold.", "Press Resume to go on, or STOP."),
         "Tool": ("The controller waits for a manual tool change (M6).",
                  "Finish the tool change on the controller and Resume (cycle start) first.")}
DEFAULT_URL = "simgrbl://"
MISSED_REPORTS = 3      # status queries in a row without a report: the controller is gone quiet


def _register_url_handlers() -> None:
    pkg = "ledloc_gui.hardware.sim"  # provides simgrbl:// (imported by pyserial only when used)
    if pkg not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(pkg)


_BUSY = "it is busy: another program holds it"
# EAGAIN/EWOULDBLOCK: pyserial's exclusive open found the port's lock taken by another open
_OPEN_ERRORS = {errno.ENOENT: "there is no such device", errno.EACCES: "permission denied (on Linux the user "
                "must be in the dialout group)", errno.EBUSY: _BUSY, errno.EAGAIN: _BUSY, errno.EWOULDBLOCK: _BUSY,
                errno.ENOTTY: "it is not a serial port (a file, or a device that takes no serial settings)"}


def _open_port(url: str, **kw):
    """A serial device is opened for this program alone (pyserial's exclusive access, POSIX
    only), so a second program is told the port is busy instead of resetting the controller
    under the first one and reading its replies. URL handlers (simgrbl://, socket://, loop://)
    are not devices: they are opened as they are."""
    if os.name == "posix" and "://" not in url:
        try:
            return serial.serial_for_url(url, exclusive=True, **kw)
        except TypeError:   # a port class without the exclusive option
            pass
    return serial.serial_for_url(url, **kw)


# a network address's failures, which pyserial passes on only inside its message
_CONNECT_ERRORS = {errno.ECONNREFUSED: "the connection was refused (nothing listens at that address and port)",
                   errno.ETIMEDOUT: "no answer from that address", errno.EHOSTUNREACH: "that address cannot be reached",
                   errno.ENETUNREACH: "that network cannot be reached",
                   socket.EAI_NONAME: "there is no host of that name",
                   socket.EAI_AGAIN: "the host name could not be looked up (no name server answers)"}
NETWORK_SCHEMES = ("socket", "rfc2217")


def _network_scheme(url: str) -> str | None:
    """socket or rfc2217 for a network address (any case, as pyserial takes it), else None."""
    scheme = url.split("://", 1)[0].lower() if "://" in url else ""
    return scheme if scheme in NETWORK_SCHEMES else None


def _network_url_problem(url: str) -> str | None:
    """What is wrong with a socket:// or rfc2217:// address, in words, before pyserial's parser
    says it in its own terms (it splits them as urlsplit does, [::1] included); None when it
    has a host and a TCP port, or is no network address."""
    scheme = _network_scheme(url)
    if scheme is None:
        return None
    try:
        p = urlsplit(url)
        ok = bool(p.hostname and p.port)
    except ValueError:          # a port that is no number, or out of range
        ok = False
    return None if ok else f"a network address is {scheme}://HOST:PORT, with a TCP port from 1 to 65535"


def _why_not_open(exc: BaseException) -> str:
    """pyserial's own text repeats the port and the errno twice; the cause, once, in words."""
    code = getattr(exc, "errno", None)
    if code in _OPEN_ERRORS:
        return _OPEN_ERRORS[code]
    # "Could not configure port: (25, 'Inappropriate ioctl for device')": the errno of the
    # terminal settings, inside the text
    m = re.search(r"\((\d+), '", str(exc))
    if code is None and m and int(m.group(1)) in _OPEN_ERRORS:
        return _OPEN_ERRORS[int(m.group(1))]
    m = re.search(r"\[Errno (-?\d+)\] (.*)$", str(exc))
    if code is None and m:                    # a network address: the errno is in the text
        return _CONNECT_ERRORS.get(int(m.group(1)), m.group(2)).rstrip(".")
    return str(getattr(exc, "strerror", None) or exc).rstrip(".")


class GrblStage(JoggingMixin, Stage):
    def __init__(self, port: str | None = None, baud: int = 115200, *, clock: Clock | None = None,
                 travel: Travel | None = None, tolerance_um: float = 3.0, reply_timeout_s: float = 1.0,
                 banner_timeout_s: float = 1.0, poll_hz: float = 5.0, poll_interval_s: float = 0.1,
                 timeout_margin_s: float = 2.0):
        self.port = port or DEFAULT_URL
        self.baud = int(baud)
        self.name = f"GRBL on {self.port}"
        self._clock_opt = clock
        self.clock: Clock = clock or RealClock()
        self._travel_opt = travel
        self._travel = travel or Travel()
        self.tolerance_um = tolerance_um
        self.reply_timeout_s = reply_timeout_s
        self.banner_timeout_s = banner_timeout_s
        self.poll_hz = poll_hz
        self.poll_interval_s = poll_interval_s
        self.timeout_margin_s = timeout_margin_s
        self.settings: dict[int, float] = {}
        self.link: GrblLink | None = None
        self._target: tuple[float, float] | None = None
        self._budget_s = 0.0
        self._jog_end: tuple[float, float] | None = None
        self._jog_lock = threading.Lock()
        # a stop counts itself under the motion lock, which a motion command holds from the
        # last check to its ack: a command either sees the stop and is dropped, or is sent
        # and acknowledged before the stop looks at what to halt (GRBL ignores a jog cancel
        # that comes before its jog, and a stop that sees Idle would leave a move just sent)
        self._motion_lock = threading.Lock()
        self._stops = 0
        self._jog_cancels = 0        # released jog keys: they drop a jog not yet sent, not a move
        self._homing = False
        # why the reported position is not to be trusted (e.g. "ALARM:3"), from an unlock after
        # an alarm that loses it until the next successful homing; None: it is trusted
        self.position_doubt: str | None = None
        self._seen = (0, 0)          # (banner_seq, alarm_seq) already re-synced
        self._needs_sync = False
        self._poller: threading.Thread | None = None
        self._stop_poll = threading.Event()
        self._cont: tuple[threading.Thread, threading.Event] | None = None
        self._cont_error: Exception | None = None

    # ---- connection --------------------------------------------------------------------------
    @property
    def travel(self) -> Travel:
        return self._travel

    def connect(self) -> None:
        if self.link is not None:
            if self.link.dead is None:
                return
            self.close()  # reconnect after a disconnect: a fresh link and poller
        _register_url_handlers()
        network = _network_scheme(self.port) is not None
        try:
            bad = _network_url_problem(self.port)
            if bad:
                raise ValueError(bad)
            ser = _open_port(self.port, baudrate=self.baud, timeout=0.05, write_timeout=2.0)
        except (serial.SerialException, ValueError, OSError) as exc:
            if network:
                raise DeviceNotFound(f"Cannot connect to {self.port!r}: {_why_not_open(exc)}.",
                                     hint="Check the address and that the controller's network bridge is on.") from None
            raise DeviceNotFound(f"Cannot open the serial port {self.port!r}: {_why_not_open(exc)}.",
                                 hint="Check the port name (e.g. /dev/ttyUSB0, COM3) and that no other program holds it.") from None
        self.clock = self._clock_opt or getattr(ser, "clock", None) or RealClock()
        link = self.link = GrblLink(ser, reply_timeout_s=self.reply_timeout_s, name=self.port)
        link.start()
        try:
            if not link.wait_banner(0, self.banner_timeout_s) and not self._answers_status(link):
                # neither a start-up message nor a status report: a board that answers nothing
                # until it is reset (ALARM:1/2), or no GRBL at all
                link.write(SOFT_RESET)
                if not link.wait_banner(0, self.banner_timeout_s):
                    raise DeviceNotFound(f"No GRBL controller answered on {self.port!r}: no start-up message, "
                                         f"not even after a soft reset.", hint="Check the port and the baud rate.")
            self._resync(load_settings=True)
        except BaseException:
            link.close()
            self.link = None
            raise
        if self.poll_hz > 0:
            self._stop_poll.clear()
            self._poller = threading.Thread(target=self._poll_loop, name=f"grbl-poll {self.port}", daemon=True)
            self._poller.start()

    @staticmethod
    def _answers_status(link: GrblLink) -> bool:
        """No start-up message on open: grblHAL and native-USB boards do not restart when the
        port opens, and may be running a move. A status report ('?' is answered at any time,
        commands.md) shows GRBL is there; it is not reset, as a reset in motion raises ALARM:3
        and loses the position."""
        st = link.request_status()
        return st is not None or link.banner_seq > 0

    def close(self) -> None:
        self._stop_continuous(cancel=False)
        self._stop_poll.set()
        if self._poller is not None:
            self._poller.join(timeout=1.0)
            self._poller = None
        if self.link is not None:
            self.link.close()
            self.link = None

    def _poll_loop(self) -> None:
        """Keep the status fresh at poll_hz (real time), one '?' outstanding at most, and none
        while someone else (the GUI's readout, a move's wait) asked within the period."""
        period = 1.0 / self.poll_hz
        while not self._stop_poll.wait(period):
            link = self.link
            if link is None or link.dead is not None:
                return
            asked = link.asked_at
            if asked is not None and time.monotonic() - asked < 0.9 * period:
                continue
            if not self._homing and not link.critical:
                try:
                    link.poke_status()
                except DeviceDisconnected:
                    return

    def _live(self) -> GrblLink:
        if self.link is None:
            raise DeviceDisconnected(f"The controller on {self.port!r} is not connected.", hint="Connect first.")
        if self.link.dead is not None:
            raise self.link.dead
        return self.link

    # ---- settings and re-sync -------------------------------------------------------------------
    def _resync(self, load_settings: bool = False) -> None:
        """After a reset, an alarm or a lost ack: realign the ack stream, read the settings if
        asked, and read the position back before anything moves."""
        link = self._live()
        self._seen = (link.banner_seq, link.alarm_seq)
        self._target = self._jog_end = None
        if link.critical:
            return  # it answers nothing until reset; moves are refused meanwhile
        link.sync()
        self._needs_sync = False
        if load_settings or not self.settings:
            try:
                self._load_settings()
            except StageError:
                pass  # e.g. error:8 while a move runs; defaults stay until the next re-sync
        self._fresh()

    def _load_settings(self) -> None:
        got: dict[int, float] = {}
        for r in self._live().command("$$"):
            if isinstance(r, Setting) and r.key.isdigit():
                try:
                    got[int(r.key)] = float(r.value)
                except ValueError:
                    continue
        self.settings = got
        if self._travel_opt is None and got.get(130, 0) > 0 and got.get(131, 0) > 0:
            self._travel = Travel(0.0, got[130] * 1000.0, 0.0, got[131] * 1000.0)

    def _setting(self, key: int, default: float) -> float:
        v = self.settings.get(key, default)
        return v if v > 0 else default

    @property
    def _inch(self) -> float:
        return 25.4 if self.settings.get(13) == 1 else 1.0

    # ---- status ---------------------------------------------------------------------------------
    def _fresh(self, max_age_s: float = 0.0) -> Status:
        """A status report, of a '?' sent now (or within max_age_s, and after the last command)."""
        link = self._live()
        for _ in range(3):
            st = link.request_status(max_age_s=max_age_s)
            if st is not None:
                return st
            if link.critical:
                break
        if link.critical:
            raise GrblAlarm(link.alarm_code or 1, "The controller is locked")
        raise DeviceTimeout(f"The controller on {self.port!r} did not answer a status query.",
                            hint="Check the connection.")

    def _xy(self, st: Status) -> tuple[float, float]:
        m = st.machine_position(self.link.wco if self.link else None)
        if m is None or len(m) < 2:
            raise StageError("The status report carries no position.")
        k = self._inch * 1000.0
        return self._travel.x_max + m[0] * k, self._travel.y_max + m[1] * k

    def _alarm_message(self) -> str:
        code = self.link.alarm_code if self.link else None
        # a board found in alarm (its start-up lock, or an alarm raised before this connection)
        # does not say why: GRBL 1.1 reports the code once, when it happens
        return f"ALARM:{code}" if code is not None else "cause not known to this connection"

    @property
    def position_warning(self) -> str:
        """The words for a doubtful position ('' when it is trusted)."""
        if self.position_doubt is None:
            return ""
        return f"the position may be lost ({self.position_doubt}): home the table ($H) before positioning"

    def _to_status(self, st: Status, msg: str = "") -> StageStatus:
        x, y = self._xy(st)
        state = _STATES.get(st.state, StageState.IDLE)
        feed = (st.feed or 0.0) * self._inch * 1000.0 / 60.0
        if state is StageState.ALARM and not msg:
            msg = self._alarm_message()
        if st.state == "Tool" and not msg:
            msg = "manual tool change (M6): finish it on the controller, then Resume"
        if state is not StageState.ALARM and not msg:
            msg = self.position_warning
        return StageStatus(state, x, y, feed, msg, at=st.at)

    def status(self) -> StageStatus:
        link = self.link
        if link is None or link.dead is not None:
            last = link.status if link else None
            x, y = self._xy(last) if last else (math.nan, math.nan)
            return StageStatus(StageState.DISCONNECTED, x, y, 0.0, str(link.dead) if link else "not connected")
        if self._homing and link.status is not None:
            # the last report from before (GRBL answers no '?' while homing), stamped with its
            # own moment: the track does not take it for where the table is now
            return StageStatus(StageState.HOMING, *self._xy(link.status), at=link.status.at)
        if link.critical and link.status is not None:
            return StageStatus(StageState.ALARM, *self._xy(link.status), 0.0, self._alarm_message(), at=link.status.at)
        return self._to_status(self._recent())

    def _recent(self) -> Status:
        """A report asked for within the readout's period (real time): the GUI's readout, the
        driver's poller, a move's wait and a held key's jog then share one stream of '?' near
        10 Hz. Under a simulated clock that jumps, a fresh one (a report's real age says
        nothing of its simulated time)."""
        return self._fresh(max_age_s=0.0 if self.clock.instant else self.poll_interval_s)

    # ---- guards ---------------------------------------------------------------------------------
    def _ready(self, allow_alarm: bool = False) -> Status | None:
        link = self._live()
        self._stop_continuous(cancel=True)
        if self._needs_sync or (link.banner_seq, link.alarm_seq) != self._seen:
            self._resync()
        if link.critical:
            if allow_alarm:
                return None
            raise GrblAlarm(link.alarm_code or 1, "The controller is locked")
        st = self._fresh()
        if not self.settings and st.state in ("Idle", "Alarm"):
            # a board found moving at connect refused $$ (error:8): its travel, steps and rates
            # are read now, before anything is moved by them
            try:
                self._load_settings()
            except StageError:
                pass
            st = self._fresh()
        if st.state == "Alarm" and not allow_alarm:
            if link.alarm_code:
                raise GrblAlarm(link.alarm_code, "The controller is in alarm")
            raise StageAlarm("The controller is in alarm.", hint="Unlock ($X) or home ($H) the table first.")
        return st

    def _command(self, line: str, **kw):  # kw: link.command's (timeout_s, clock, continues)
        try:
            return self._live().command(line, **kw)
        except DeviceTimeout:
            self._needs_sync = True  # a late ack must not be taken for the next command's
            raise

    # ---- motion ----------------------------------------------------------------------------------
    def _budget(self, length_um: float, speed_um_s: float) -> float:
        """Clock time a move may take: its trapezoid time, doubled, plus a margin."""
        return 2.0 * move_time(length_um, max(speed_um_s, 1.0), self._accel_um_s2()) + self.timeout_margin_s

    def _accel_um_s2(self) -> float:
        return min(self._setting(120, 5000.0), self._setting(121, 5000.0)) * 1000.0

    def _brake_s(self) -> float:
        """Twice the time to brake from the rapid rate: how long a halt may take to come to rest."""
        return 2 * self._rapid_um_s() / self._accel_um_s2()

    def _count_halt(self, jog_only: bool = False) -> None:
        """Count a stop (or a jog cancel) under the motion lock: a motion command asked for
        before it, and not yet sent, is dropped (see _motion_lock)."""
        with self._motion_lock:
            if jog_only:
                self._jog_cancels += 1
            else:
                self._stops += 1

    def _rapid_um_s(self) -> float:
        return min(self._setting(110, 30000.0), self._setting(111, 30000.0)) / 0.06

    def move_to(self, x_um: float, y_um: float, speed_um_s: float | None = None, wait: bool = True) -> None:
        if not (math.isfinite(x_um) and math.isfinite(y_um)):
            raise StageError(f"Move target ({x_um}, {y_um}) is not a number.")
        if speed_um_s is not None and not (math.isfinite(speed_um_s) and speed_um_s > 0):
            raise StageError(f"Move speed {speed_um_s} µm/s must be a positive number.")
        self.check_travel(x_um, y_um)  # host-side soft limits: nothing is sent for a bad target
        stops = self.asked_marks()[0]
        st = self._ready()
        self.check_travel(x_um, y_um)  # again: the travel may only now be read from the board
        if st.state == "Jog":
            self._cancel_jog()
        elif st.state in _HELD:
            what, hint = _HELD[st.state]
            raise StageError(what, hint=hint)
        elif st.state == "Run":
            self.wait_idle()
        # where the move starts sizes its time limit only: the report of the check will do, if
        # nothing came between
        x0, y0 = self._xy(st if st.state == "Idle" else self._fresh())
        tr = self._travel
        mx, my = mm((x_um - tr.x_max) / 1000.0), mm((y_um - tr.y_max) / 1000.0)
        # G21 every time: a G20 left in the parser by another client must not turn mm into inches
        if speed_um_s is None:
            line, v = f"G21 G90 G53 G0 X{mx} Y{my}", self._rapid_um_s()
        else:
            line, v = f"G21 G90 G53 G1 X{mx} Y{my} F{speed_um_s * 0.06:.3f}", min(speed_um_s, self._rapid_um_s())
        with self._motion_lock:
            if self._stops != stops:
                raise StageStopped("The move was stopped before it started.")
            self._command(line)
            self._jog_end = None
            self._target = (tr.x_max + float(mx) * 1000.0, tr.y_max + float(my) * 1000.0)
            self._budget_s = self._budget(math.hypot(x_um - x0, y_um - y0), v)
        if wait:
            self.wait_idle()
            if self._stops != stops:
                # a stop came after the send: its reset may even have ended before this wait
                # began (it then finds Idle and no target), so the count tells, not the wait
                raise StageStopped("The move was stopped before it arrived.")

    def wait_idle(self, timeout_s: float | None = None) -> None:
        """Until Idle at the target (if a move is pending); typed errors on alarm, reset or timeout.

        The move's own time limit (timeout_s None) runs out only while the table makes no
        progress: the controller may move slower than asked (its rate limits, the operator's
        feed override), and a feed hold pauses the move, not the clock's count against it.
        Given up on, the motion is stopped: the controller would otherwise run it to the end."""
        link = self._live()
        strict = timeout_s is not None
        budget = timeout_s if strict else max(self._budget_s, self.timeout_margin_s)
        seen = (link.banner_seq, link.alarm_seq)
        clock = self.clock
        deadline = clock.now() + budget
        idle_since = None
        moved_at, last_xy = clock.now(), None
        missed = 0
        seq = link.status_seq      # each turn reads a report newer than the last, whoever asked for it
        while True:
            if link.alarm_seq != seen[1] or link.critical:
                self._target = None
                raise GrblAlarm(link.alarm_code or 1, "During the move")
            if link.banner_seq != seen[0]:
                self._target = None
                raise StageError("The controller was reset during the move.", hint="Check the position.")
            st = link.request_status(newer_than=seq)
            if st is not None:
                seq = link.status_seq
                missed = 0
                x, y = self._xy(st)
                if st.state in _PAUSED or last_xy is None or math.hypot(x - last_xy[0], y - last_xy[1]) > 1.0:
                    moved_at, last_xy = clock.now(), (x, y)
                if st.state == "Alarm":
                    self._target = None
                    raise GrblAlarm(link.alarm_code or 1, "During the move")
                if st.state == "Idle":
                    tgt = self._target
                    if tgt is None:
                        return
                    if math.hypot(x - tgt[0], y - tgt[1]) <= self._arrival_tolerance_um():
                        self._target = None
                        return
                    if idle_since is None:
                        idle_since = clock.now()
                    elif clock.now() - idle_since > 4 * self.poll_interval_s:
                        self._target = None
                        raise StageError(f"The table stopped at X {x / 1000:.3f} mm, Y {y / 1000:.3f} mm, short of "
                                         f"the target X {tgt[0] / 1000:.3f} mm, Y {tgt[1] / 1000:.3f} mm.")
                else:
                    idle_since = None
            elif link.dead is not None:
                raise link.dead
            else:
                missed += 1
                if missed >= MISSED_REPORTS:
                    self._give_up()
                    raise DeviceTimeout(f"The controller on {self.port!r} stopped answering during the move "
                                        f"({missed} status queries unanswered).",
                                        hint="Check the cable and the controller's power, then reset.")
            now = clock.now()
            if now >= deadline and (strict or now - moved_at > self.timeout_margin_s):
                self._give_up()
                why = "" if strict or st is None else f", and it has not moved for {now - moved_at:.1f} s"
                raise DeviceTimeout(f"The table did not arrive within {now - deadline + budget:.1f} s "
                                    f"(state {st.state if st else 'unknown'}{why}); it was stopped.",
                                    hint="Check the table, then reset.")
            clock.sleep(self.poll_interval_s)

    def _give_up(self) -> None:
        """Stop a motion the host no longer waits for (best effort: the link may be the fault)."""
        self._target = None
        try:
            self.emergency_stop()
        except Exception:
            pass

    def _arrival_tolerance_um(self) -> float:
        """A move has arrived within the larger of tolerance_um and 0.6 of a motor step
        ($100/$101 steps per mm): the controller reports whole steps, half a step from a target
        between two."""
        step = 1000.0 / min(self._setting(100, 250.0), self._setting(101, 250.0))
        return max(self.tolerance_um, 0.6 * step)

    def home(self) -> None:
        stops = self.asked_marks()[0]
        self._ready(allow_alarm=True)
        link = self._live()
        if link.critical:
            self.reset()
        tr = self._travel
        seek = self._setting(25, 500.0) / 0.06
        budget = 2.0 * math.hypot(tr.x_max - tr.x_min, tr.y_max - tr.y_min) / seek + 2 * self.timeout_margin_s
        with self._motion_lock:
            # a STOP while the checks ran drops the homing; one after this sees _homing and resets
            if self._stops != stops:
                raise StageStopped("The homing was stopped before it started.")
            self._homing = True
        try:
            self._command("$H", timeout_s=budget, clock=self.clock)
        finally:
            self._homing = False
        self._seen = (link.banner_seq, link.alarm_seq)
        self._target = None
        link.alarm_code = None
        self.position_doubt = None      # homed: the position is known again
        self._fresh()

    def unlock(self) -> str:
        """$X. Returns what it did in words ('' when nothing was locked). After an alarm that
        loses the position (ALARM:1, 3, a failed homing, or one whose cause this connection
        never saw) the position stays doubtful until the next successful homing: $X only
        lifts the lock ("The position has likely been lost", commands.md)."""
        link = self._live()
        if link.critical:
            self.reset()  # a limit alarm answers nothing until reset
        st = self._ready(allow_alarm=True)
        locked = st is None or st.state == "Alarm"
        code = link.alarm_code
        said = [r.text for r in self._command("$X") if isinstance(r, Feedback) and r.kind == "MSG"]
        locked = locked or any(t.lower().startswith("caution") for t in said)
        link.alarm_code = None
        self._seen = (link.banner_seq, link.alarm_seq)
        self._fresh()
        if not locked:
            return ""
        if code is None or code in POSITION_LOST_ALARMS:
            self.position_doubt = f"ALARM:{code}" if code is not None else "after an alarm of unknown cause"
        if self.position_doubt is not None:
            return f"unlocked, but {self.position_warning}"
        told = "; ".join(said)
        return f"unlocked after ALARM:{code}, which keeps the position" + (f" (controller: {told})" if told else "")

    # ---- real-time control --------------------------------------------------------------------------
    def feed_hold(self) -> None:
        self._live().write(FEED_HOLD)

    def resume(self) -> None:
        self._live().write(CYCLE_START)

    def reset(self) -> None:
        """Soft reset (0x18): wait for the start-up message, drop stray acks, re-read the position."""
        link = self._live()
        self._stop_continuous(cancel=False)
        seq = link.banner_seq
        link.write(SOFT_RESET)
        if not link.wait_banner(seq, self.reply_timeout_s + 1.0):
            raise DeviceTimeout(f"The controller on {self.port!r} did not restart after a soft reset.")
        self._resync()

    def emergency_stop(self) -> None:
        """Feed hold (decelerate, keep position), then soft reset to drop everything queued."""
        link = self._live()
        self._stop_continuous(cancel=False)
        link.write(FEED_HOLD)
        deadline = self.clock.now() + self._brake_s() + self.timeout_margin_s
        while self.clock.now() < deadline and not link.critical:
            st = link.request_status()
            if st is not None and (st.state in ("Idle", "Alarm") or (st.state == "Hold" and st.substate == 0)):
                break
            self.clock.sleep(self.poll_interval_s)
        self.reset()

    def stop(self) -> None:
        link = self._live()
        self._count_halt()                 # no motion command from before this stop is sent now
        self._stop_continuous(cancel=False)
        if self._homing:
            # during homing GRBL answers no '?' and ignores a feed hold: only a reset stops it
            self.reset()
            return
        st = link.request_status() if not link.critical else None
        state = st.state if st else ("Alarm" if link.critical else "Run")
        if state == "Idle" and self._target is not None:
            # a motion just acknowledged, not yet running (or just arrived): stop it all the same
            state = "Jog" if self._jog_end is not None else "Run"
        if state == "Jog":
            self._cancel_jog()
        elif state in ("Run", "Hold", "Tool", "Door", "Home"):
            # a held (or tool-change, door) program must not survive STOP for a later Resume
            self.emergency_stop()
        self._target = None
