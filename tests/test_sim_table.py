"""The simulated table: trapezoidal moves, positioning error, limits, stop."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ledloc_gui.hardware.errors import StageAlarm, StageError, TravelLimitError
from ledloc_gui.hardware.sim.clock import VirtualClock
from ledloc_gui.hardware.sim.motion import Segment, move_time
from ledloc_gui.hardware.sim.table import SimTable, TableParams

V, A = 500_000.0, 5_000_000.0


def table(**kw):
    return SimTable(TableParams(**kw), VirtualClock(), seed=3)


def test_move_time_short_move_is_triangular_long_move_cruises():
    # short: never reaches 500 mm/s; t = 2 sqrt(L / a)
    assert move_time(10_000, V, A) == pytest.approx(2 * np.sqrt(10_000 / A))
    # long: L / v + v / a
    assert move_time(200_000, V, A) == pytest.approx(200_000 / V + V / A)
    # the two agree at the boundary L = v² / a
    L = V * V / A
    assert move_time(L, V, A) == pytest.approx(2 * np.sqrt(L / A))


def test_table_move_takes_the_trapezoid_time_and_arrives():
    tb = table(repeatability_um=0.0, ringing_um=0.0)
    t0 = tb.clock.now()
    d = tb.move_to(250_000, 150_000)
    assert d == pytest.approx(move_time(100_000, V, A))
    assert tb.is_moving()
    tb.wait_idle()
    assert tb.clock.now() - t0 == pytest.approx(d)
    assert np.allclose(tb.encoder(), [250_000, 150_000])
    assert np.allclose(tb.true_position(), [250_000, 150_000])


def test_speed_is_limited_and_profile_is_continuous():
    tb = table()
    tb.move_to(160_000, 150_000, speed_um_s=100_000)
    ts = np.linspace(tb.clock.now(), tb.motion_end_time, 400)
    xs = np.array([tb.commanded(t)[0] for t in ts])
    vs = np.array([tb.speed(t) for t in ts])
    assert vs.max() == pytest.approx(100_000, rel=1e-6)
    assert np.all(np.diff(xs) >= -1e-9)           # never goes backwards
    assert np.max(np.abs(np.diff(vs))) <= A * (ts[1] - ts[0]) * 1.01   # acceleration bounded


def test_positioning_error_statistics_match_the_repeatability():
    tb = table(repeatability_um=2.0, ringing_um=0.0, encoder_resolution_um=0.1)
    errs = []
    for k in range(400):
        x = 150_000 + (k % 2) * 5_000
        tb.move_to(x, 150_000)
        tb.wait_idle()
        assert np.allclose(tb.encoder(), [x, 150_000])  # the encoder says it arrived
        errs.append(tb.true_position() - np.array([x, 150_000]))
    e = np.array(errs)
    assert np.all(np.abs(e) <= 2.0 + 1e-9)        # ± bound
    assert np.std(e, axis=0) == pytest.approx([1.0, 1.0], rel=0.15)   # bound ≈ 2σ
    assert np.all(np.abs(e.mean(0)) < 0.25)


def test_lead_error_is_repeatable_bounded_and_smooth():
    tb = table(repeatability_um=0.0, accuracy_um=2.0, ringing_um=0.0)
    errs = {}
    for x in (100_000, 180_000, 100_000, 180_000, 100_003):
        tb.move_to(x, 150_000)
        tb.wait_idle()
        errs.setdefault(x, []).append(tb.true_position() - np.array([x, 150_000]))
    assert np.allclose(errs[100_000][0], errs[100_000][1])       # repeatable at the same place
    assert not np.allclose(errs[100_000][0], errs[180_000][0])   # differs far away
    assert np.hypot(*(errs[100_003][0] - errs[100_000][0])) < 0.01   # a 3 µm move barely sees it
    xs = np.linspace(0, 300_000, 2001)
    field = np.array([tb.lead_error(np.array([x, x])) for x in xs])
    assert np.abs(field).max() <= 2.0 + 1e-9 and np.abs(field).max() > 1.0


def test_backlash_offsets_true_position_by_direction():
    tb = table(repeatability_um=0.0, ringing_um=0.0, backlash_um=4.0)
    tb.move_to(160_000, 150_000)
    tb.wait_idle()
    fwd = tb.true_position()[0] - 160_000
    tb.move_to(155_000, 150_000)
    tb.wait_idle()
    back = tb.true_position()[0] - 155_000
    assert fwd == pytest.approx(-2.0) and back == pytest.approx(2.0)


def test_encoder_is_quantised():
    tb = table(repeatability_um=0.0, encoder_resolution_um=0.5)
    tb.move_to(150_000.3, 150_000.0)
    tb.wait_idle()
    assert tb.encoder()[0] == pytest.approx(150_000.5)


@pytest.mark.parametrize("x,y", [(-1.0, 0.0), (300_000.5, 10.0), (5.0, -0.1), (1e6, 1e6)])
def test_moves_outside_travel_are_refused_and_nothing_moves(x, y):
    tb = table()
    before = tb.encoder().copy()
    with pytest.raises(TravelLimitError, match="outside the table travel"):
        tb.move_to(x, y)
    assert not tb.is_moving()
    assert np.allclose(tb.encoder(), before)


def test_stop_brakes_at_rated_deceleration():
    tb = table(repeatability_um=0.0, ringing_um=0.0)
    tb.move_to(290_000, 150_000)
    tb.clock.sleep(0.2)
    v = tb.speed()
    x = tb.commanded()[0]
    tb.stop()
    tb.wait_idle()
    assert tb.commanded()[0] == pytest.approx(x + v * v / (2 * A))
    assert tb.commanded()[0] < 290_000


def test_hold_and_resume_reach_the_target():
    tb = table(repeatability_um=0.0, ringing_um=0.0)
    tb.move_to(200_000, 150_000)
    tb.clock.sleep(0.05)
    tb.hold()
    tb.wait_idle()
    assert tb.held and tb.commanded()[0] < 200_000
    tb.resume()
    tb.wait_idle()
    assert tb.commanded()[0] == pytest.approx(200_000)


def test_busy_and_alarm_are_refused():
    tb = table()
    tb.move_to(200_000, 150_000)
    with pytest.raises(StageError, match="still moving"):
        tb.move_to(100_000, 150_000)
    tb.abort("reset during motion")
    with pytest.raises(StageAlarm):
        tb.move_to(100_000, 150_000)
    tb.home()
    tb.wait_idle()
    assert np.allclose(tb.encoder(), [300_000, 300_000]) and tb.homed


def test_settle_ringing_decays_within_settle_time():
    tb = table(repeatability_um=0.0, ringing_um=3.0, settle_s=0.03)
    tb.move_to(250_000, 150_000)
    tb.wait_idle(settle=False)
    assert not tb.is_settled()
    early = abs(tb.true_position(tb.clock.now() + 0.001)[0] - 250_000)
    tb.wait_idle(settle=True)
    assert tb.is_settled()
    late = abs(tb.true_position()[0] - 250_000)
    assert early > 1.0 and late < 0.1


@settings(max_examples=60, deadline=None)
@given(L=st.floats(1.0, 3e5), v0=st.floats(0.0, 5e5), vmax=st.floats(1e3, 5e5))
def test_segment_ends_at_its_length_at_rest(L, v0, vmax):
    seg = Segment(np.zeros(2), np.array([1.0, 0.0]), L, 0.0, v0, vmax, A)
    s, v = seg.s_v(seg.t_end)
    assert s == pytest.approx(L, rel=1e-9, abs=1e-6) and v == pytest.approx(0.0, abs=1e-6)
    ts = np.linspace(0, seg.t_end, 50)
    ss = [seg.s_v(t)[0] for t in ts]
    assert np.all(np.diff(ss) >= -1e-6) and max(ss) <= L * (1 + 1e-9) + 1e-6
