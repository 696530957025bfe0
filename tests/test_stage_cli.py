"""``ledloc stage`` and ``ledloc sim-controller --pty``: the command-line contracts, bad input
as one clear line, and any serial client talking to the pseudo-terminal as to a GRBL board."""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest
import serial

from ledloc_gui.cli import main
from ledloc_gui.commands.sim_controller import open_pty, serve
from ledloc_gui.hardware.sim import protocol_simgrbl
from ledloc_gui.hardware.sim.grbl_controller import BANNER, SimGrblController
from ledloc_gui.hardware.sim.station import SimStation


def run(capsys, *argv) -> tuple[int, str, str]:
    try:
        rc = main(list(argv))
    except SystemExit as exc:   # argparse errors exit 2 after printing one line
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def one_clean_line(err: str) -> None:
    assert err.count("\n") == 1 and "Traceback" not in err, err


@pytest.fixture
def board(station):
    return protocol_simgrbl.board_for(station)


@pytest.fixture
def url(station, board):
    u = protocol_simgrbl.url_for(station)
    yield u
    protocol_simgrbl.release(u)


# ---- default (in-process simulated controller) --------------------------------------------------

def test_status_json_on_the_default_simulated_controller(capsys):
    rc, out, _ = run(capsys, "stage", "status", "--json")
    assert rc == 0
    d = json.loads(out)
    assert {"state", "x_um", "y_um"} <= set(d)
    assert d["state"] == "idle" and d["x_um"] == pytest.approx(150_000) and d["y_um"] == pytest.approx(150_000)


def test_move_returns_on_arrival(capsys):
    rc, out, _ = run(capsys, "stage", "--json", "move", "5000", "7000")
    assert rc == 0
    d = json.loads(out)
    assert (d["state"], d["x_um"], d["y_um"]) == ("idle", 5000.0, 7000.0)


def test_help_says_the_simulated_table_does_not_persist(capsys):
    with pytest.raises(SystemExit):
        main(["stage", "--help"])
    out = capsys.readouterr().out
    assert "does not persist" in " ".join(out.split())


# ---- every action on a registered simulated station ----------------------------------------------

def test_actions(capsys, url, station):
    rc, out, _ = run(capsys, "stage", "--port", url, "jog", "1000", "-2000", "--json")
    assert rc == 0 and json.loads(out)["x_um"] == pytest.approx(151_000) and json.loads(out)["y_um"] == pytest.approx(148_000)
    rc, out, _ = run(capsys, "stage", "--port", url, "home", "--json")
    assert rc == 0 and (json.loads(out)["x_um"], json.loads(out)["y_um"]) == (300_000, 300_000)
    rc, out, _ = run(capsys, "stage", "--port", url, "move", "1000", "2000", "--speed", "100000")
    assert rc == 0 and out.startswith("idle") and "X 1000.0 µm  Y 2000.0 µm" in out
    for action in ("stop", "reset", "unlock", "status"):
        rc, out, _ = run(capsys, "stage", "--port", url, action, "--json")
        assert rc == 0 and json.loads(out)["state"] == "idle", action
    assert tuple(station.table.encoder()) == pytest.approx((1000, 2000), abs=1)


def test_text_output_says_micrometres_as_the_rest_of_the_program(capsys, url):
    rc, out, _ = run(capsys, "stage", "--port", url, "status")
    assert rc == 0 and out == "idle  X 150000.0 µm  Y 150000.0 µm\n"


def test_unlock_after_a_reset_in_motion_says_the_position_may_be_lost(capsys, url, station, board):
    """ALARM:3 (a reset while the table moved, by another program): `unlock` lifts the lock and
    says in words that the position is not to be trusted, in the text and in the JSON."""
    board.feed(b"G53 G0 X-100 Y-100\n")
    board.tick()
    station.clock.sleep(0.2)
    board.feed(b"\x18")                          # ALARM:3: the position may be lost
    rc, out, _ = run(capsys, "stage", "--port", url, "status", "--json")
    assert rc == 0 and json.loads(out)["state"] == "alarm"
    rc, out, _ = run(capsys, "stage", "--port", url, "unlock", "--json")
    d = json.loads(out)
    assert rc == 0 and d["state"] == "idle"
    assert d["message"].startswith("unlocked, but the position may be lost")
    assert d["message"].endswith("home the table ($H) before positioning")
    board.feed(b"\x18")
    board.feed(b"G53 G0 X-120 Y-120\n")           # and once more, for the text output
    board.tick()
    station.clock.sleep(0.2)
    board.feed(b"\x18")
    rc, out, _ = run(capsys, "stage", "--port", url, "unlock")
    assert rc == 0 and out.startswith("idle  X ") and "(unlocked, but the position may be lost" in out


