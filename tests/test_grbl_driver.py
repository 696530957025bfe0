"""The real GRBL driver against the simulated controller, through pyserial's URL handler:
moves, jogs, homing, soft limits, and every injected fault ending in a typed error or a clean
recovery, in bounded time, with the position never lost."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from ledloc_gui.hardware import registry
from ledloc_gui.hardware.errors import (DeviceDisconnected, DeviceError, DeviceNotFound, DeviceTimeout, StageAlarm,
                                        StageError, StageStopped, TravelLimitError)
from ledloc_gui.hardware.grbl import GrblStage
from ledloc_gui.hardware.grbl.protocol import GrblAlarm, GrblError
from ledloc_gui.hardware.sim import protocol_simgrbl
from ledloc_gui.hardware.stage import StageState

FAST = dict(reply_timeout_s=0.25, banner_timeout_s=0.25)


@pytest.fixture
def board(station):
    return protocol_simgrbl.board_for(station)


@pytest.fixture
def url(station, board):
    u = protocol_simgrbl.url_for(station)
    yield u
    protocol_simgrbl.release(u)


@pytest.fixture
def stage(url):
    s = GrblStage(url, **FAST)
    s.connect()
    yield s
    s.close()


def encoder(station) -> np.ndarray:
    return np.asarray(station.table.encoder())


def assert_in_sync(stage, station, tol=1.5):
    """The driver's position is the table's encoder (no lost position)."""
    st = stage.status()
    assert (st.x_um, st.y_um) == pytest.approx(tuple(encoder(station)), abs=tol)


# ---- moves -------------------------------------------------------------------------------------

def test_connect_reads_travel_and_position(stage, station):
    assert stage.travel.x_max == 300_000 and stage.travel.y_max == 300_000
    assert stage.settings[130] == 300.0
    st = stage.status()
    assert st.state is StageState.IDLE
    assert_in_sync(stage, station)
    assert stage.clock is station.clock   # the simulated port hands over the station's clock


@pytest.mark.parametrize("target", [(5_000, 7_000), (0, 0), (300_000, 300_000), (123_456.7, 250_001.2)])
def test_moves_land_within_tolerance(stage, station, target):
    stage.move_to(*target)
    st = stage.status()
    assert st.state is StageState.IDLE
    assert (st.x_um, st.y_um) == pytest.approx(target, abs=stage.tolerance_um)
    assert tuple(encoder(station)) == pytest.approx(target, abs=1.0)
    assert not station.table.is_moving()


def test_feed_move_relative_move_and_no_wait(stage, station):
    stage.move_to(100_000, 100_000, speed_um_s=50_000)
    stage.move_by(-2_500, 1_000)
    assert tuple(encoder(station)) == pytest.approx((97_500, 101_000), abs=1)
    stage.move_to(200_000, 50_000, wait=False)
    assert station.table.is_moving()
    stage.wait_idle()
    assert tuple(encoder(station)) == pytest.approx((200_000, 50_000), abs=1)


def test_gcode_sent_is_machine_space_mm_3_decimals(stage, board):
    stage.move_to(5_000, 7_000)
    assert "G21 G90 G53 G0 X-295.000 Y-293.000" in board.received


def test_inch_mode_left_by_another_client_is_overridden(stage, station, board):
    board.feed(b"G20\n")
    board.tick()                  # parsed (its ok goes nowhere) before our commands
    stage.move_to(100_000, 200_000)
    stage.jog(1_000, 0, 20_000)
    stage.wait_idle()
    assert tuple(encoder(station)) == pytest.approx((101_000, 200_000), abs=1)


def test_soft_limits_refused_on_the_host(stage, station, board):
    sent = len(board.received)
    for x, y in ((-1, 0), (0, 300_001), (1e9, 5), (float("nan"), 0)):
        with pytest.raises(StageError):
            stage.move_to(x, y)
    with pytest.raises(TravelLimitError):
        stage.move_to(300_000.5, 0)
    assert len(board.received) == sent    # nothing was sent
    assert_in_sync(stage, station)


def test_a_move_given_up_on_is_stopped(stage, station):
    """A wait that runs out stops the motion it gave up on: the controller would run it on."""
    stage.move_to(10_000, 10_000, wait=False)
    stage.feed_hold()
    with pytest.raises(DeviceTimeout, match="it was stopped"):
        stage.wait_idle(timeout_s=1.0)
    stage.resume()
    station.clock.sleep(30.0)
    assert not station.table.is_moving()
    assert encoder(station)[0] > 100_000
    assert_in_sync(stage, station)
    stage.move_to(10_000, 10_000)
    assert tuple(encoder(station)) == pytest.approx((10_000, 10_000), abs=1)


def test_a_feed_hold_pauses_a_move_without_failing_it(stage, station, board):
    """Held longer than the move's time limit, then resumed: the move goes on and arrives."""
    errors = []
    # sent, then held before anyone sleeps the instant clock: a waiting move_to would run the
    # whole move in a few polls, before a watcher could see it move and press hold
    stage.move_to(140_000, 140_000, wait=False)
    assert station.table.is_moving()
    stage.feed_hold()
    held = station.clock.now()
    mover = threading.Thread(target=lambda: _catch(errors, stage.wait_idle))
    mover.start()
    while station.clock.now() - held < 3 * stage._budget_s and mover.is_alive():
        time.sleep(0.01)
    assert mover.is_alive() and not errors          # waiting through the hold, not failed
    stage.resume()
    mover.join(10)
    assert not errors
    assert tuple(encoder(station)) == pytest.approx((140_000, 140_000), abs=1)


