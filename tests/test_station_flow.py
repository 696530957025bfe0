"""The station end to end on the simulated station with an instant clock: calibration flow,
S-order runs, wafer swap and drift watch, cancel, lost chips, alarms; nothing lost."""

import numpy as np
import pytest

from ledloc_gui.core.station.control import CancelToken, Cancelled
from ledloc_gui.core.station.positioning import ChipLost
from ledloc_gui.hardware.errors import StageAlarm
from stationhelpers import make_station


def test_calibration_flow_on_default_finds_alpha_and_verifies(tmp_path):
    st, sim = make_station(tmp_path)
    steps = []
    res = st.calibrate(progress=lambda p: steps.append(p.step))
    truth = sim.truth_params()
    assert res.step1.params["alpha_deg"] == pytest.approx(truth["alpha_deg"], abs=0.01)
    assert res.step1.params["scale_um_per_px"] == pytest.approx(truth["scale_um_per_px"], rel=5e-4)
    assert len(res.verification1.errors_um) == 25
    assert res.passed and res.final_verification.max_error_um <= 2.0
    assert res.step2 is None and "not needed" in res.decisions[1]
    # the check of step 1 is named so: the verification is a later step, on other chips
    assert res.decisions[1].startswith("The check of step 1 on other chips: max error")
    assert any("Verification: chip 25 of 25" in s for s in steps)
    assert st.profiles.active_file() is not None and st.calibrated
    runs = st.results.runs(kind="calibration")
    assert runs[0].status == "ok" and len(st.results.run(runs[0].id).chips) == 25


def test_track_method_needs_no_wafer_regularity(tmp_path):
    st, sim = make_station(tmp_path, seed=5)
    sim.wafer.pos[:] += np.random.default_rng(0).normal(0, 40, sim.wafer.pos.shape)   # a badly stretched membrane
    res = st.calibrate(method="track", track_k=4)
    assert res.step1.params["alpha_deg"] == pytest.approx(sim.truth_params()["alpha_deg"], abs=0.01)


def test_s_order_run_shows_the_papers_error_pattern_before_calibration(tmp_path):
    st, sim = make_station(tmp_path, "ideal", alpha_deg=2.78)
    run = st.position_run(5)
    e, uv = run.errors_um, run.uv_px
    # Table 1 of the paper: e_x grows from the top row to the bottom, e_y falls from left to right
    assert e[uv[:, 1] < -150, 0].mean() < 0 < e[uv[:, 1] > 150, 0].mean()
    assert e[uv[:, 0] < -150, 1].mean() > 0 > e[uv[:, 0] > 150, 1].mean()
    assert all(r.success for r in run.results)
    d = st.drift_status()
    # no calibration to drift: the station says how far the nominal scale is off, and to calibrate
    assert d.recalibrate and "Not calibrated" in d.message and "drifted" not in d.message
    assert abs(d.alpha_drift_deg - 2.78) < 0.05 and "Calibrate the station" in d.message


def test_a_run_of_the_chips_far_from_the_point_stays_within_the_budget_after_calibration(tmp_path):
    """The paper's Fig. 21 on the paper's camera (alpha 2.78°, beta 0.18°, gamma 0.60°): the
    chips farthest from the localization point, where a map's errors grow most."""
    st, sim = make_station(tmp_path, "paper", width=1280, height=1024)
    st.calibrate()
    grid = st.position_run(3)
    far = st.position_run(3, far=True)
    assert far.far and not grid.far
    r_far, r_grid = np.hypot(*far.uv_px.T), np.hypot(*grid.uv_px.T)
    assert r_far.min() > np.median(r_grid), "farther out than a run over the field"
    assert far.max_error_um < st.systematic_error_um
    runs = st.results.runs(kind="positioning")
    assert [r.summary["far"] for r in runs[:2]] == [True, False], "the record says which chips were run"


@pytest.mark.parametrize("when", ["in the settle after a move", "while the next move is being sent",
                                  "as the job reads the stage's halt count"])
