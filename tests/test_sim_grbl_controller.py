"""Conformance of the simulated GRBL controller with the documented GRBL 1.1 reply forms.
Every reply is checked with the driver's parser as well as by its exact form."""

from __future__ import annotations

import re

import numpy as np
import pytest
import serial
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ledloc_gui.hardware.grbl.protocol import (Alarm, Banner, Error, Feedback, LineSplitter, Ok, Setting,
                                               StartupLine, Status, Unknown, parse_line)
from ledloc_gui.hardware.sim import protocol_simgrbl
from ledloc_gui.hardware.sim.clock import VirtualClock
from ledloc_gui.hardware.sim.grbl_controller import BANNER, SimGrblController
from ledloc_gui.hardware.sim.grbl_faults import Faults
from ledloc_gui.hardware.sim.table import SimTable

STATUS_RE = re.compile(r"^<(Idle|Run|Hold:[01]|Jog|Alarm|Home)\|MPos:-?\d+\.\d{3},-?\d+\.\d{3},-?\d+\.\d{3}"
                       r"(\|Bf:\d+,\d+)?\|FS:\d+,\d+(\|WCO:[-\d.,]+|\|Ov:\d+,\d+,\d+)?>$")


class Host:
    """A bare serial client: bytes in, reply lines out (no driver)."""

    def __init__(self, ctl: SimGrblController):
        self.ctl, self.sp = ctl, LineSplitter()

    def send(self, data: bytes) -> list[str]:
        self.ctl.feed(data)
        self.ctl.tick()
        return self.lines()

    def lines(self) -> list[str]:
        out = []
        while True:
            b = self.ctl.read(65536, 0)
            if not b:
                return out
            out += [ln.decode() for ln in self.sp.feed(b)]

    def status(self) -> str:
        got = self.send(b"?")
        reports = [ln for ln in got if ln.startswith("<")]
        assert len(reports) == 1, got
        assert STATUS_RE.match(reports[0]), reports[0]
        return reports[0]

    def mpos(self) -> np.ndarray:
        return np.array(parse_line(self.status()).mpos[:2])

    def state(self) -> str:
        s = parse_line(self.status())
        return s.state if s.substate is None else f"{s.state}:{s.substate}"


@pytest.fixture
def ctl(station):
    return SimGrblController(station)


@pytest.fixture
def host(ctl):
    h = Host(ctl)
    assert h.send(b"\x18") == [BANNER]
    return h


def test_soft_reset_prints_the_banner(host):
    assert isinstance(parse_line(BANNER), Banner)
    assert re.match(r"^Grbl 1\.1[a-z] \['\$' for help\]$", BANNER)
    assert host.send(b"\x18") == [BANNER]


def test_status_report_form_and_machine_space(host, station):
    first = host.status()
    assert "|WCO:" in first  # the first report after a reset carries the offsets
    s = parse_line(first)
    assert isinstance(s, Status) and s.state == "Idle"
    x, y = station.table.encoder()
    assert s.mpos == pytest.approx(((x - 300_000) / 1000, (y - 300_000) / 1000, 0.0), abs=1e-3)
    assert all(v <= 0 for v in s.mpos)


def test_empty_line_and_unknown_commands(host):
    assert host.send(b"\n") == ["ok"]
    assert host.send(b"$Q\n") == ["error:3"]
    assert host.send(b"G5 X1\n") == ["error:20"]
    assert host.send(b"G0 X1 X2\n") == ["error:25"]
    assert host.send(b"G0 G1 X-1\n") == ["error:21"]
    assert host.send(b"123\n") == ["error:1"]
    assert host.send(b"G0 X\n") == ["error:2"]
    assert host.send(b"G4\n") == ["error:28"]
    assert host.send(b"G0 X-1 M3\n") == ["error:20"]
    assert host.send(b"G0 " + b"X-1" * 40 + b"\n") == ["error:11"]
    for ln in ("ok", "error:3"):
        assert isinstance(parse_line(ln), (Ok, Error))


def test_soft_reset_discards_an_overlong_line_being_received(host):
    host.send(b"G0" * 50)                          # 100 characters, no line end yet
    assert host.send(b"\x18")[-1] == BANNER
    assert host.send(b"$X\n")[-1] == "ok"           # not error:11: the line started afresh