def test_a_controller_slower_than_asked_still_arrives(stage, station, board):
    """Its rate limit ($110, $111) caps a feed asked for above it: the move takes longer than
    the speed asked for would, and is no failure."""
    stage._command("$110=60")
    stage._command("$111=60")                       # 1 mm/s
    stage._load_settings()
    stage.move_to(140_000, 140_000, speed_um_s=50_000)
    assert tuple(encoder(station)) == pytest.approx((140_000, 140_000), abs=1)


def test_a_controller_that_goes_quiet_mid_move_is_told_as_such(stage, station, board):
    stage.move_to(10_000, 10_000, wait=False)
    station.clock.sleep(0.2)
    board.faults.silent = True
    with pytest.raises(DeviceTimeout, match="stopped answering"):
        stage.wait_idle()
    board.faults.silent = False


def test_arrival_allows_for_the_motor_step(stage, station, board):
    """At 80 steps/mm (12.5 µm a step) a target between steps is reached to within a step."""
    stage.settings[100] = stage.settings[101] = 80.0
    assert stage._arrival_tolerance_um() == pytest.approx(7.5)
    stage.settings[100] = stage.settings[101] = 250.0
    assert stage._arrival_tolerance_um() == pytest.approx(stage.tolerance_um)


# ---- jogging -------------------------------------------------------------------------------------

def test_jog_and_cancel_stop_the_table(stage, station):
    x0, y0 = encoder(station)
    stage.jog(-100_000, 0, 20_000)           # would take 5 s
    station.clock.sleep(0.5)
    assert station.table.is_moving()
    stage.jog_cancel()
    assert stage.status().state is StageState.IDLE
    assert not station.table.is_moving()
    x1, y1 = encoder(station)
    assert x0 - 100_000 < x1 < x0 - 5_000 and y1 == pytest.approx(y0)
    assert_in_sync(stage, station)


def test_jog_after_a_move_starts_from_the_table(stage, station):
    stage.jog(10_000, 0, 50_000)
    stage.wait_idle()
    stage.move_to(50_000, 50_000)
    stage.jog(1_000, 0, 50_000)
    stage.wait_idle()
    assert tuple(encoder(station)) == pytest.approx((51_000, 50_000), abs=1)


def test_jog_stops_at_the_travel_edge(stage, station):
    stage.move_to(1_000, 299_000)
    stage.jog(-5_000, 5_000, 50_000)
    stage.wait_idle()
    assert tuple(encoder(station)) == pytest.approx((0, 300_000), abs=1)


def test_cancel_waits_for_the_jog_ack(station, board, url):
    # the ack is late; a cancel from another thread must not overtake it (GRBL would ignore it)
    s = GrblStage(url, reply_timeout_s=2.0, banner_timeout_s=0.25)
    s.connect()
    try:
        board.faults.ack_delay_s = 0.15
        t = threading.Thread(target=s.jog, args=(-100_000, 0, 20_000))
        t.start()
        deadline = time.monotonic() + 5
        while not any(ln.startswith("$J=") for ln in board.received) and time.monotonic() < deadline:
            time.sleep(0.001)       # the jog line is in, its ok is still on the way
        s.jog_cancel()
        t.join(5)
        board.faults.ack_delay_s = 0.0
        assert not station.table.is_moving()
        assert s.status().state is StageState.IDLE
        assert encoder(station)[0] > 150_000 - 100_000
    finally:
        s.close()


def test_continuous_jog_for_a_held_key(stage, station):
    x0, y0 = encoder(station)
    stage.jog_continuous(1, 0, 10_000)
    deadline = time.monotonic() + 5
    while encoder(station)[0] < x0 + 2_000 and time.monotonic() < deadline:
        time.sleep(0.005)
    stage.jog_stop()
    assert not station.table.is_moving()
    x1, y1 = encoder(station)
    assert x1 >= x0 + 2_000 and y1 == pytest.approx(y0)    # 0.5 mm steps: it may stop on one's end
    assert stage.status().state is StageState.IDLE
    assert_in_sync(stage, station)