def test_unlock_when_nothing_is_locked_says_nothing(capsys, url):
    rc, out, _ = run(capsys, "stage", "--port", url, "unlock", "--json")
    assert rc == 0 and json.loads(out)["message"] == ""


# ---- bad input: one line, non-zero exit, no traceback ----------------------------------------------

@pytest.mark.parametrize("argv", [
    ("stage", "move", "abc", "7000"),
    ("stage", "move", "5000", "nan"),
    ("stage", "jog", "1", "2", "--speed", "-5"),
    ("stage", "--baud", "fast", "status"),
    ("stage", "--baud", "0", "status"),
    ("stage", "--baud", "99999999999", "status"),
    ("stage", "move", "0", "0", "--speed", "1e-9"),   # would round to a feed of nothing
    ("stage",),
    ("stage", "fly"),
    ("stage", "--port", "", "status"),          # an unset $PORT: not the simulator instead
])
def test_bad_arguments(capsys, argv):
    rc, _, err = run(capsys, *argv)
    assert rc == 2
    one_clean_line(err)


def test_a_baud_rate_without_a_port_is_told_as_ignored(capsys):
    rc, out, err = run(capsys, "stage", "--baud", "9600", "status")
    assert rc == 0 and out.startswith("idle")
    assert "--baud is for a controller on a serial port (--port)" in err and "(ignored)" in err


def test_move_past_travel(capsys, url, station):
    before = tuple(station.table.encoder())
    rc, _, err = run(capsys, "stage", "--port", url, "move", "5000", "300001")
    assert rc == 2 and "outside the table's travel" in err, "refused before anything was sent: bad input"
    one_clean_line(err)
    assert tuple(station.table.encoder()) == before


