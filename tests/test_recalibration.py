"""The guided recalibration's stages headless: order, redo, save only when verified, the
report, what each parameter's uncertainty means at the field edge, and the guide chip."""

import json

import numpy as np
import pytest

from ledloc_gui.core.calibration import fit
from ledloc_gui.core.calibration.report import edge_effects
from ledloc_gui.core.station.drift import DriftStatus, where_to_recalibrate
from ledloc_gui.core.station.focus import focus_reading
from ledloc_gui.core.station.recalibration import Recalibration
from stationhelpers import make_station


def test_stages_run_in_order_and_a_redo_clears_the_later_ones(tmp_path):
    st, sim = make_station(tmp_path, seed=4)
    rc = Recalibration(st, frames=4, returns=4)
    with pytest.raises(RuntimeError, match="collect the chips first"):
        rc.solve()
    rc.measure_image()
    rc.measure_table()
    assert rc.budget_source == "measured now" and rc.budget_um == rc.budget.systematic_error_um
    rc.collect()
    with pytest.raises(RuntimeError, match="verify the calibration before saving"):
        rc.save()
    sol = rc.solve()
    assert rc.done("solve") and len(sol.check.errors_um) == 25
    rc.measure_table()                 # the budget again: everything after it is stale
    assert not rc.done("collect") and rc.solution is None and rc.image is not None


def test_save_only_after_a_passing_verification_and_the_report(tmp_path):
    st, sim = make_station(tmp_path, seed=9)
    sim.wafer_swap()
    rc = Recalibration(st, frames=4, returns=4)
    rc.collect()                       # with the stored (default) budget
    assert rc.budget_source == "the recipe's default"
    rc.solve()
    v = rc.verify()
    used = {tuple(np.round(r.uv_px, 3)) for r in rc.solution.check.results}
    assert not used & {tuple(np.round(r.uv_px, 3)) for r in v.results}, "the final check uses other chips"
    assert rc.passed
    path = rc.save()
    assert st.profiles.active_file() == path and st.calibrated
    assert st.profiles.load_budget() is None, "no budget measured, none written"
    files = rc.write_report(tmp_path / "rep", png=b"\x89PNG fake", stem="r")
    assert [p.name for p in files] == ["r.json", "r.csv", "r.png"]
    rep = json.loads(files[0].read_text())
    assert rep["profile"] == str(path) and rep["verification"]["passed"]
    assert rep["parameters"][0]["name"] == "alpha_deg"
    before = np.array(rep["verification"]["before_errors"])
    assert np.hypot(*before.T).max() > 20, "the nominal scale after a swap is far off"


def test_a_failed_verification_is_not_saved(tmp_path):
    st, sim = make_station(tmp_path, seed=9)
    rc = Recalibration(st)
    rc.collect()
    rc.solve()
    rc.verify()
    st.systematic_error_um = 0.01      # a budget no calibration meets
    assert not rc.passed
    with pytest.raises(RuntimeError, match="missed the error budget"):
        rc.save()
    assert st.profiles.active_file() is None


def test_edge_effect_of_alpha_is_its_uncertainty_times_the_field_radius():
    rng = np.random.default_rng(0)
    uv = rng.uniform(-600, 600, (30, 2))
    a, s = np.deg2rad(2.0), 10.0
    w = s * uv @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]]) + rng.normal(0, 0.5, uv.shape)
    res = fit(uv, w, "similarity")
    eff = edge_effects(res, (1280, 1024))
    corner_um = np.hypot(639.5, 511.5) * res.params["scale_um_per_px"]
    assert eff["alpha"] == pytest.approx(np.deg2rad(res.stderr["alpha_deg"]) * corner_um, rel=0.02)
    assert "tx" not in eff


def test_where_a_drift_sends_the_wizard():
    assert where_to_recalibrate(DriftStatus(20, 0.3, 1e-5, 5.0, 0.1, True))[0] == "collect"
    # a re-zoomed lens that also turned: the zoom decides once its part alone spoils the budget
    swap = DriftStatus(20, 2.643, 0.0156, 200.0, 1.0, True)
    assert where_to_recalibrate(swap)[0] == "collect"                 # the turn is larger...
    assert where_to_recalibrate(swap, budget_um=6.0)[0] == "focus"    # ...but the zoom alone is 61 µm
    assert where_to_recalibrate(DriftStatus(20, 0.5, 2e-5, 20.0, 0.1, True), budget_um=6.0)[0] == "collect"
    step, why = where_to_recalibrate(DriftStatus(20, 0.001, 0.01, 50.0, 0.1, True))
    assert step == "focus" and "+10000 ppm" in why