def test_settings_listing_and_writing(host, ctl):
    got = host.send(b"$$\n")
    assert got[-1] == "ok"
    settings = {int(ln[1:].split("=")[0]): float(ln.split("=")[1]) for ln in got[:-1]}
    assert all(isinstance(parse_line(ln), Setting) for ln in got[:-1])
    for key in (20, 22, 110, 111, 120, 121, 130, 131):
        assert key in settings
    assert settings[130] == 300.0 and settings[131] == 300.0 and settings[20] == 1 and settings[22] == 1
    assert all(re.match(r"^\$\d+=-?\d+(\.\d{3})?$", ln) for ln in got[:-1])
    assert host.send(b"$110=6000\n") == ["ok"] and ctl.settings[110] == 6000.0
    assert host.send(b"$110=abc\n") == ["error:2"]
    assert host.send(b"$110=-5\n") == ["error:4"]
    assert host.send(b"$999=1\n") == ["error:3"]
    assert host.send(b"$20=0\n$22=0\n$20=1\n") == ["ok", "ok", "error:10"]
    assert host.send(b"$H\n") == ["error:5"]


def test_help_gcode_state_and_info(host):
    got = host.send(b"$\n")
    assert got[0].startswith("[HLP:") and got[-1] == "ok"
    got = host.send(b"$G\n")
    assert isinstance(parse_line(got[0]), Feedback) and got[0].startswith("[GC:G0 G54 G17 G21 G90 G94")
    assert got[1] == "ok"
    got = host.send(b"$#\n")
    assert got[0] == "[G54:0.000,0.000,0.000]" and got[-2] == "[PRB:0.000,0.000,0.000:0]" and got[-1] == "ok"
    got = host.send(b"$I\n")
    assert got[0].startswith("[VER:1.1") and got[1].startswith("[OPT:") and got[2] == "ok"


def test_g0_run_then_idle_at_the_target(host, station):
    assert host.send(b"G0 X-10 Y-20\n") == ["ok"]
    assert host.state() == "Run"
    station.clock.sleep(5)
    assert host.state() == "Idle"
    assert host.mpos() == pytest.approx([-10, -20], abs=1e-3)
    assert station.table.encoder() == pytest.approx([290_000, 280_000], abs=0.1)


def test_units_distance_modes_and_g53(host, station):
    host.send(b"G0 X-100 Y-100\n")
    station.clock.sleep(5)
    assert host.send(b"G91 G20 G1 X1 F100\n") == ["ok"]   # +1 inch, relative, 100 in/min
    station.clock.sleep(5)
    assert host.mpos() == pytest.approx([-100 + 25.4, -100], abs=1e-3)
    assert host.send(b"G21 G53 G0 X-5 Y-6\n") == ["ok"]   # machine coordinates ignore G91
    station.clock.sleep(5)
    assert host.mpos() == pytest.approx([-5, -6], abs=1e-3)
    assert host.send(b"G90 G0 x-7 (a comment) y-8 ; another\n") == ["ok"]
    station.clock.sleep(5)
    assert host.mpos() == pytest.approx([-7, -8], abs=1e-3)


def test_feed_rate_is_required_for_g1(host):
    assert host.send(b"G1 X-1\n") == ["error:22"]
    assert host.send(b"G1 X-1 F600\n") == ["ok"]


def test_planner_queues_moves_and_dwell_waits(host, station):
    assert host.send(b"G0 X-10 Y-10\nG0 X-20 Y-10\nG4 P0.5\n") == ["ok", "ok"]  # the dwell's ok waits
    assert host.state() == "Run"
    for _ in range(40):
        station.clock.sleep(0.1)
        got = host.send(b"")
        if got:
            break
    assert got == ["ok"]
    assert host.mpos() == pytest.approx([-20, -10], abs=1e-3)