def test_negative_distances_with_an_exponent_are_numbers_not_options(capsys, url, station):
    x0, y0 = station.table.encoder()
    rc, out, err = run(capsys, "stage", "--port", url, "jog", "-1e3", "-5e2", "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert (d["x_um"], d["y_um"]) == pytest.approx((x0 - 1000, y0 - 500), abs=1)
    rc, _, err = run(capsys, "stage", "--port", url, "jog", "-inf", "0")
    assert rc == 2 and "'-inf' is not a finite number" in err


def test_a_move_in_alarm_says_which_command_lifts_it(capsys, url, station, board):
    board.feed(b"G53 G0 X-100 Y-100\n")
    board.tick()
    station.clock.sleep(0.2)
    board.feed(b"\x18")                          # a reset in motion: ALARM:3
    rc, _, err = run(capsys, "stage", "--port", url, "move", "5000", "5000")
    assert rc == 1 and "in alarm" in err and "ledloc stage unlock" in err
    one_clean_line(err)


def test_ctrl_c_during_a_move_stops_the_table_and_says_where(capsys, url, station, monkeypatch):
    from ledloc_gui.hardware.grbl import GrblStage

    real = GrblStage.move_to

    def interrupted(self, x, y, speed=None, wait=True):
        real(self, x, y, 1000.0, wait=False)          # 1 mm/s: a move of minutes
        station.clock.sleep(0.3)
        raise KeyboardInterrupt

    monkeypatch.setattr(GrblStage, "move_to", interrupted)
    rc, _, err = run(capsys, "stage", "--port", url, "move", "100000", "100000")
    assert rc == 130
    import re

    said = re.search(r"the table was stopped at X (\S+) µm, Y (\S+) µm", err)
    x, y = station.table.encoder()
    assert said and "interrupted" in err
    assert (float(said[1]), float(said[2])) == pytest.approx((x, y), abs=0.6), "GRBL reports in thousandths of mm"
    station.clock.sleep(30.0)
    assert not station.table.is_moving() and np.hypot(x - 100_000, y - 100_000) > 1000


def test_unknown_port(capsys):
    rc, _, err = run(capsys, "stage", "--port", "/dev/no-such-port", "status")
    assert rc == 1 and "Cannot open the serial port" in err
    assert "there is no such device." in err and "Errno" not in err
    one_clean_line(err)


@pytest.mark.skipif(os.name != "posix", reason="POSIX terminal settings")
def test_a_port_that_is_a_plain_file_is_told_it_is_not_a_serial_port(capsys, tmp_path):
    f = tmp_path / "ttyUSB0"
    f.write_text("")
    for port in (str(f), os.devnull):
        rc, _, err = run(capsys, "stage", "--port", port, "status")
        assert rc == 1 and "it is not a serial port" in err and "ioctl" not in err
        one_clean_line(err)


def test_a_network_address_is_told_in_network_terms(capsys):
    import socket

    with socket.socket() as s:          # a port nothing listens on once this is closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rc, _, err = run(capsys, "stage", "--port", f"socket://127.0.0.1:{port}", "status")
    assert rc == 1 and f"Cannot connect to 'socket://127.0.0.1:{port}': the connection was refused" in err
    assert "Errno" not in err and "serial port" not in err and "network bridge" in err
    one_clean_line(err)
    for bad in ("socket://127.0.0.1", "socket://127.0.0.1:99999", "socket://:23"):
        rc, _, err = run(capsys, "stage", "--port", bad, "status")
        assert rc == 1 and "a network address is socket://HOST:PORT" in err, bad
        one_clean_line(err)
    # what pyserial takes is taken: a scheme in capitals, an IPv6 host
    rc, _, err = run(capsys, "stage", "--port", f"SOCKET://127.0.0.1:{port}", "status")
    assert rc == 1 and "the connection was refused" in err
    from ledloc_gui.hardware.grbl.driver import _network_url_problem

    assert _network_url_problem("socket://[::1]:2000") is None and _network_url_problem("rfc2217://h:1") is None


def test_port_that_is_not_a_grbl_controller(capsys):
    master, slave = os.openpty()      # a terminal nobody answers on
    try:
        rc, _, err = run(capsys, "stage", "--port", os.ttyname(slave), "status")
    finally:
        os.close(master)
        os.close(slave)
    assert rc == 1 and "No GRBL controller" in err
    one_clean_line(err)


@pytest.mark.parametrize("argv", [("sim-controller",), ("sim-controller", "--pty", "--preset", "nosuch")])
def test_sim_controller_bad_input(capsys, argv):
    rc, out, err = run(capsys, *argv)
    assert rc == 2 and out == ""
    one_clean_line(err)


# ---- the pseudo-terminal server ----------------------------------------------------------------------

@contextlib.contextmanager
def pty_server(reset_on_open: bool):
    """The server loop in a thread (fast to start), on a real-time station: a real serial
    port hands the driver no simulated clock."""
    station = SimStation("default", seed=3)
    ctl = SimGrblController(station)
    master, path = open_pty()
    stop = threading.Event()
    t = threading.Thread(target=serve, args=(ctl, master, stop, reset_on_open), daemon=True)
    t.start()
    try:
        yield path, station
    finally:
        stop.set()
        t.join(2)
        os.close(master)


@pytest.fixture(params=[True, False], ids=["reset-on-open", "no-reset-on-open"])
def pty_board(request):
    with pty_server(request.param) as got:
        yield got


def test_pty_clients_may_open_and_close_many_times(pty_board):
    path, _ = pty_board
    for _ in range(3):
        with serial.Serial(path, 115200, timeout=0.3) as s:
            s.readlines()            # the start-up message on open, if the board restarts then
            s.timeout = 1.0
            s.write(b"\x18")
            assert s.readline() == b"\r\n" and s.readline() == (BANNER + "\r\n").encode()
            s.write(b"?")
            assert s.readline().startswith(b"<Idle|MPos:")


def test_pty_driven_by_the_stage_command(capsys):
    with pty_server(reset_on_open=True) as (path, station):
        _move_then_status(capsys, path, station)


def _move_then_status(capsys, path, station):
    rc, out, err = run(capsys, "stage", "--port", path, "move", "5000", "7000")
    assert rc == 0, err
    rc, out, _ = run(capsys, "stage", "--port", path, "status", "--json")
    d = json.loads(out)
    assert (d["x_um"], d["y_um"]) == (5000.0, 7000.0)
    assert tuple(station.table.encoder()) == pytest.approx((5000, 7000), abs=1)


def test_a_second_program_on_the_port_is_told_it_is_busy(capsys):
    """The GUI (here a GrblStage) holds the controller's port; `ledloc stage` on the same port
    is told it is busy and leaves the controller alone (no reset under the first program)."""
    from ledloc_gui.hardware.grbl import GrblStage

    with pty_server(reset_on_open=False) as (path, station):
        first = GrblStage(path, reply_timeout_s=1.0, banner_timeout_s=0.3)
        first.connect()
        try:
            first.move_to(100_000, 100_000, wait=False)
            rc, _, err = run(capsys, "stage", "--port", path, "status")
            assert rc == 1 and "it is busy: another program holds it" in err
            one_clean_line(err)
            first.wait_idle()                          # the first program's move went on
            st = first.status()
            assert (st.state.value, st.x_um, st.y_um) == ("idle", 100_000, 100_000)
        finally:
            first.close()


def _first_line(proc, timeout_s: float) -> str:
    r, _, _ = select.select([proc.stdout], [], [], timeout_s)
    assert r, "the server printed nothing"
    return proc.stdout.readline().decode()


def test_sim_controller_command_end_to_end(capsys):
    """As any serial client would: soft reset, status, a jog; then two ``ledloc stage`` runs."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cli = [sys.executable, "-m", "ledloc_gui.cli"]
    # Ctrl-C's default in the child even when this run was started in the background (where
    # SIGINT is ignored, and a child would inherit that)
    proc = subprocess.Popen(cli + ["sim-controller", "--pty"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        line = _first_line(proc, 30)
        path = line.strip()
        assert line == path + "\n" and os.path.exists(path)
        with serial.Serial(path, 115200, timeout=0.5) as s:
            s.readlines()                # the start-up message the open caused
            s.timeout = 2.0
            s.write(b"\x18")
            assert s.readline() == b"\r\n" and s.readline() == (BANNER + "\r\n").encode()
            s.write(b"?")
            assert s.readline().startswith(b"<Idle|MPos:")
            s.write(b"$J=G91 X1 F600\n")
            assert s.readline() == b"ok\r\n"
        mv = subprocess.run(cli + ["stage", "--port", path, "move", "5000", "7000"],
                            capture_output=True, timeout=60, env=env)
        assert mv.returncode == 0, mv.stderr
        assert main(["stage", "--port", path, "status", "--json"]) == 0   # in-process: faster, same code
        d = json.loads(capsys.readouterr().out)
        assert (d["x_um"], d["y_um"]) == (5000.0, 7000.0)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait(5)
    assert rc == 0
    assert b"Traceback" not in proc.stderr.read()


def test_a_full_disk_behind_stdout_and_a_speed_not_a_number_are_told_in_words(capsys, monkeypatch):
    import errno

    from ledloc_gui.cli import main

    with pytest.raises(SystemExit):
        main(["stage", "move", "0", "0", "--speed", "nan"])
    assert "'nan' is not a finite number of µm/s" in capsys.readouterr().err

    class Full:
        def write(self, _):
            raise OSError(errno.ENOSPC, "No space left on device")

        def flush(self):
            pass
    monkeypatch.setattr("sys.stdout", Full())
    assert main(["stage", "status"]) == 1
    err = capsys.readouterr().err
    assert "the output could not be written: No space left on device" in err and "OSError" not in err


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="/dev/full")
def test_a_full_disk_behind_buffered_stdout_is_told_too():
    """A file behind stdout is written block-buffered: the short output fails only when flushed,
    which must happen while the command can still say so (not at the interpreter's exit)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "ledloc_gui.cli", "stage", "status"], stdout=full,
                           stderr=subprocess.PIPE, text=True, env=env, timeout=120)
    assert p.returncode == 1, p.stderr
    assert "the output could not be written: No space left on device" in p.stderr
    assert "Exception ignored" not in p.stderr