def test_focus_reading_sees_blur_and_saturation(tmp_path):
    st, sim = make_station(tmp_path)
    from ledloc_gui.core.detection import detect

    frame = st.camera.grab()
    det = detect(frame.image, st.ctx.chip_size_px)
    r = focus_reading(det, frame.image, 10.0)
    assert r.good and r.chips > 20 and r.limit_um == pytest.approx(10 * r.limit_px)
    sat = frame.image.copy()
    sat[sat > 100] = 255
    assert any("saturated" in a for a in focus_reading(det, sat).advice)
    blurred = det.select(np.ones(len(det), bool))
    blurred.blur_px = 2.5
    assert any("Refocus" in a and "clearly out of focus" in a for a in focus_reading(blurred, frame.image).advice)
    # no chip in view: said so, and no nan figures
    empty = focus_reading(det.select(np.zeros(len(det), bool)), frame.image, 10.0)
    assert empty.chips == 0 and any("No whole chip" in a for a in empty.advice)
    assert "nan" not in " ".join(empty.lines())
    # a recipe of another chip size: no focus or light mends it, and the reading says so
    w, h = st.ctx.chip_size_px
    wrong = detect(frame.image, (1.2 * w, 1.2 * h))
    r = focus_reading(wrong, frame.image, 10.0)
    assert not r.good and any("do not match the recipe" in a and "choose the recipe" in a for a in r.advice)


def test_still_frames_without_chips_are_no_repeatability(tmp_path):
    from ledloc_gui.core.station.positioning import ChipLost

    st, sim = make_station(tmp_path)
    st.stage.move_to(20_000, 20_000)                  # off the wafer
    with pytest.raises(ChipLost, match="No chip was found in all 3 still frames"):
        st.image_repeatability(3)


def test_a_large_turn_without_a_profile_is_found_through_a_guide_chip(tmp_path):
    st, sim = make_station(tmp_path, seed=2, width=1280, height=1024, alpha_deg=4.5)
    steps = []
    res = st.calibrate(progress=lambda p: steps.append(p.step))
    assert any("chip 6 of 6" in s for s in steps), "a guide chip before the far ones"
    assert res.final.params["alpha_deg"] == pytest.approx(4.5, abs=0.01)


def test_the_noise_the_wizard_measures_is_used_at_once_and_given_back_unsaved(tmp_path):
    st, _ = make_station(tmp_path, "paper", seed=1)
    st.measure_budget(frames=4, returns=3)
    before = (st.settings.image_sigma_um, st.settings.table_sigma_um)
    rc = Recalibration(st, frames=8, returns=4)
    rc.measure_image()
    assert st.settings.image_sigma_um == pytest.approx(rc.image.sigma_um) != before[0]
    rc.measure_table()
    assert st.settings.table_sigma_um == (pytest.approx(rc.table.sigma_um) if rc.table.sigma_um else None)
    rc.abandon()                               # the wizard cancelled: nothing saved
    assert (st.settings.image_sigma_um, st.settings.table_sigma_um) == before
    rc.measure_image()
    rc.clear_from("image")                     # redone from the start: the old figures until measured
    assert (st.settings.image_sigma_um, st.settings.table_sigma_um) == before


def _calibration_runs(st):
    return [r for r in st.results.runs(kind="calibration")]


def test_every_verified_calibration_is_recorded_with_the_budget_it_was_judged_by(tmp_path):
    """A verification that fails is recorded when it fails (nothing will be saved), one that
    passes but is left before Finish when it is left; each says its budget and whether a profile
    was saved. The budget measured is a run of its own, started when its measuring began."""
    st, sim = make_station(tmp_path, seed=9)
    st.systematic_error_um = 0.01            # a budget no calibration meets
    rc = Recalibration(st)
    rc.collect()
    rc.solve()
    rc.verify()
    assert not rc.passed
    (failed,) = _calibration_runs(st)
    assert failed.summary["passed"] is False and failed.summary["budget_um"] == 0.01
    assert failed.summary["saved_profile"] is None and "nothing was saved" in failed.note
    assert failed.started >= rc.started - 1e-6, "dated from the collect step, not the session's making"
    st.systematic_error_um = 50.0
    rc = Recalibration(st, frames=4, returns=4)
    rc.measure_image()
    rc.measure_table()
    rc.collect()
    rc.solve()
    rc.verify()
    assert rc.passed
    rc.abandon()                             # left at the Save page
    runs = _calibration_runs(st)
    assert len(runs) == 2 and runs[0].status == "cancelled" and runs[0].summary["passed"] is True
    assert "left before Finish" in runs[0].note and runs[0].summary["saved_profile"] is None
    rc.save()
    saved = _calibration_runs(st)[0]
    assert saved.status == "ok" and saved.summary["saved_profile"] == str(rc.saved_path)
    assert saved.summary["budget_um"] == pytest.approx(rc.budget.systematic_error_um)
    (budget,) = st.results.runs(kind="budget")
    assert budget.summary["systematic_error_um"] == pytest.approx(rc.budget.systematic_error_um)
    image, table = sorted(st.results.runs(kind="repeatability"), key=lambda r: r.started)
    assert budget.started <= image.started < image.ended and table.started < table.ended
    assert saved.started >= table.ended, "the calibration began after the measurements it follows"