# ---- homing, unlock, hold, reset -------------------------------------------------------------------

def test_homing_and_unlock(station):
    board = protocol_simgrbl.board_for(station, homing_lock=True)
    url = protocol_simgrbl.url_for(board)
    s = GrblStage(url, **FAST)
    try:
        s.connect()
        assert s.status().state is StageState.ALARM
        with pytest.raises(StageAlarm):
            s.move_to(1_000, 1_000)
        s.home()
        assert s.status().state is StageState.IDLE
        assert tuple(encoder(station)) == pytest.approx((300_000, 300_000), abs=1)
        s.move_to(150_000, 10_000)
        s.reset()                        # reset while idle: no alarm
        assert s.status().state is StageState.IDLE
        board.faults.alarm_after_s, board.faults.alarm_code = 0.2, 1
        with pytest.raises(GrblAlarm) as ei:
            s.move_to(10_000, 10_000)
        assert ei.value.code == 1 and "Hard limit" in str(ei.value)
        s.unlock()
        assert s.status().state is StageState.IDLE
        assert_in_sync(s, station)
        s.move_to(20_000, 20_000)
        assert tuple(encoder(station)) == pytest.approx((20_000, 20_000), abs=1)
    finally:
        s.close()
        protocol_simgrbl.release(url)


def test_unlock_after_a_reset_in_motion_says_the_position_may_be_lost(stage, station):
    """ALARM:3 (reset while moving), then $X: the lock is gone, the position is not known to be
    right. The driver says so, in the unlock's words and in every status, until a homing."""
    stage.move_to(10_000, 10_000, wait=False)
    station.clock.sleep(0.1)
    stage.reset()                                  # ALARM:3
    said = stage.unlock()
    assert said == "unlocked, but the position may be lost (ALARM:3): home the table ($H) before positioning"
    assert stage.position_doubt == "ALARM:3"
    st = stage.status()
    assert st.state is StageState.IDLE and "position may be lost (ALARM:3)" in st.message and "$H" in st.message
    stage.move_to(20_000, 20_000)                  # moves are not refused: the operator was told
    assert "position may be lost" in stage.status().message
    stage.unlock()                                 # unlocking again, unlocked: nothing new, the doubt stays
    assert "position may be lost (ALARM:3)" in stage.status().message
    stage.home()
    assert stage.position_doubt is None and stage.status().message == ""


@pytest.mark.parametrize("code, doubtful", [(1, True), (2, False)])
def test_unlock_after_a_limit_alarm(stage, station, board, code, doubtful):
    """ALARM:1 (hard limit) loses the position; ALARM:2 (soft limit) keeps it. Either way the
    controller's "Caution: Unlocked" is not swallowed: the unlock says what it lifted."""
    board.faults.alarm_after_s, board.faults.alarm_code = 0.1, code
    with pytest.raises(GrblAlarm):
        stage.move_to(10_000, 10_000)
    said = stage.unlock()
    st = stage.status()
    assert st.state is StageState.IDLE
    if doubtful:
        assert "unlocked, but the position may be lost (ALARM:1)" in said
        assert "position may be lost (ALARM:1)" in st.message
    else:
        assert said == "unlocked after ALARM:2, which keeps the position (controller: Caution: Unlocked)"
        assert stage.position_doubt is None and st.message == ""


def test_unlock_of_a_board_locked_for_a_reason_not_seen(station):
    """A board that starts locked (homing enabled: it does not know its position) or was in
    alarm before this connection: the cause is not known, so neither is the position."""
    board = protocol_simgrbl.board_for(station, homing_lock=True)
    url = protocol_simgrbl.url_for(board)
    s = GrblStage(url, **FAST)
    try:
        s.connect()
        st = s.status()
        assert st.state is StageState.ALARM and st.message == "cause not known to this connection"
        said = s.unlock()
        assert said.startswith("unlocked, but the position may be lost") and "$H" in said
        assert "position may be lost" in s.status().message
        assert s.unlock() == ""                    # not locked any more: nothing to say
    finally:
        s.close()
        protocol_simgrbl.release(url)


def test_grblhal_tool_change_state_reads_as_a_hold(stage, station, board):
    """grblHAL reports <Tool|...> during an M6 manual tool change: a held controller, not one
    that does not answer; a move is refused with a word until the tool change is over."""
    with board._cv:
        board.state = "Tool"
    try:
        st = stage.status()
        assert st.state is StageState.HOLD and "tool change" in st.message
        with pytest.raises(StageError, match="manual tool change"):
            stage.move_to(10_000, 10_000)
    finally:
        with board._cv:
            board.state = "Idle"
    stage.move_to(10_000, 10_000)
    assert tuple(encoder(station)) == pytest.approx((10_000, 10_000), abs=1)


