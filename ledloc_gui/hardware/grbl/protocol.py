"""GRBL 1.1 reply parsing: every line the controller sends, classified into a typed reply.

The parser never raises anything but :class:`GrblProtocolError` (a line that starts like a
documented form but breaks it); a line of no documented form is an :class:`Unknown`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from ..errors import DeviceError, StageAlarm, StageError
from .codes import alarm_text, error_text

# real-time command bytes (never part of a line, no reply line of their own except '?')
STATUS_QUERY = b"?"
FEED_HOLD = b"!"
CYCLE_START = b"~"
SOFT_RESET = b"\x18"
SAFETY_DOOR = b"\x84"
JOG_CANCEL = b"\x85"

# GRBL 1.1's states (interface.md), and grblHAL's Tool: an M6 manual tool change holds the
# program until cycle start ("grblHAL extensions.md")
STATES = ("Idle", "Run", "Hold", "Jog", "Alarm", "Door", "Check", "Home", "Sleep", "Tool")
MAX_LINE = 256  # longer than anything GRBL sends; longer runs are noise


# ---- typed errors ------------------------------------------------------------------------
class GrblProtocolError(DeviceError):
    """A reply line that breaks the documented format."""


class GrblError(StageError):
    """The controller answered ``error:N`` to a command."""

    def __init__(self, code: int, command: str = ""):
        what = f"The controller refused {command!r}" if command else "The controller reported an error"
        super().__init__(f"{what}: error:{code}: {error_text(code)}", code=code)
        self.command = command


class GrblAlarm(StageAlarm):
    """The controller raised ``ALARM:N``; motion is locked until it is reset, unlocked or homed."""

    def __init__(self, code: int, context: str = ""):
        lead = f"{context}: " if context else ""
        super().__init__(f"{lead}ALARM:{code}: {alarm_text(code)}",
                         code=code, hint="Unlock ($X) or home ($H) the table before the next move.")


# ---- replies -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Reply:
    raw: str


@dataclass(frozen=True)
class Ok(Reply):
    pass


@dataclass(frozen=True)
class Error(Reply):
    code: int


@dataclass(frozen=True)
class Alarm(Reply):
    code: int


@dataclass(frozen=True)
class Banner(Reply):
    version: str


@dataclass(frozen=True)
class Feedback(Reply):
    """``[KIND:text]``: MSG, GC, HLP, VER, OPT, echo, G54..., TLO, PRB."""
    kind: str
    text: str


@dataclass(frozen=True)
class Setting(Reply):
    """``$N=value`` (a setting) or ``$Nx=line`` (a startup line; key like 'N0')."""
    key: str
    value: str


@dataclass(frozen=True)
class StartupLine(Reply):
    """``>G54G20:ok`` or ``>line:error:N``: a startup block ran (not an ack of ours)."""
    line: str
    ok: bool
    code: int | None = None


@dataclass(frozen=True)
class Status(Reply):
    state: str
    substate: int | None
    mpos: tuple[float, ...] | None
    wpos: tuple[float, ...] | None
    feed: float | None = None
    spindle: float | None = None
    wco: tuple[float, ...] | None = None
    fields: dict[str, str] = field(default_factory=dict, compare=False)
    # set by the link: the moment (time.monotonic) the report describes, its round trip's middle
    at: float | None = field(default=None, compare=False)

    def machine_position(self, wco: tuple[float, ...] | None) -> tuple[float, ...] | None:
        """MPos, from WPos + WCO when the report carries work positions."""
        if self.mpos is not None:
            return self.mpos
        off = self.wco or wco
        if self.wpos is None or off is None:
            return None
        return tuple(w + o for w, o in zip(self.wpos, off))


@dataclass(frozen=True)
class Unknown(Reply):
    pass


# ---- parsing -----------------------------------------------------------------------------
_BANNER = re.compile(r"^Grbl(?:HAL)?\s+(\d+\.\d+[A-Za-z]*)\b.*\[.*\]\s*$")
_INT = re.compile(r"^[0-9]{1,6}$")
_FEEDBACK = re.compile(r"^\[([A-Za-z][A-Za-z0-9.]*):(.*)\]$")
_SETTING = re.compile(r"^\$(N?[0-9]{1,4})=(.*)$")


def _code(line: str, prefix: str) -> int:
    rest = line[len(prefix):]
    if not _INT.match(rest):
        raise GrblProtocolError(f"Malformed reply {line!r}: {prefix} must be followed by a number.")
    return int(rest)


def _floats(line: str, text: str, name: str) -> tuple[float, ...]:
    parts = text.split(",")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise GrblProtocolError(f"Malformed status report {line!r}: {name} is not a list of numbers.") from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise GrblProtocolError(f"Malformed status report {line!r}: {name} is not finite.")
    return vals


def parse_status(line: str) -> Status:
    if not (line.startswith("<") and line.endswith(">")) or len(line) < 3:
        raise GrblProtocolError(f"Malformed status report {line!r}: not enclosed in < >.")
    parts = line[1:-1].split("|")
    state, _, sub = parts[0].partition(":")
    if state not in STATES:
        raise GrblProtocolError(f"Malformed status report {line!r}: unknown state {state!r}.")
    substate = None
    if sub:
        if not _INT.match(sub):
            raise GrblProtocolError(f"Malformed status report {line!r}: bad sub-state {sub!r}.")
        substate = int(sub)
    fields: dict[str, str] = {}
    for p in parts[1:]:
        key, sep, val = p.partition(":")
        if not sep or not key:
            raise GrblProtocolError(f"Malformed status report {line!r}: field {p!r} has no type.")
        fields[key] = val
    mpos = _floats(line, fields["MPos"], "MPos") if "MPos" in fields else None
    wpos = _floats(line, fields["WPos"], "WPos") if "WPos" in fields else None
    if mpos is None and wpos is None:
        raise GrblProtocolError(f"Malformed status report {line!r}: no MPos or WPos.")
    wco = _floats(line, fields["WCO"], "WCO") if "WCO" in fields else None
    feed = spindle = None
    if "FS" in fields:
        fs = _floats(line, fields["FS"], "FS")
        feed, spindle = fs[0], (fs[1] if len(fs) > 1 else None)
    elif "F" in fields:
        feed = _floats(line, fields["F"], "F")[0]
    return Status(line, state, substate, mpos, wpos, feed, spindle, wco, fields)


def parse_line(raw: bytes | str) -> Reply:
    """Classify one line (without its line end)."""
    if isinstance(raw, (bytes, bytearray)):
        line = bytes(raw).decode("ascii", errors="replace")
    elif isinstance(raw, str):
        line = raw
    else:
        raise GrblProtocolError(f"Not a line of text: {type(raw).__name__}.")
    line = line.strip(" \t\r\n")
    if len(line) > MAX_LINE:
        raise GrblProtocolError(f"Reply line too long ({len(line)} characters).")
    if line == "ok":
        return Ok(line)
    if line.startswith("error:"):
        return Error(line, _code(line, "error:"))
    if line.startswith("ALARM:"):
        return Alarm(line, _code(line, "ALARM:"))
    if line.startswith("<"):
        return parse_status(line)
    if line.startswith("Grbl"):
        m = _BANNER.match(line)
        if m:
            return Banner(line, m.group(1))
        return Unknown(line)
    if line.startswith("["):
        m = _FEEDBACK.match(line)
        if not m:
            raise GrblProtocolError(f"Malformed feedback message {line!r}.")
        return Feedback(line, m.group(1), m.group(2))
    if line.startswith("$"):
        m = _SETTING.match(line)
        if m:
            return Setting(line, m.group(1), m.group(2))
        return Unknown(line)
    if line.startswith(">"):
        body, sep, res = line[1:].rpartition(":ok")
        if sep and not res:
            return StartupLine(line, body, True)
        body, sep, res = line[1:].rpartition(":error:")
        if sep and _INT.match(res):
            return StartupLine(line, body, False, int(res))
        raise GrblProtocolError(f"Malformed startup-line report {line!r}.")
    return Unknown(line)


class LineSplitter:
    """Bytes in, complete lines out; CR, LF and CRLF all end a line; empty lines are skipped.
    A run longer than MAX_LINE without a line end is noise and is cut off and dropped."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflow = False
        self.dropped = 0

    def feed(self, data: bytes) -> list[bytes]:
        out: list[bytes] = []
        for b in data:
            if b in (10, 13):
                if self._overflow:
                    self.dropped += 1
                elif self._buf:
                    out.append(bytes(self._buf))
                self._buf.clear()
                self._overflow = False
            elif not self._overflow:
                self._buf.append(b)
                if len(self._buf) > MAX_LINE:
                    self._buf.clear()
                    self._overflow = True
        return out


# ---- the host side of the units ----------------------------------------------------------
def mm(value_mm: float) -> str:
    """GRBL numbers: mm with 3 decimals, never '-0.000'."""
    s = f"{value_mm:.3f}"
    return "0.000" if s == "-0.000" else s