def test_jog_states_error15_and_cancel(host, station):
    assert host.send(b"$J=G91 X1 F600\n") == ["ok"]
    assert host.state() == "Jog"
    station.clock.sleep(1)
    assert host.state() == "Idle"
    assert host.send(b"$J=G91 X1000 F600\n") == ["error:15"]   # past travel: refused, no alarm
    assert host.state() == "Idle"
    assert host.send(b"$J=X-1\n") == ["error:22"]
    assert host.send(b"$J=G0 X-1 F100\n") == ["error:16"]
    assert host.send(b"$JX-1\n") == ["error:16"]
    assert host.send(b"$J=F100\n") == ["error:26"]
    start = host.mpos()
    assert host.send(b"$J=G91 X-50 F3000\n") == ["ok"]
    station.clock.sleep(0.3)
    host.send(b"\x85")
    station.clock.sleep(0.5)
    assert host.state() == "Idle"
    moved = start[0] - host.mpos()[0]
    assert 5 < moved < 50   # stopped part way along the jog


def test_jog_cancel_before_the_line_is_parsed_is_ignored(ctl, host, station):
    # the documented race: 0x85 sent before the jog's ok acts on the state before the jog
    ctl.feed(b"$J=G91 X-20 F3000\n\x85")
    assert host.send(b"") == ["ok"]
    station.clock.sleep(2)
    assert host.mpos()[0] == pytest.approx(-150 - 20, abs=1e-3)


def test_gcode_locked_out_while_jogging(host):
    host.send(b"$J=G91 X-50 F600\n")
    assert host.send(b"G0 X-1\n") == ["error:9"]
    assert host.send(b"$$\n") == ["error:8"]


def test_soft_limit_alarm2_needs_reset_and_keeps_position(host, station):
    before = host.mpos()
    got = host.send(b"G0 X10\n")
    assert got == ["ALARM:2", "[MSG:Reset to continue]"]
    assert isinstance(parse_line(got[0]), Alarm)
    assert host.send(b"?") == []               # nothing is answered until a reset
    assert host.send(b"$X\n") == []
    assert host.send(b"\x18") == [BANNER, "[MSG:'$H'|'$X' to unlock]"]
    assert host.state() == "Alarm"
    assert host.send(b"G0 X-1\n") == ["error:9"]
    assert host.send(b"$X\n") == ["[MSG:Caution: Unlocked]", "ok"]
    assert host.state() == "Idle"
    assert host.mpos() == pytest.approx(before, abs=1e-3)


def test_no_z_travel(host):
    assert host.send(b"$J=G91 Z1 F100\n") == ["error:15"]


def test_homing_state_and_lock(station):
    ctl = SimGrblController(station, homing_lock=True)
    host = Host(ctl)
    assert host.send(b"\x18") == [BANNER, "[MSG:'$H'|'$X' to unlock]"]
    assert host.state() == "Alarm"
    assert host.send(b"$J=G91 X-1 F100\n") == ["error:9"]
    assert host.send(b"$H\n") == []          # the ok comes once homed
    assert ctl.state == "Home"
    assert host.send(b"?") == []             # no reports during homing
    for _ in range(100):
        station.clock.sleep(0.1)
        got = host.send(b"")
        if got:
            break
    assert got == ["ok"]
    assert host.state() == "Idle" and host.mpos() == pytest.approx([0, 0], abs=1e-3)
    assert station.table.homed


def test_feed_hold_and_resume(host, station):
    host.send(b"G1 X-250 F6000\n")   # 100 mm at 100 mm/s
    station.clock.sleep(0.3)
    host.send(b"!")
    assert host.state() in ("Hold:1", "Hold:0")
    station.clock.sleep(0.5)
    assert host.state() == "Hold:0"
    held = host.mpos()
    station.clock.sleep(1)
    assert host.mpos() == pytest.approx(held)
    host.send(b"~")
    assert host.state() == "Run"
    station.clock.sleep(3)
    assert host.state() == "Idle" and host.mpos()[0] == pytest.approx(-250, abs=1e-3)


def test_reset_during_motion_is_alarm3(host, station):
    host.send(b"G1 X-250 F6000\n")
    station.clock.sleep(0.3)
    got = host.send(b"\x18")
    assert got == ["ALARM:3", BANNER, "[MSG:'$H'|'$X' to unlock]"]
    stopped = host.mpos()
    station.clock.sleep(1)
    assert host.state() == "Alarm" and host.mpos() == pytest.approx(stopped)
    assert station.table.encoder() == pytest.approx(stopped * 1000 + 300_000, abs=1)