@pytest.mark.parametrize("halt,motion,line", [
    ("stop", lambda s: s.move_to(10_000, 10_000), " G0 "),
    ("jog_cancel", lambda s: s.jog(-100_000, 0, 20_000), "$J="),
])
def test_a_halt_that_comes_before_the_motion_is_sent_drops_it(stage, station, board, monkeypatch, halt, motion, line):
    """STOP (or a released jog key) while the command is still checking the controller (a
    status round trip or two on real hardware): the motion must not go out after it."""
    ready = stage._ready

    def ready_then_halt(*a, **k):
        st = ready(*a, **k)
        getattr(stage, halt)()
        return st

    monkeypatch.setattr(stage, "_ready", ready_then_halt)
    before = tuple(encoder(station))
    with pytest.raises(StageStopped):
        motion(stage)
    assert not any(line in ln for ln in board.received)
    station.clock.sleep(1.0)
    assert tuple(encoder(station)) == pytest.approx(before, abs=0.5)
    monkeypatch.undo()
    stage.move_to(10_000, 10_000)           # a halt stops what came before it, not what comes after
    assert tuple(encoder(station)) == pytest.approx((10_000, 10_000), abs=1)


def test_a_stop_while_the_move_awaits_its_ack_stops_that_move(station, board, url):
    """The G0 is in, its ok is on the way: the stop waits for the ok and then halts the move
    (a stop that saw Idle and did nothing would leave the table going)."""
    s = GrblStage(url, reply_timeout_s=2.0, banner_timeout_s=0.25)
    s.connect()
    try:
        # the ok comes late enough for the stop's own status round trip to be answered first,
        # even with the machine busy (0.15 s was not, once, with other test runs beside)
        board.faults.ack_delay_s = 0.5
        errors = []
        t = threading.Thread(target=lambda: _catch(errors, s.move_to, 10_000, 10_000))
        t.start()
        deadline = time.monotonic() + 5
        while not any(" G0 " in ln for ln in board.received) and time.monotonic() < deadline:
            time.sleep(0.001)
        s.stop()
        t.join(5)
        board.faults.ack_delay_s = 0.0
        station.clock.sleep(2.0)
        assert not station.table.is_moving()
        # nowhere near the target (10 mm). Not a tighter bound: the waiting move_to sleeps the
        # instant clock 0.1 s (18 mm of travel) a poll while the stop's status round trip runs
        # in real time, so how far the table gets before the feed hold is the scheduler's
        assert encoder(station)[0] > 30_000
        assert errors and isinstance(errors[0], DeviceError)   # the stopped move_to said so
        s.move_to(140_000, 140_000)                   # and the station moves again after it
    finally:
        s.close()


def test_a_move_stopped_before_its_wait_begins_is_not_reported_as_arrived(stage, station, monkeypatch):
    """The stop halts the move and ends (its reset included) before move_to starts to wait:
    the wait then finds Idle and no target, yet the move did not arrive and must say so."""
    wait = stage.wait_idle

    def stop_then_wait(*a, **k):
        stage.stop()
        return wait(*a, **k)

    monkeypatch.setattr(stage, "wait_idle", stop_then_wait)
    with pytest.raises(StageStopped):
        stage.move_to(10_000, 10_000)
    assert tuple(encoder(station)) != pytest.approx((10_000, 10_000), abs=1)


def _catch(errors, fn, *args):
    try:
        fn(*args)
    except Exception as exc:
        errors.append(exc)


def test_stop_during_homing_resets_at_once(station):
    """GRBL answers no '?' and ignores a feed hold while homing: a soft reset is the first and
    only thing STOP sends then."""
    board = protocol_simgrbl.board_for(station, homing_lock=True)
    url = protocol_simgrbl.url_for(board)
    s = GrblStage(url, **FAST)
    try:
        s.connect()
        s.unlock()
        s.move_to(100_000, 100_000)
        errors = []
        t = threading.Thread(target=lambda: _catch(errors, s.home))
        t.start()
        deadline = time.monotonic() + 5
        while not s._homing and time.monotonic() < deadline:
            time.sleep(0.001)
        while "$H" not in board.received and time.monotonic() < deadline:
            time.sleep(0.001)
        sent = []
        write = s.link.write
        s.link.write = lambda data: (sent.append(bytes(data)), write(data))[1]
        s.stop()
        t.join(5)
        assert sent and sent[0] == b"\x18"
        assert not station.table.is_moving()
        assert errors and isinstance(errors[0], StageError)       # the homing ended, told
        assert s.status().state is StageState.ALARM             # ALARM:6: homing must be redone
    finally:
        s.close()
        protocol_simgrbl.release(url)