def test_a_stop_between_a_jobs_moves_is_the_last_move(tmp_path, monkeypatch, when):
    """A STOP that lands after a move (in its settle) or just as the next one is asked for: the
    table must not set off again (the job's next move is dropped, and the job ends cancelled)."""
    from ledloc_gui.core.station.positioning import Timings

    st, sim = make_station(tmp_path)
    pos = st.positioner()
    token = CancelToken()
    token.on_cancel.append(st.stage.stop)
    x0, y0 = st.stage.position()
    out, home = (x0 + 5000.0, y0), (x0, y0)
    if when.startswith("in the settle"):
        real_sleep = sim.clock.sleep
        st.ctx.settings.settle_s = 0.123

        def settle_then_stop(s):
            real_sleep(s)
            if s == 0.123:                     # the settle, not the waits of the move itself
                token.cancel()
        monkeypatch.setattr(sim.clock, "sleep", settle_then_stop)
        pos._move(*out, Timings(), token)
    elif when.startswith("as the job reads"):
        pos._move(*out, Timings(), token)
        real_marks = type(st.stage).halt_marks

        def stop_then_count(self):
            # the STOP lands just before the count is read: the count holds it, so only the
            # look at the token after the count can see it (read before the count, it would miss it)
            token.cancel()
            return real_marks(self)
        monkeypatch.setattr(type(st.stage), "halt_marks", stop_then_count)
    else:
        pos._move(*out, Timings(), token)
        real_move = type(st.stage).move_to

        def stop_as_it_is_sent(self, *a, **k):
            token.cancel()                     # after the job looked at its token
            return real_move(self, *a, **k)
        monkeypatch.setattr(type(st.stage), "move_to", stop_as_it_is_sent)
    with pytest.raises(Cancelled):
        pos._move(*home, Timings(), token)
    sim.clock.sleep(5.0)
    assert st.stage.position() == pytest.approx(out, abs=1.0), "the table stayed where the STOP found it"


def test_a_stop_during_the_last_chip_keeps_the_table_there_and_the_run_is_cancelled(tmp_path, monkeypatch):
    """The move back to where the run started is a move of the job too: a STOP before it is
    the last move, and the run is recorded as cancelled, not ok."""
    st, sim = make_station(tmp_path)
    token = CancelToken()
    real_centre = type(st.positioner()).centre
    seen = []

    def centre_then_stop(self, *a, **k):
        r = real_centre(self, *a, **k)
        seen.append(r)
        if len(seen) == 4:                       # the last chip of a 2 x 2 run is checked
            token.cancel()
        return r
    monkeypatch.setattr(type(st.positioner()), "centre", centre_then_stop)
    with pytest.raises(Cancelled):
        st.position_run(2, cancel=token)
    where = st.stage.position()
    sim.clock.sleep(5.0)
    assert st.stage.position() == pytest.approx(where, abs=1.0)
    assert np.hypot(*(np.asarray(where) - seen[-1].final_um)) < 5, "still at the last chip"
    assert st.results.runs(kind="positioning")[0].status == "cancelled"


