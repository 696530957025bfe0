"""The stage controller: queued moves off the caller's thread, STOP that skips the queue."""

import threading

import pytest

from ledloc_gui.hardware.errors import TravelLimitError
from ledloc_gui.hardware.sim.clock import RealClock
from ledloc_gui.hardware.sim.stage import SimStage
from ledloc_gui.hardware.sim.station import SimStation
from ledloc_gui.hardware.stage_worker import StageController


@pytest.fixture
def ctl():
    # real time: a thread racing a virtual clock could finish a "long" move before STOP arrives
    stage = SimStage(SimStation("ideal", seed=0, clock=RealClock()))
    stage.connect()
    errors, statuses = [], []
    c = StageController(stage, statuses.append, errors.append)
    c.errors, c.statuses = errors, statuses
    c.start()
    yield c
    assert c.shutdown(2.0)


def wait_for(cond, timeout=5.0):
    ev = threading.Event()
    for _ in range(int(timeout / 0.01)):
        if cond():
            return True
        ev.wait(0.01)
    return cond()


def test_moves_run_in_order_on_the_worker(ctl):
    ctl.move_to(151_000, 150_000)
    ctl.move_to(151_000, 152_000)
    assert wait_for(lambda: ctl.stage.position() == pytest.approx((151_000, 152_000)) and
                    ctl.stage.status().state.value == "idle")
    assert wait_for(lambda: len(ctl.statuses) > 0)
    assert ctl.errors == []


def test_travel_is_checked_before_anything_is_queued(ctl):
    with pytest.raises(TravelLimitError):
        ctl.move_to(-10, 0)


def test_stop_now_drops_queued_moves(ctl):
    ctl.move_to(250_000, 150_000, speed_um_s=1_000)   # long and slow
    for k in range(5):
        ctl.move_to(100_000 + k, 100_000)
    assert wait_for(lambda: ctl.stage.status().state.value == "moving")
    ctl.stop_now()
    assert wait_for(lambda: ctl.stage.status().state.value == "idle")
    x, y = ctl.stage.position()
    assert 150_000 < x < 151_000 and y == pytest.approx(150_000)
    ev = threading.Event()
    ev.wait(0.2)
    assert ctl.stage.position() == pytest.approx((x, y)), "nothing queued before STOP runs after it"


def test_errors_reach_the_callback_in_plain_words(ctl):
    ctl.stage.table.abort("reset during motion")
    ctl.jog(100, 0, 1000)
    assert wait_for(lambda: ctl.errors)
    assert "alarm" in ctl.errors[0].lower()


def test_hold_stops_a_running_move_at_once_and_resume_finishes_it(ctl):
    ctl.move_to(150_000, 160_000, speed_um_s=2_000)   # 5 s
    assert wait_for(lambda: ctl.stage.status().state.value == "moving")
    ctl.call("hold", "feed_hold")                     # not queued behind the move
    assert wait_for(lambda: ctl.stage.status().state.value == "hold", timeout=1.0)
    y0 = ctl.stage.position()[1]
    threading.Event().wait(0.3)
    assert ctl.stage.position()[1] == pytest.approx(y0) and y0 < 155_000
    ctl.call("resume", "resume")
    assert wait_for(lambda: ctl.stage.position()[1] > y0 + 100)
    ctl.stop_now()
    assert ctl.errors == []


def test_a_move_cut_short_by_stop_is_not_reported_as_a_fault():
    from ledloc_gui.hardware.grbl import GrblStage

    stage = GrblStage(port=None)           # GRBL over the in-process simulated controller
    stage.connect()
    errors = []
    c = StageController(stage, None, errors.append)
    c.start()
    try:
        c.move_to(150_000, 170_000, speed_um_s=2_000)
        assert wait_for(lambda: c.last_status is not None and c.last_status.state.value == "moving")
        c.stop_now()
        assert wait_for(lambda: c.stage.status().state.value in ("idle", "alarm"))
        threading.Event().wait(0.3)
        assert errors == [], "the operator's own STOP is no fault"
    finally:
        c.shutdown(2.0)


def test_a_stop_is_followed_by_a_readout_without_waiting_for_the_next_poll(monkeypatch):
    import ledloc_gui.hardware.stage_worker as sw

    monkeypatch.setattr(sw, "POLL_INTERVAL_S", 30.0)     # the regular readout would be far off
    stage = SimStage(SimStation("ideal", seed=0, clock=RealClock()))
    stage.connect()
    c = StageController(stage)
    c.start()
    try:
        assert wait_for(lambda: c.track.newest_time is not None)
        first = c.track.newest_time
        c.stop_now()
        assert wait_for(lambda: c.track.newest_time != first, timeout=5.0)
    finally:
        assert c.shutdown(2.0)


def test_a_stop_after_the_queue_let_a_move_through_still_drops_it(ctl):
    """The window between the worker taking a move from its queue and the stage starting it:
    a STOP there drops the move (it was asked for before the STOP), the table stays."""
    import time

    gate, entered = threading.Event(), threading.Event()
    real = ctl.stage.move_to

    def held_up(*a, **k):                     # the worker has passed its own check, and waits here
        entered.set()
        gate.wait(5)
        return real(*a, **k)
    ctl.stage.move_to = held_up
    before = ctl.stage.position()
    ctl.move_to(160_000, 150_000)
    assert entered.wait(5)
    ctl.stop_now()
    gate.set()
    time.sleep(0.3)
    assert ctl.stage.position() == pytest.approx(before) and not ctl.stage.table.is_moving()
    assert ctl.errors == [], "dropped by the operator's own STOP: no fault"
    ctl.move_to(151_000, 150_000)             # asked for after the STOP: it runs
    assert wait_for(lambda: ctl.stage.position() == pytest.approx((151_000, 150_000)))


def test_a_stop_while_a_go_to_waits_for_the_motion_before_drops_it(ctl):
    """A Go-to queued behind a jog waits for the jog to end; STOP then ends both."""
    import time

    ctl.jog(-100_000, 0, 5_000)                             # 20 s of jog
    assert wait_for(lambda: ctl.stage.table.is_moving())
    ctl.move_to(160_000, 150_000)
    time.sleep(0.2)                                         # the Go-to is waiting for the jog
    ctl.stop_now()
    assert wait_for(lambda: not ctl.stage.table.is_moving())
    time.sleep(0.3)
    x, y = ctl.stage.position()
    assert x < 150_000 and not ctl.stage.table.is_moving(), "the Go-to did not run after STOP"


def test_a_stop_drops_a_homing_asked_for_before_it(ctl):
    import time

    gate, entered = threading.Event(), threading.Event()
    real = ctl.stage.home

    def held_up():
        entered.set()
        gate.wait(5)
        return real()
    ctl.stage.home = held_up
    before = ctl.stage.position()
    ctl.home()
    assert entered.wait(5)
    ctl.stop_now()
    gate.set()
    time.sleep(0.3)
    assert ctl.stage.position() == pytest.approx(before) and not ctl.stage.table.is_moving()