def test_a_feed_hold_left_on_is_told_before_a_move(stage, station):
    stage.feed_hold()
    with pytest.raises(StageError, match="feed hold.*Resume"):
        stage.move_to(10_000, 10_000)
    stage.resume()
    stage.move_to(10_000, 10_000)
    assert tuple(encoder(station)) == pytest.approx((10_000, 10_000), abs=1)


def test_emergency_stop_holds_then_resets_keeping_position(stage, station):
    stage.move_to(10_000, 10_000, wait=False)
    station.clock.sleep(0.1)
    stage.emergency_stop()
    assert not station.table.is_moving()
    st = stage.status()
    assert st.state is StageState.IDLE      # the hold finished before the reset: no alarm
    assert_in_sync(stage, station)
    assert tuple(encoder(station)) != pytest.approx((10_000, 10_000), abs=1000)
    stage.move_to(10_000, 10_000)


def test_stop_while_jogging_and_while_moving(stage, station):
    stage.jog(100_000, 0, 20_000)
    station.clock.sleep(0.2)
    stage.stop()
    assert not station.table.is_moving() and stage.status().state is StageState.IDLE
    stage.move_to(10_000, 10_000, wait=False)
    station.clock.sleep(0.1)
    stage.stop()
    assert not station.table.is_moving()
    assert_in_sync(stage, station)


def test_reset_during_motion_resyncs_before_the_next_move(stage, station, board):
    stage.move_to(10_000, 10_000, wait=False)
    station.clock.sleep(0.1)
    stage.reset()                                  # ALARM:3: position may be lost
    st = stage.status()
    assert st.state is StageState.ALARM
    assert_in_sync(stage, station)
    with pytest.raises(GrblAlarm) as ei:
        stage.move_to(20_000, 20_000)
    assert ei.value.code == 3
    stage.unlock()
    stage.move_to(20_000, 20_000)
    assert tuple(encoder(station)) == pytest.approx((20_000, 20_000), abs=1)


def test_controller_error_is_typed(stage):
    with pytest.raises(GrblError) as ei:
        stage._command("G5 X1")
    assert ei.value.code == 20 and "error:20" in str(ei.value)


# ---- connecting ------------------------------------------------------------------------------------

def test_a_board_that_answers_status_is_not_reset_on_connect(station, board):
    """No start-up message on open (grblHAL, native USB) but a status report to '?': GRBL is
    there. It is not soft-reset: a reset while it runs a move (here another program's) would
    raise ALARM:3 and lose the position."""
    url = protocol_simgrbl.url_for(station, reset=False)
    board.feed(b"G53 G0 X-100 Y-100\n")            # another client started a move
    board.tick()
    assert station.table.is_moving()
    s = GrblStage(url, **FAST)
    try:
        s.connect()
        assert s.link.banner_seq == 0                # no reset was sent
        assert s.status().state is StageState.MOVING
        s.wait_idle()
        assert tuple(encoder(station)) == pytest.approx((200_000, 200_000), abs=1)
        assert s.status().state is StageState.IDLE and s.status().message == ""
        s.move_to(1_000, 2_000)
        assert tuple(encoder(station)) == pytest.approx((1_000, 2_000), abs=1)
    finally:
        s.close()
        protocol_simgrbl.release(url)


def test_a_board_that_answers_nothing_is_soft_reset_on_connect(station, board):
    """Neither a start-up message nor a status report (here a hard-limit alarm, which answers
    nothing until reset): the connect soft-resets, as before."""
    board.faults.alarm_after_s, board.faults.alarm_code = 0.0, 1
    board.feed(b"G53 G0 X-100 Y-100\n")
    board.tick()
    station.clock.sleep(0.1)
    board.tick()
    assert board.critical
    url = protocol_simgrbl.url_for(station, reset=False)
    board.faults.stray_ok_after_reset = True      # tolerated: dropped before the first command
    s = GrblStage(url, **FAST)
    try:
        s.connect()
        assert s.link.banner_seq == 1
        assert s.status().state is StageState.ALARM
        s.unlock()
        s.move_to(1_000, 2_000)
        assert tuple(encoder(station)) == pytest.approx((1_000, 2_000), abs=1)
    finally:
        s.close()
        protocol_simgrbl.release(url)


