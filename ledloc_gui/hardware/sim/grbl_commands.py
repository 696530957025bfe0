"""Commands of the simulated GRBL controller: G-code motion, ``$J=`` jogs, the ``$`` system
commands ($$, $x=val, $G, $H, $X, ...) and the status report. Mixed into SimGrblController;
every method runs with the controller's lock held."""

from __future__ import annotations

import math

import numpy as np

from .grbl_gcode import GcodeError, parse_block

VERSION = "1.1h"
PLANNER_BLOCKS = 15
RX_BUFFER = 128
INT_SETTINGS = {0, 1, 2, 3, 4, 5, 6, 10, 13, 20, 21, 22, 23, 26, 30, 31, 32}

HELP = "[HLP:$$ $# $G $I $N $x=val $Nx=line $J=line $SLP $C $X $H ~ ! ? ctrl-x]"


def _fmt(key: int, v: float) -> str:
    return f"${key}={int(v)}" if key in INT_SETTINGS else f"${key}={v:.3f}"


def system_command(c, s: str) -> None:
    """Run one cleaned '$' line on controller c (its lock is held)."""
    idle_or_alarm = c.state in ("Idle", "Alarm")
    if s == "$":
        c._emit(HELP)
        c._ok()
    elif s.startswith("$J"):
        if not s.startswith("$J="):
            c._error(16)
        else:
            c.jog(s)
    elif s == "$G":
        md = c._modal
        c._emit(f"[GC:G{md['motion']} G54 G17 G{md['units']} G{md['distance']} G94 M5 M9 T0 "
                f"F{md['feed']:g} S0]")
        c._ok()
    elif s == "$$":
        if not idle_or_alarm:
            c._error(8)
            return
        for k in sorted(c.settings):
            c._emit(_fmt(k, c.settings[k]))
        c._ok()
    elif s == "$#":
        for name in ("G54", "G55", "G56", "G57", "G58", "G59", "G28", "G30", "G92"):
            c._emit(f"[{name}:0.000,0.000,0.000]")
        c._emit("[TLO:0.000]")
        c._emit("[PRB:0.000,0.000,0.000:0]")
        c._ok()
    elif s == "$I":
        c._emit(f"[VER:{VERSION}.20190830:ledloc simulated table]")
        c._emit("[OPT:V,15,128]")
        c._ok()
    elif s == "$N":
        c._emit("$N0=")
        c._emit("$N1=")
        c._ok()
    elif s == "$X":
        if c.state == "Alarm":
            c.state, c.alarm_code = "Idle", None
            c.table.unlock()
            c._planned = c.table.target
            c._emit("[MSG:Caution: Unlocked]")
            c._ok()
        elif c.state == "Idle":
            c._ok()
        else:
            c._error(8)
    elif s == "$H":
        if c.settings[22] != 1:
            c._error(5)
        elif not idle_or_alarm:
            c._error(8)
        else:
            c.table.unlock()
            c.alarm_code = None
            c.table.home()          # the ok follows when the table is home (see _advance)
            c.state = "Home"
            c._arm_faults(c.clock.now())
    elif s[1:2].isdigit() and "=" in s:
        _write_setting(c, s, idle_or_alarm)
    else:
        c._error(3)  # $C, $SLP, $RST, $I=, $N0=...: not in this simulator


def _write_setting(c, s: str, idle_or_alarm: bool) -> None:
    key_s, _, val_s = s[1:].partition("=")
    if not key_s.isdigit() or int(key_s) not in c.settings:
        c._error(3)
        return
    key = int(key_s)
    try:
        v = float(val_s)
    except ValueError:
        c._error(2)
        return
    if not math.isfinite(v):
        c._error(2)
    elif not idle_or_alarm:
        c._error(8)
    elif v < 0:
        c._error(4)
    elif key == 20 and v == 1 and c.settings[22] != 1:
        c._error(10)
    else:
        c.settings[key] = int(v) if key in INT_SETTINGS else v
        _apply(c, key)
        c._ok()


def _apply(c, key: int) -> None:
    """Settings that change the table's own kinematics (the servo tuning)."""
    p = c.table.params
    if key in (120, 121):
        c.table.params = p.with_(accel_um_s2=max(1.0, min(c.settings[120], c.settings[121])) * 1000.0)
    elif key == 25:
        c.table.params = p.with_(home_speed_um_s=max(1.0, c.settings[25] / 0.06))