def test_crlf_from_terminals_is_one_line_end(host):
    assert host.send(b"G21\r\nG90\r") == ["ok", "ok"]


def test_realtime_bytes_inside_a_line(host):
    got = host.send(b"G2?1 X-1\n")       # '?' is taken out of the line and answered at once
    assert got[0].startswith("<Idle") and got[1] == "ok"


def test_fault_garbled_and_dropped_acks(station):
    ctl = SimGrblController(station, faults=Faults(garble_next_acks=1, drop_next_acks=1))
    host = Host(ctl)
    host.send(b"\x18")
    assert host.send(b"G21\n") == []        # dropped whole
    assert host.send(b"G21\n") == ["#k"]    # mangled
    assert host.send(b"G21\n") == ["ok"]


def test_fault_spontaneous_alarm(station):
    ctl = SimGrblController(station, faults=Faults(alarm_after_s=0.2, alarm_code=1))
    host = Host(ctl)
    host.send(b"\x18")
    host.send(b"G1 X-250 F6000\n")
    station.clock.sleep(0.3)
    assert host.send(b"") == ["ALARM:1", "[MSG:Reset to continue]"]
    assert station.table.alarm and not station.table.is_moving()


# ---- through pyserial --------------------------------------------------------------------------

def test_url_handler_speaks_grbl(station):
    url = protocol_simgrbl.url_for(station)
    try:
        s = serial.serial_for_url(url, timeout=0.2)
        assert s.clock is station.clock
        assert s.readline() == b"\r\n" and s.readline() == (BANNER + "\r\n").encode()
        s.write(b"?")
        assert s.readline().startswith(b"<Idle|MPos:")
        s.write(b"$J=G91 X1 F600\n")
        assert s.readline() == b"ok\r\n"
        s.close()
        quiet = serial.serial_for_url(url + "?reset=0", timeout=0.05)
        assert quiet.read(100) == b""       # no restart on open, like grblHAL over USB
        quiet.write(b"\x18")
        assert BANNER.encode() in quiet.read(100)
        again = serial.serial_for_url(url, timeout=0.2)   # the newer open takes the link over
        with pytest.raises(serial.SerialException):
            quiet.write(b"?")
        again.close()
    finally:
        protocol_simgrbl.release(url)


def test_url_handler_rejects_unknown_boards_and_options():
    protocol_simgrbl.register()
    with pytest.raises(serial.SerialException):
        serial.serial_for_url("simgrbl://nosuchboard")
    with pytest.raises(serial.SerialException):
        serial.serial_for_url("simgrbl://?colour=blue")


def test_default_url_uses_the_shared_station():
    from ledloc_gui.hardware.sim.station import shared_station

    protocol_simgrbl.register()
    s = serial.serial_for_url("simgrbl://", timeout=0.2)
    assert s._ctl.table is shared_station().table
    s.close()


# ---- robustness: any bytes in, only documented forms out ------------------------------------------

_tokens = st.sampled_from([b"G0", b"G1", b"G4", b"G20", b"G21", b"G53", b"G90", b"G91", b"X-10", b"Y-5.5", b"Z1",
                           b"F600", b"P0.1", b"$J=", b"$H", b"$X", b"$$", b"$G", b"$20=0", b"$13=1", b"$10=2",
                           b"$130=10", b"?", b"!", b"~", b"\x18", b"\x85", b"\n", b"\r", b" ", b"(c)", b";"])


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(_tokens, st.binary(max_size=8)), max_size=40), st.floats(0, 2))
def test_any_input_gets_only_documented_replies(chunks, dt):
    clock = VirtualClock()
    ctl = SimGrblController(table=SimTable(clock=clock, seed=1))
    host = Host(ctl)
    out = []
    for c in chunks:
        out += host.send(c)
        clock.advance(dt / max(1, len(chunks)))
    out += host.send(b"\x18")
    for ln in out:
        r = parse_line(ln)                      # never a malformed form
        assert not isinstance(r, (Unknown, StartupLine)), ln
    assert out[-1] in (BANNER, "[MSG:'$H'|'$X' to unlock]")
    assert host.send(b"$X\n")[-1] == "ok"       # and it still answers after a reset
    assert parse_line(host.send(b"?")[0]).state in ("Idle", "Alarm")