def test_a_second_program_on_a_serial_device_is_told_it_is_busy():
    """A device (here a pseudo-terminal) is opened for one program only: a second one is told
    so, and does not reset the controller under the first."""
    import os
    import select

    import serial

    master, slave = os.openpty()
    first = serial.Serial(os.ttyname(slave), 115200, exclusive=True)
    try:
        with pytest.raises(DeviceNotFound, match="it is busy: another program holds it"):
            GrblStage(os.ttyname(slave), **FAST).connect()
        assert select.select([master], [], [], 0.3)[0] == []              # nothing reached the board
    finally:
        first.close()
        os.close(master)
        os.close(slave)


def test_silent_port_is_not_a_grbl_controller(station, board):
    board.faults.silent = True
    url = protocol_simgrbl.url_for(station)
    s = GrblStage(url, **FAST)
    with pytest.raises(DeviceNotFound, match="No GRBL controller"):
        s.connect()
    protocol_simgrbl.release(url)


@pytest.mark.parametrize("port", ["/dev/does-not-exist", "simgrbl://unregistered", "nosuchscheme://x"])
def test_unknown_port(port):
    with pytest.raises(DeviceNotFound):
        GrblStage(port, **FAST).connect()


def test_loopback_port_is_not_a_grbl_controller():
    with pytest.raises(DeviceNotFound):
        GrblStage("loop://", **FAST).connect()


def test_registered_as_stage_plugin(url, station):
    assert "grbl" in registry.discover("stage")
    res = registry.open_device("stage", "grbl", {"port": url, "baud": 115200, **FAST})
    try:
        assert not res.fell_back and isinstance(res.device, GrblStage)
        assert_in_sync(res.device, station)
    finally:
        res.device.close()


# ---- injected faults -------------------------------------------------------------------------------

def test_garbled_ack_times_out_then_recovers(stage, station, board):
    board.faults.garble_next_acks = 1
    with pytest.raises(DeviceTimeout):
        stage.move_to(50_000, 50_000)
    stage.move_to(60_000, 60_000)                 # realigned: next command works
    assert tuple(encoder(station)) == pytest.approx((60_000, 60_000), abs=1)


def test_late_ack_is_not_taken_for_the_next_command(stage, station, board):
    board.faults.ack_delay_s = 0.3                # just longer than the reply timeout
    with pytest.raises(DeviceTimeout):
        stage.move_to(50_000, 50_000)
    board.faults.ack_delay_s = 0.0
    stage.move_to(70_000, 80_000)
    assert tuple(encoder(station)) == pytest.approx((70_000, 80_000), abs=1)
    assert_in_sync(stage, station)


def test_late_error_is_not_taken_for_the_resync_ack(stage, board):
    board.faults.ack_delay_s = 0.3
    with pytest.raises(DeviceTimeout):
        stage._command("G5")              # its error:20 arrives after the timeout
    board.faults.ack_delay_s = 0.0
    stage.link.sync()                     # '$G' answers [GC:...] then ok: the late error is older
    assert stage._command("G21") == []


def test_dropped_ack(stage, station, board):
    board.faults.drop_next_acks = 1
    with pytest.raises(DeviceTimeout):
        stage.move_to(40_000, 40_000)
    stage.move_to(40_000, 40_000)
    assert_in_sync(stage, station)


def test_spontaneous_alarm_mid_move(stage, station, board):
    board.faults.alarm_after_s = 0.1
    t0 = time.monotonic()
    with pytest.raises(GrblAlarm) as ei:
        stage.move_to(1_000, 1_000)
    assert time.monotonic() - t0 < 30   # a guard against hangs, not a speed check
    assert ei.value.code == 1
    assert stage.status().state is StageState.ALARM
    stage.unlock()                                # resets first: ALARM:1 answers nothing before
    assert_in_sync(stage, station)


def test_disconnect_mid_move_then_reconnect(stage, station, board):
    board.faults.disconnect_after_s = 0.1
    with pytest.raises(DeviceDisconnected):
        stage.move_to(1_000, 1_000)
    assert stage.status().state is StageState.DISCONNECTED
    with pytest.raises(DeviceDisconnected):
        stage.move_to(2_000, 2_000)
    station.clock.sleep(1.0)                      # the board kept running the planned move
    stage.connect()                               # the open restarts it (ALARM:3 if still moving)
    assert_in_sync(stage, station)
    if stage.status().state is StageState.ALARM:
        stage.unlock()
    stage.move_to(2_000, 2_000)
    assert tuple(encoder(station)) == pytest.approx((2_000, 2_000), abs=1)