class CommandsMixin:
    def _report(self) -> None:
        if self.state == "Home" or self.critical:
            return  # documented: no report during homing or a critical alarm
        tb = self.table
        st = self.state
        if st == "Hold":
            st = "Hold:1" if tb.is_moving() else "Hold:0"
        inch = self.settings[13] == 1
        k, fmt = (1 / 25.4, "{:.4f}") if inch else (1.0, "{:.3f}")
        m = self._mpos(tb.encoder()) * k

        def num(v: float) -> str:
            s = fmt.format(v)
            return s[1:] if s.startswith("-") and float(s) == 0 else s

        pos = ",".join(num(v) for v in (m[0], m[1], 0.0))
        kind = "MPos" if int(self.settings[10]) & 1 else "WPos"  # WCO is zero: same numbers
        feed = tb.speed() * 0.06 * k
        parts = [st, f"{kind}:{pos}"]
        if int(self.settings[10]) & 2:
            parts.append(f"Bf:{PLANNER_BLOCKS - len(self._queue)},{RX_BUFFER - len(self._rx)}")
        parts.append(f"FS:{feed:.0f},0")
        moving = self.state in ("Run", "Jog")
        if self._reports % (10 if moving else 30) == 0:
            parts.append("WCO:" + ",".join(num(0.0) for _ in range(3)))
        elif self._reports % (10 if moving else 20) == 1:
            parts.append("Ov:100,100,100")
        self._reports += 1
        self._emit("<" + "|".join(parts) + ">")

    def _target(self, blk, modal_units: int, modal_distance: int, machine: bool) -> np.ndarray | None:
        """Target in MPos mm from the block's axis words, or None without axis words."""
        axes = blk.axes
        if not axes:
            return None
        scale = 25.4 if modal_units == 20 else 1.0
        base = self._mpos(self._planned)
        rel = modal_distance == 91 and not machine
        t = base.copy()
        for i, a in enumerate("XY"):
            if a in axes:
                t[i] = (base[i] if rel else 0.0) + axes[a] * scale
        if "Z" in axes and abs(axes["Z"] * scale) > 1e-9 and not (rel and axes["Z"] == 0):
            t = np.array([np.inf, np.inf])  # this table has no Z travel at all
        return t

    def _gcode(self, blk) -> None:
        md = self._modal
        units = blk.group("units") or md["units"]
        distance = blk.group("distance") or md["distance"]
        motion = blk.group("motion")
        motion = md["motion"] if motion is None else motion
        feed = md["feed"]
        if "F" in blk.words:
            feed = blk.words["F"] * (25.4 if units == 20 else 1.0)
        target = self._target(blk, units, distance, machine=53 in blk.g)
        if target is not None and 4 not in blk.g and motion == 1 and feed <= 0:
            raise GcodeError(22)
        if 53 in blk.g and target is None:
            raise GcodeError(26)
        md.update(units=units, distance=distance, motion=motion, feed=feed)
        if 4 in blk.g:
            self._dwell_s = blk.words["P"]   # the ok comes when the planner is empty and the dwell is over
            self._advance(self.clock.now())
            return
        if target is not None:
            if not self._check_limits(target, jog=False):
                return
            tgt_um = self._from_mpos(target)
            d = tgt_um - self._planned
            speed = self._path_speed(d, None if motion == 0 else feed / 0.06)
            self._queue_motion(tgt_um, speed, jog=False)
        self._ok()

    def _check_limits(self, target_mm: np.ndarray, jog: bool) -> bool:
        """Soft limits ($20): a jog past travel gets error:15, a G-code motion ALARM:2 with the
        position retained. Without soft limits a target off the table trips the hard limit."""
        tr = self.table.params.travel
        t_um = self._from_mpos(target_mm) if np.all(np.isfinite(target_mm)) else None
        on_table = t_um is not None and tr.contains(float(t_um[0]), float(t_um[1]), tol=1e-3)
        soft_ok = on_table and (self.settings[20] != 1 or self._in_soft_limits(target_mm))
        if soft_ok:
            return True
        if jog:
            self._error(15)
        elif self.settings[20] == 1:
            if self.state in ("Run", "Hold"):
                self.table.stop()
            self._alarm(2, critical=True, stop_dead=False)
        else:
            self._alarm(1, critical=True)
        return False

    def jog(self, s: str) -> None:
        """``$J=...``: a G1 of its own, not touching the parser's modes."""
        if self.state not in ("Idle", "Jog"):
            self._error(9 if self.state == "Alarm" else 8)
            return
        try:
            blk = parse_block(s[3:], jog=True)
        except GcodeError as e:
            self._error(e.code)
            return
        md = self._modal
        units = blk.group("units") or md["units"]
        distance = blk.group("distance") or md["distance"]
        target = self._target(blk, units, distance, machine=53 in blk.g)
        if not self._check_limits(target, jog=True):
            return
        feed = blk.words["F"] * (25.4 if units == 20 else 1.0)
        tgt_um = self._from_mpos(target)
        self._queue_motion(tgt_um, self._path_speed(tgt_um - self._planned, feed / 0.06), jog=True)
        self._ok()