def test_errors_before_calibration_are_the_tables_not_turned_by_the_map(tmp_path):
    """Table 1's errors are e = s·(u, v) − w with w the table's true displacement. Read through
    the nominal map (itself off by α) they would come out turned by −α: here up to 8 µm."""
    st, sim = make_station(tmp_path, "ideal", alpha_deg=2.78)
    run = st.position_run(5)
    s = sim.camera.scale_um_per_px
    a = np.deg2rad(sim.camera.alpha_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    p = s * run.uv_px
    truth = p - p @ rot.T                          # e = p − R(α)·p
    assert np.abs(truth).max() > 100               # errors worth turning
    assert np.abs(run.errors_um - truth).max() < 1.5
    # the paper's own estimator then finds α from them (read turned, it found 0)
    from ledloc_gui.core.calibration import fit

    res = fit(run.uv_px, p - run.errors_um, "paper", scale_um_per_px=s, systematic_error_um=6.0)
    assert res.params["alpha_deg"] == pytest.approx(2.78, abs=0.05)


def test_wafer_swap_is_noticed_by_the_drift_watch_and_the_flow_recovers(tmp_path):
    st, sim = make_station(tmp_path, seed=11)
    st.calibrate()
    run = st.position_run(5)
    assert not st.drift_status().recalibrate and run.max_error_um < 2.5
    change = sim.wafer_swap()
    assert abs(change["alpha_change_deg"]) > 0.5
    after = st.position_run(5)
    status = st.drift_status()
    assert status.recalibrate and "Recalibrate" in status.message
    # the window still holds some chips from before the swap, so the estimate lags the change
    assert np.sign(status.alpha_drift_deg) == np.sign(change["alpha_change_deg"])
    assert abs(status.alpha_drift_deg) > 0.5 * abs(change["alpha_change_deg"])
    assert after.max_error_um > 10
    res = st.calibrate()
    assert res.passed
    assert res.final.params["alpha_deg"] == pytest.approx(sim.truth_params()["alpha_deg"], abs=0.01)
    assert st.position_run(5).max_error_um < 2.5


def _cancel_when(token, needle):
    def progress(p):
        if needle in p.step:
            token.cancel()
    return progress


@pytest.mark.parametrize("needle", ["Looking for", "Centring calibration chip 3", "Verification: chip 7"])
def test_cancel_in_the_middle_stops_the_table_and_keeps_the_previous_profile(tmp_path, needle):
    st, sim = make_station(tmp_path, seed=2)
    st.calibrate()
    before = st.profiles.active_file().read_text()
    token = CancelToken()
    with pytest.raises(Cancelled):
        st.calibrate(progress=_cancel_when(token, needle), cancel=token)
    assert not sim.table.is_moving()
    assert st.profiles.active_file().read_text() == before
    assert [r.status for r in st.results.runs(kind="calibration")] == ["cancelled", "ok"]


def test_cancel_a_positioning_run_records_what_was_done(tmp_path):
    st, sim = make_station(tmp_path, seed=2)
    token = CancelToken()
    with pytest.raises(Cancelled):
        st.position_run(5, progress=_cancel_when(token, "chip 4 of"), cancel=token)
    run = st.results.runs(kind="positioning")[0]
    assert run.status == "cancelled" and len(st.results.run(run.id).chips) == 3


def test_a_chip_that_goes_missing_ends_in_a_clear_error_and_nothing_saved(tmp_path):
    st, sim = make_station(tmp_path, seed=4)

    def vanish(p):
        if "Centring calibration chip 2" in p.step:
            # every chip near the second target disappears (picked up, blown away)
            sim.wafer.missing[:] = True

    with pytest.raises(ChipLost, match="No usable chip"):
        st.calibrate(progress=vanish)
    assert st.profiles.active_file() is None
    assert st.results.runs(kind="calibration")[0].status == "failed"


def test_a_table_alarm_mid_run_ends_cleanly(tmp_path):
    st, sim = make_station(tmp_path, seed=6)
    st.calibrate()
    before = st.profiles.active_file().read_text()

    def alarm(p):
        if "Verification: chip 3" in p.step:
            sim.table.abort("hard limit")

    with pytest.raises(StageAlarm):
        st.calibrate(progress=alarm)
    assert st.profiles.active_file().read_text() == before
    assert st.results.runs(kind="calibration")[0].status == "failed"


def test_error_budget_from_measured_repeatability(tmp_path):
    st, sim = make_station(tmp_path, "paper", seed=1)
    b, img, tab = st.measure_budget(frames=6, returns=6)
    assert 0.1 < img.sigma_px < 0.5         # the paper's station: about 0.5 px repeatability (range)
    assert 0.0 <= tab.sigma_um < 2.0
    assert 4.0 < b.systematic_error_um < 9.0   # the paper says about 6 µm
    assert st.systematic_error_um == b.systematic_error_um
    again, _ = make_station(tmp_path, "paper", seed=1)
    assert again.systematic_error_um == pytest.approx(b.systematic_error_um), "the measured budget is kept"


def test_a_chip_grid_the_field_cannot_hold_is_refused(tmp_path):
    st, _ = make_station(tmp_path, width=300, height=240)
    with pytest.raises(ValueError, match="usable chips"):
        st.position_run(5)


@pytest.mark.parametrize("needle", ["Still frame 3", "Out and back 2"])
def test_cancel_during_the_error_budget_stops_and_keeps_the_old_budget(tmp_path, needle):
    st, sim = make_station(tmp_path, seed=8)
    before = st.systematic_error_um
    token = CancelToken()
    with pytest.raises(Cancelled):
        st.measure_budget(frames=5, returns=5, progress=_cancel_when(token, needle), cancel=token)
    assert not sim.table.is_moving()
    assert st.systematic_error_um == before and st.profiles.load_budget() is None


def test_a_pattern_the_tilts_explain_is_solved_even_within_a_loose_budget(tmp_path):
    st, sim = make_station(tmp_path, "paper", seed=1, width=1280, height=1024)
    st.systematic_error_um = 9.0            # loose: the check alone would pass
    res = st.calibrate()
    assert res.verification1.max_error_um <= 9.0
    assert res.step2 is not None and "show a pattern" in res.decisions[1]
    assert res.verification2.max_error_um < res.verification1.max_error_um


def test_big_chips_verify_on_the_grid_their_field_holds(tmp_path):
    # 35 mil chips at the paper's scale: after the collection and the check, fewer than 25 chips
    # of the field are unused, so the second verification takes a smaller grid and says why
    st, sim = make_station(tmp_path, "paper", seed=0, width=1280, height=1024, chip="35mil")
    res = st.calibrate()
    assert len(res.verification1.errors_um) == 25
    assert res.step2 is not None
    n2 = len(res.verification2.errors_um)
    assert 9 <= n2 < 25 and int(np.sqrt(n2)) ** 2 == n2
    assert any("that no earlier step used" in d for d in res.decisions)
    used = np.array(res.uv_px[:-n2])
    d = np.linalg.norm(res.verification2.uv_px[:, None] - used[None], axis=2)
    assert d.min() > 10                          # none of them used before


def test_the_budget_bounds_each_axis_as_the_papers_six_micrometres_do():
    from ledloc_gui.core.station.calibration_flow import Verification

    def v(errors):
        e = np.array(errors, float)
        return Verification([], e, np.zeros_like(e))

    corner = v([[1.0, -1.0], [0.2, 0.3]])          # 1.41 µm long, 1 µm on each axis
    assert corner.within(1.0) and corner.max_error_um > 1.0
    assert not v([[1.01, 0.0]]).within(1.0)