@pytest.mark.parametrize("seed", range(2))
def test_random_noise_on_the_line_never_hangs_or_loses_position(station, board, url, seed):
    board.faults.reseed(seed)
    s = GrblStage(url, **FAST)
    s.connect()
    try:
        board.faults.drop_rate, board.faults.garble_rate = 0.003, 0.003  # ~1 reply in 3 damaged
        board.faults.rx_drop_rate = 0.005                                 # and some commands
        rng = np.random.default_rng(seed)
        t0 = time.monotonic()
        outcomes = []
        for _ in range(6):
            x, y = rng.uniform(0, 300_000, 2)
            try:
                s.move_to(float(x), float(y))
                outcomes.append("ok")
            except DeviceError as exc:     # only typed errors
                outcomes.append(type(exc).__name__)
        assert time.monotonic() - t0 < 60   # a guard against hangs, not a speed check
        board.faults.drop_rate = board.faults.garble_rate = board.faults.rx_drop_rate = 0.0
        if s.link is None or s.link.dead is not None:
            s.connect()
        for _ in range(3):                  # a clean line recovers within a few calls
            try:
                s.move_to(12_345, 23_456)
                break
            except DeviceError:
                continue
        assert tuple(encoder(station)) == pytest.approx((12_345, 23_456), abs=1)
        assert_in_sync(s, station)
    finally:
        s.close()


@pytest.mark.parametrize("setting", [b"$13=1\n", b"$10=0\n", b"$10=3\n"])
def test_report_settings_inches_wpos_buffer(station, board, setting):
    board.feed(setting)           # reports in inches / as WPos / with the buffer field
    board.tick()
    url = protocol_simgrbl.url_for(station)
    s = GrblStage(url, **FAST)
    try:
        s.connect()
        assert_in_sync(s, station)
        s.move_to(123_456, 78_901)
        assert tuple(encoder(station)) == pytest.approx((123_456, 78_901), abs=1)
        assert_in_sync(s, station, tol=3.0)   # inch reports carry 4 decimals: 2.5 µm
    finally:
        s.close()
        protocol_simgrbl.release(url)


def test_a_released_jog_key_leaves_a_go_to_running(station, url):
    """A tap of an arrow key during a Go-to (the jog queued behind the move, then cancelled) is
    no stop of the move: it goes on to its target."""
    from ledloc_gui.hardware.stage_worker import StageController

    s = GrblStage(url, **FAST)
    s.connect()
    errors = []
    c = StageController(s, on_error=errors.append)
    c.start()
    try:
        c.move_to(10_000, 150_000, speed_um_s=5_000)          # 140 mm at 5 mm/s
        deadline = time.monotonic() + 10
        while not station.table.is_moving() and time.monotonic() < deadline:
            time.sleep(0.005)
        c.jog(-1000, 0, 5000)                                 # pressed: queued behind the move
        c.jog_cancel()                                        # released
        deadline = time.monotonic() + 30
        while np.hypot(*(encoder(station) - (10_000, 150_000))) > 5 and time.monotonic() < deadline:
            station.clock.sleep(1.0)
        assert np.hypot(*(encoder(station) - (10_000, 150_000))) <= 5, errors
        assert not errors
    finally:
        c.shutdown()
        s.close()


@pytest.mark.parametrize("held", ["Hold", "Tool"])
def test_stop_in_a_held_program_drops_it(stage, board, held):
    """A feed hold or grblHAL's tool change holds the program for a Resume: STOP must end it."""
    with board._cv:
        board.state = held
    sent = []
    write = stage.link.write
    stage.link.write = lambda d: (sent.append(bytes(d)), write(d))[1]
    try:
        stage.stop()
    finally:
        stage.link.write = write
        with board._cv:
            board.state = "Idle"
    assert b"\x18" in sent


def test_a_stop_while_homing_is_still_being_checked_drops_the_homing(station, monkeypatch):
    board = protocol_simgrbl.board_for(station, homing_lock=True)
    url = protocol_simgrbl.url_for(board)
    s = GrblStage(url, **FAST)
    try:
        s.connect()
        ready = s._ready

        def ready_then_stop(*a, **k):
            st = ready(*a, **k)
            s.stop()
            return st

        monkeypatch.setattr(s, "_ready", ready_then_stop)
        with pytest.raises(StageStopped):
            s.home()
        assert "$H" not in board.received
    finally:
        s.close()
        protocol_simgrbl.release(url)


# ---- status queries ----------------------------------------------------------------------------------

@pytest.fixture
def real_time():
    """A station, its simulated controller and a connected driver in real time: rates, and a
    report's age, are real time (under a virtual clock the driver shares no reports)."""
    from ledloc_gui.hardware.sim.clock import RealClock
    from ledloc_gui.hardware.sim.station import SimStation

    station = SimStation("ideal", seed=0, clock=RealClock())
    board = protocol_simgrbl.board_for(station)
    url = protocol_simgrbl.url_for(station)
    s = GrblStage(url, **FAST)
    s.connect()
    yield station, board, s
    s.close()
    protocol_simgrbl.release(url)


def test_readout_poller_and_move_share_one_status_stream(real_time):
    """The GUI's readout, the driver's own poller and a move's wait each want reports; together
    they send GRBL one '?' at a time near 10 Hz (DESIGN: 5-10 Hz), and the readout still learns
    the position while the table moves, stamped with the moment the report describes."""
    from ledloc_gui.hardware.stage_worker import StageController

    station, board, s = real_time
    seen = []
    c = StageController(s, on_status=lambda st: seen.append((time.monotonic(), st)))
    c.start()
    try:
        t0 = time.monotonic()
        s.move_to(190_000, 150_000, speed_um_s=20_000)         # 40 mm at 20 mm/s: about 2 s
        time.sleep(0.5)
        t1 = time.monotonic()
    finally:
        c.shutdown()
    n = sum(t0 <= q <= t1 for q in list(board.queries))
    assert n / (t1 - t0) <= 12, f"{n} queries in {t1 - t0:.2f} s"      # each reader alone: 25-30 Hz
    moving = [(t, st) for t, st in seen if t0 <= t <= t1 and st.state is StageState.MOVING]
    assert len(moving) >= 3                                    # the readout saw the move
    at = [st.at for t, st in moving]
    assert None not in at and at == sorted(at)                 # each readout stamped when it was read
    assert tuple(encoder(station)) == pytest.approx((190_000, 150_000), abs=1.0)


def test_a_report_from_before_a_command_is_not_reused(real_time):
    """A reader content with a recent report never gets one from before a move was sent: the
    readout says Moving right after the move's ack, not the Idle of a moment ago."""
    station, board, s = real_time
    assert s.status().state is StageState.IDLE
    s.move_to(200_000, 150_000, wait=False)
    assert s.status().state is StageState.MOVING


def test_a_query_right_behind_a_move_line_is_not_taken_for_after_its_ack(real_time):
    """Another reader's '?' that goes out just behind the move's line is answered before the
    line is parsed (GRBL answers real-time bytes at once): its report shows the table Idle at
    the start, and must not be handed out after the move's ok."""
    station, board, s = real_time
    link = s.link
    orig = link._write

    def write(data, changes):
        orig(data, changes)
        if data.startswith(b"G21 G90 G53"):
            link.poke_status()            # a '?' right behind the line on the wire
    link._write = write
    s.move_to(200_000, 150_000, speed_um_s=20_000, wait=False)
    assert s.status().state is StageState.MOVING


def test_a_held_key_jogs_in_short_steps(real_time):
    """GRBL's jogging guide: each step lasts dt > v²/(2·a·(N − 1)) in mm and s, at least 50 ms,
    so little is queued ahead of the table (a lost connection runs what is queued)."""
    station, board, s = real_time
    s.jog_continuous(1, 0, 10_000)                        # 10 mm/s
    time.sleep(0.6)
    s.jog_stop()
    steps = [ln for ln in board.received if ln.startswith("$J=")]
    xs = [float(ln.split("X")[1].split()[0]) for ln in steps]
    assert len(steps) >= 5 and max(np.diff(xs)) <= 0.5 + 1e-6          # 0.5 mm: 50 ms at 10 mm/s


def test_a_stop_after_the_worker_let_a_go_to_through_still_drops_it(real_time):
    """As on the simulated table (test_stage_worker): a STOP between the stage worker's queue
    and the driver's own check drops the Go-to; GRBL is sent no move."""
    from ledloc_gui.hardware.stage_worker import StageController

    station, board, s = real_time
    gate, entered = threading.Event(), threading.Event()
    real = s.move_to

    def held_up(*a, **k):
        entered.set()
        gate.wait(5)
        return real(*a, **k)
    s.move_to = held_up
    errors = []
    c = StageController(s, on_error=errors.append)
    c.start()
    try:
        c.move_to(200_000, 150_000)
        assert entered.wait(5)
        c.stop_now()
        gate.set()
        time.sleep(0.5)
        assert not any(ln.startswith("G21 G90 G53 G0") for ln in board.received), board.received
        assert tuple(encoder(station)) == pytest.approx((150_000, 150_000), abs=1.0) and not errors
    finally:
        c.shutdown()


def test_an_unplugged_port_is_told_in_words_not_pyserials_guess():
    import serial

    from ledloc_gui.hardware.grbl.link import _why_gone

    said = _why_gone(serial.SerialException("device reports readiness to read but returned no data "
                                            "(device disconnected or multiple access on port?)"))
    assert said.startswith("the device is gone") and "?" not in said
    assert _why_gone(OSError(5, "Input/output error")).startswith("the device is gone")
    assert _why_gone(ValueError("something else.")) == "something else"
