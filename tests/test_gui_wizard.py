"""The calibration wizard walked as an engineer would, on the simulated station with an
instant clock: full passes after a wafer swap, cancel at every step, Back and redo, a lost
chip and a table alarm mid-collection, recipes created, used, exported and imported."""

import json

import numpy as np
import pytest
from PySide6 import QtGui, QtWidgets

from ledloc_gui.core.recipe_store import RecipeStore
from ledloc_gui.core.recipes import Recipe
from ledloc_gui.core.settings import Settings, data_dir
from ledloc_gui.gui.main_window import MainWindow
from ledloc_gui.gui.wizard import PAGES
from ledloc_gui.hardware.devices import open_devices
from ledloc_gui.hardware.sim.clock import VirtualClock
from ledloc_gui.hardware.sim.protocol_simgrbl import board_for

Btn = QtWidgets.QWizard.WizardButton
WORK = ("image", "table", "collect", "solve", "verify")



@pytest.fixture(autouse=True)
def _ten_still_frames(monkeypatch):
    """The paper's ten still frames, as before the default became fifty: these tests walk the
    wizard's steps, and the frame count is not what they check (it costs seconds a walk)."""
    from ledloc_gui.core.station import recalibration

    monkeypatch.setattr(recalibration, "STILL_FRAMES", 10)


def make_window(qtbot, preset="default", seed=3):
    win = MainWindow(open_devices(preset=preset, seed=seed, clock=VirtualClock()))
    qtbot.addWidget(win)
    win.show()
    return win


@pytest.fixture
def window(qtbot):
    win = make_window(qtbot)
    yield win
    win.shutdown()


def sim(win):
    return win.devices.station


def open_wizard(win, qtbot, **kw):
    wiz = win.calibration.open_wizard(**kw)
    qtbot.waitUntil(wiz.isVisible, timeout=3000)
    return wiz


def next_page(wiz):
    assert wiz.button(Btn.NextButton).isEnabled(), f"Next is disabled on {wiz.currentPage().title()}"
    wiz.button(Btn.NextButton).click()


def run_step(wiz, qtbot, timeout=60_000):
    page = wiz.currentPage()
    page.start_button.click()
    qtbot.waitUntil(lambda: not page.running, timeout=timeout)
    return page


def walk_to(wiz, qtbot, stage):
    """From the start page, do every page's work up to (not including) stage."""
    while PAGES[wiz.currentId()] != stage:
        if PAGES[wiz.currentId()] in WORK:
            page = run_step(wiz, qtbot)
            assert page.isComplete(), page.problem.text()
        next_page(wiz)


def leave_if_asked(wiz, answer="Leave"):
    """Answer Cancel's question (asked when the wizard holds measurements), if it was asked."""
    box = wiz.leave_question
    if box is not None:
        next(b for b in box.buttons() if b.text() == answer).click()


def cancel(wiz, answer="Leave"):
    wiz.button(Btn.CancelButton).click()
    leave_if_asked(wiz, answer)


def active_profile(win):
    f = win.station.profiles.active_file()
    return None if f is None else f.read_text()


def calibrate_headless(win, qtbot):
    """A previous good profile, made through the window's own job machinery."""
    done = []
    win.actions_.run_job("calibrate", lambda p, c: win.station.calibrate(progress=p, cancel=c), done.append)
    qtbot.waitUntil(lambda: bool(done), timeout=60_000)
    assert win.station.calibrated


@pytest.mark.parametrize("preset,limit_um", [("default", 2.0), ("paper", 6.0)])
def test_wizard_full_pass_after_a_wafer_swap(qtbot, tmp_path, preset, limit_um):
    win = make_window(qtbot, preset)
    try:
        sim(win).wafer_swap()
        wiz = open_wizard(win, qtbot)
        walk_to(wiz, qtbot, "save")
        s = wiz.session
        assert s.passed and s.verification.max_error_um < limit_um
        assert s.verification.max_axis_error_um <= s.budget_um       # the budget bounds each axis
        assert len(s.verification.errors_um) == 25
        # the solved rotation is the camera's, and the before/after plots show the difference
        truth = sim(win).truth_params()["alpha_deg"]
        assert s.solution.final.params["alpha_deg"] == pytest.approx(truth, abs=0.02)
        assert "PASS" in wiz.verify_page.verdict.text() and "µm in length" in wiz.verify_page.verdict.text()
        said = " ".join(s.solution.decisions)
        assert "no systematic error given" not in said, "the budget was measured: step 2 leaves it out, and says why"
        if s.solution.step2 is not None and s.solution.step2.selection["method"] == "aicc":
            assert "the budget does not choose among the richer models" in said
        assert np.hypot(*s.before_errors_um(s.verification).T).max() > 10 * s.verification.max_error_um
        # a first calibration: the left map is the nominal scale's errors, and says so
        assert wiz.verify_page.plots.before.getPlotItem().titleLabel.text == \
            "Before (no calibration: the nominal scale)"
        # page 1 names the nominal scale the station uses (the simulated lens's data sheet)
        recipe_page = wiz.page(wiz.pageIds()[PAGES.index("recipe")])
        assert f"lens {sim(win).config.camera.scale_um_per_px:g} µm/px nominal" in recipe_page.details.text()
        # a report folder that cannot be made: the profile is saved all the same, and the window says so
        (tmp_path / "a-file").write_text("")
        wiz.save_page.folder.setText(str(tmp_path / "a-file" / "reports"))
        wiz.button(Btn.FinishButton).click()
        assert wiz.isVisible() and "The profile is saved, but the report" in wiz.save_page.problem.text()
        assert win.station.calibrated and "NOT calibrated" not in win.calibration_label.text()
        # a folder left empty (or relative) would land wherever the program was started from
        for typed in ("", "reports"):
            wiz.save_page.folder.setText(typed)
            wiz.button(Btn.FinishButton).click()
            assert wiz.isVisible() and "choose a folder (a full path" in wiz.save_page.problem.text()
        wiz.save_page.folder.setText(str(tmp_path / "reports"))
        wiz.button(Btn.FinishButton).click()
        qtbot.waitUntil(lambda: not wiz.isVisible(), timeout=3000)
        assert win.station.calibrated and active_profile(win) is not None
        saved = json.loads(active_profile(win))
        assert saved["verification"]["max_error_um"] == pytest.approx(s.verification.max_error_um)
        assert win.station.profiles.load_budget() == pytest.approx(s.budget.systematic_error_um)
        names = sorted(p.suffix for p in (tmp_path / "reports").iterdir())
        assert names == [".csv", ".json", ".png"]
        rep = json.loads(next((tmp_path / "reports").glob("*.json")).read_text())
        assert rep["verification"]["passed"] and len(rep["verification"]["before_errors"]) == 25
        rows = next((tmp_path / "reports").glob("*.csv")).read_text().splitlines()
        assert rows[0].startswith("chip,u_px") and len(rows) == 26
        assert "saved and active" in win.log.toPlainText()
        assert f"Calibration report written: {tmp_path / 'reports'}" in win.log.toPlainText(), "where it went"
        if s.solution.step2 is not None and s.solution.step2.selection["method"] == "aicc":
            # the report says why step 2 chose as the window does (the budget left out on purpose)
            assert rep["step2"]["selection"]["budget_left_out"] is True
            assert "no systematic error given" not in rep["step2"]["selection"]["reason"]
        assert Settings.load().data["ui"]["report_folder"] == str(tmp_path / "reports"), "offered next time"
        assert "calibrated" in win.calibration_label.text()
    finally:
        win.shutdown()


@pytest.mark.parametrize("stage", PAGES[:-1])
def test_wizard_cancel_at_every_step_keeps_the_old_profile(window, qtbot, stage):
    calibrate_headless(window, qtbot)
    before = active_profile(window)
    sim(window).wafer_swap()
    wiz = open_wizard(window, qtbot)
    walk_to(wiz, qtbot, stage)
    if stage in WORK:
        page = wiz.currentPage()
        seen = []

        def cancel_once(p):
            if not seen:
                seen.append(p.step)
                wiz.button(Btn.CancelButton).click()
        page.start_button.click()
        page.job.progressed.connect(cancel_once)
        qtbot.waitUntil(lambda: not page.running, timeout=30_000)
        assert seen, "the step ended before it could be cancelled"
        assert not sim(window).table.is_moving(), "the table stops before anything is asked"
        leave_if_asked(wiz)
    else:
        cancel(wiz)
    qtbot.waitUntil(lambda: not wiz.isVisible(), timeout=3000)
    assert not sim(window).table.is_moving()
    assert active_profile(window) == before
    assert "previous calibration profile is still the active one" in window.log.toPlainText()
    if stage in ("collect", "solve", "verify"):
        runs = window.station.results.runs(kind="calibration")
        assert runs[0].status == "cancelled"


def test_wizard_back_and_redo_a_step(window, qtbot):
    sim(window).wafer_swap()
    wiz = open_wizard(window, qtbot)
    walk_to(wiz, qtbot, "verify")
    first = wiz.session.solution
    wiz.button(Btn.BackButton).click()          # to solve
    wiz.button(Btn.BackButton).click()          # to collect
    assert PAGES[wiz.currentId()] == "collect" and wiz.currentPage().isComplete(), "Back keeps the result"
    assert wiz.collect_page.start_button.text() == "Collect again"
    run_step(wiz, qtbot)
    assert wiz.session.solution is None, "a new collection makes the old solution stale"
    next_page(wiz)
    assert not wiz.button(Btn.NextButton).isEnabled(), "solve must be done again"
    run_step(wiz, qtbot)
    assert wiz.session.solution is not first
    next_page(wiz)
    run_step(wiz, qtbot)
    next_page(wiz)
    assert wiz.session.passed
    wiz.save_page.write_report.setChecked(False)
    wiz.button(Btn.FinishButton).click()
    qtbot.waitUntil(lambda: not wiz.isVisible(), timeout=3000)
    assert window.station.calibrated


def test_wizard_lost_chip_mid_collection_is_told_and_can_be_redone(window, qtbot):
    sim(window).wafer_swap()
    wiz = open_wizard(window, qtbot)
    walk_to(wiz, qtbot, "collect")
    page = wiz.currentPage()
    kept = sim(window).wafer.missing.copy()

    def vanish(p):
        if "Centring calibration chip 2" in p.step:
            sim(window).wafer.missing[:] = True     # every chip gone (blown off the tape)
    page.start_button.click()
    page.job.progressed.connect(vanish)
    qtbot.waitUntil(lambda: not page.running, timeout=30_000)
    assert "chip" in page.problem.text() and "No calibration was saved" in page.problem.text()
    assert not page.isComplete() and not wiz.button(Btn.NextButton).isEnabled()
    assert active_profile(window) is None
    sim(window).wafer.missing[:] = kept
    page = run_step(wiz, qtbot)
    assert page.isComplete() and page.problem.text() == ""


def test_wizard_table_alarm_mid_collection_is_told_in_plain_words(window, qtbot):
    calibrate_headless(window, qtbot)
    before = active_profile(window)
    wiz = open_wizard(window, qtbot)
    walk_to(wiz, qtbot, "collect")
    page = wiz.currentPage()

    def alarm(p):
        if "Centring calibration chip 3" in p.step:
            # the controller raises a hard-limit alarm in the middle of the next move
            board_for(sim(window)).faults.alarm_after_s = 0.05
    page.start_button.click()
    page.job.progressed.connect(alarm)
    qtbot.waitUntil(lambda: not page.running, timeout=30_000)
    text = page.problem.text()
    assert "alarm" in text and "Home" in text and "No calibration was saved" in text
    assert not page.isComplete()
    assert active_profile(window) == before
    assert window.station.results.runs(kind="calibration")[0].status == "failed"


def test_wizard_recipe_created_used_exported_and_imported(window, qtbot, tmp_path):
    wiz = open_wizard(window, qtbot)
    page = wiz.recipe_page
    dlg = page.new_recipe()
    dlg.name.setText("25mil-b")
    dlg.pitch_x.setValue(500.0)                 # smaller than the 635 µm chip: impossible
    dlg.accept()
    assert dlg.isVisible() and "cannot overlap" in dlg.problem.text()
    assert "25mil-b" not in RecipeStore().names(), "nothing saved from an impossible recipe"
    dlg.pitch_x.setValue(760.0)
    dlg.tolerance.setValue(0.0)                 # fine positioning could never end
    dlg.accept()
    assert dlg.isVisible() and "positioning tolerance" in dlg.problem.text()
    qtbot.wait(50)
    assert dlg.problem.height() >= dlg.problem.heightForWidth(dlg.problem.width()), "the whole message shows"
    dlg.tolerance.setValue(2.5)
    dlg.accept()
    assert not dlg.isVisible() and page.chosen == "25mil-b"
    assert RecipeStore().get("25mil-b").pitch_x_um == 760.0
    assert "within 2.5 µm" in page.details.text()
    # used: moving on rebuilds the station with it, and the choice survives a restart
    next_page(wiz)
    assert window.station.recipe.name == "25mil-b"
    assert window.station.settings.tolerance_um == 2.5, "fine positioning works to the recipe's tolerance"
    assert Settings.load().data["hardware"]["recipe"] == "25mil-b"
    wiz.button(Btn.BackButton).click()
    out = tmp_path / "exported.json"
    assert page.export_recipe(str(out)) and out.exists()
    page.delete_recipe()                        # the recipe in use: refused, said why
    assert "25mil-b" in RecipeStore().names() and "in use" in page.problem.text()
    page.combo.setCurrentText("25mil")          # another one used first
    next_page(wiz)
    assert window.station.recipe.name == "25mil"
    wiz.button(Btn.BackButton).click()
    page.combo.setCurrentText("25mil-b")
    page.delete_recipe()
    assert "25mil-b" not in RecipeStore().names() and page.problem.text() == "Deleted the recipe 25mil-b."
    assert page.import_recipe(str(out)) and page.chosen == "25mil-b"
    assert not page.import_recipe(str(out)) and "exists already" in page.problem.text()
    assert page.clash == "25mil-b", "Import… offers to replace it"
    assert page.import_recipe(str(out), replace=True) and page.problem.text() == "", "no stale message"
    cancel(wiz)


def test_wizard_edits_the_recipe_in_use_and_the_station_takes_it(window, qtbot):
    wiz = open_wizard(window, qtbot)
    page = wiz.recipe_page
    name = window.station.recipe.name
    assert page.chosen == name and window.station.settings.tolerance_um == 1.0
    dlg = page.edit_recipe()
    assert dlg.name.text() == name and dlg.name.isReadOnly()
    dlg.tolerance.setValue(2.0)
    dlg.accept()
    assert not dlg.isVisible() and page.problem.text() == ""
    assert RecipeStore().get(name).positioning_tolerance_um == 2.0
    assert window.station.settings.tolerance_um == 2.0, "the station in use took the change"
    assert wiz.session.station is window.station
    assert "within 2 µm" in page.details.text()
    page.new_recipe()
    page.dialog.name.setText("temp")
    page.dialog.accept()
    assert "temp" in RecipeStore().names()
    page.delete_recipe()                                       # made, then deleted: not "kept as saved"
    assert "temp" not in RecipeStore().names()
    cancel(wiz)
    # leaving does not take the saved change back, and says so (not "nothing was saved")
    log = window.log.toPlainText().splitlines()[-1]
    assert f"Recipes made or changed here stay as saved: {name}." in log
    assert "Recipes deleted here stay deleted: temp." in log
    assert "the table was stopped" not in log                  # no step was running
    assert RecipeStore().get(name).positioning_tolerance_um == 2.0


def test_importing_over_the_recipe_in_use_is_taken_up_by_the_station(window, qtbot, tmp_path):
    """Import… of a file of the recipe in use, Replace: the station calibrates with the new chip
    size and tolerance at once (it kept the old ones until a restart, while the page showed the new)."""
    from ledloc_gui.core.recipe_store import recipe_document

    name = window.station.recipe.name
    new = Recipe(**{**RecipeStore().get(name).__dict__, "chip_width_um": 600.0, "chip_height_um": 520.0,
                    "positioning_tolerance_um": 3.0})
    f = tmp_path / "other_line.json"
    f.write_text(json.dumps(recipe_document(new)))
    wiz = open_wizard(window, qtbot)
    page = wiz.recipe_page
    assert not page.import_recipe(str(f)) and page.clash == name
    assert page.import_recipe(str(f), replace=True)
    assert window.station.recipe.chip_width_um == 600.0 and window.station.settings.tolerance_um == 3.0
    assert wiz.session.station is window.station, "the session measures on the station as it is now"
    cancel(wiz)


def test_a_recipe_saved_under_the_name_of_a_damaged_file_sets_the_file_aside(window, qtbot):
    d = data_dir() / "recipes"
    d.mkdir(parents=True)
    (d / "blue30.json").write_text('{"format": "ledloc-recipe", "version": 1,}')
    wiz = open_wizard(window, qtbot)
    page = wiz.recipe_page
    assert "blue30.json is damaged" in page.problem.text()
    dlg = page.new_recipe()
    dlg.name.setText("blue30")
    dlg.accept()
    (aside,) = d.glob("blue30.json.damaged-*")
    assert aside.read_text() == '{"format": "ledloc-recipe", "version": 1,}', "kept as it was, for a look"
    assert RecipeStore().get("blue30").name == "blue30"
    assert f"The damaged file blue30.json was set aside as {aside.name}." in page.problem.text()
    cancel(wiz)


def test_wizard_damaged_recipe_file_is_reported_and_left_alone(window, qtbot, tmp_path):
    d = data_dir() / "recipes"
    d.mkdir(parents=True)
    (d / "broken.json").write_text("{not json")
    wiz = open_wizard(window, qtbot)
    assert "damaged" in wiz.recipe_page.problem.text() and "left as it is" in wiz.recipe_page.problem.text()
    assert (d / "broken.json").read_text() == "{not json"
    assert "25mil" in RecipeStore().names()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "ledloc-recipe", "version": 1,
                               "recipe": {"name": "x", "chip_width_um": -5, "chip_height_um": 1,
                                          "pitch_x_um": 2, "pitch_y_um": 2}}))
    assert not wiz.recipe_page.import_recipe(str(bad))
    assert "Not imported" in wiz.recipe_page.problem.text() and "chip width above 0" in wiz.recipe_page.problem.text()
    cancel(wiz)


def _drifted(win, rot_deg=0.0, scale=0.0):
    """Production moves whose errors grow with the distance: the camera turned (or zoomed)."""
    rng = np.random.default_rng(1)
    b, a = np.deg2rad(rot_deg), scale
    for _ in range(20):
        p = rng.uniform(-5000, 5000, 2)
        need = np.array([a * p[0] - b * p[1], b * p[0] + a * p[1]])
        win.station.drift.add(p, -need)
    win.update_station_status()


@pytest.mark.parametrize("rot,scale,step", [(0.5, 0.0, "collect"), (0.0, 0.01, "focus")])
def test_wizard_opens_at_the_step_a_drift_warning_calls_for(window, qtbot, rot, scale, step):
    _drifted(window, rot, scale)
    button = window.calibration.drift_button
    assert button.isVisible()
    button.click()
    wiz = window.calibration.wizard
    qtbot.waitUntil(wiz.isVisible, timeout=3000)
    assert PAGES[wiz.currentId()] == step
    assert ("turned" if step == "collect" else "zoom") in wiz.currentPage().subTitle()
    assert not wiz.button(Btn.BackButton).isVisible() or not wiz.button(Btn.BackButton).isEnabled()
    cancel(wiz)


def test_a_drift_is_told_once_not_after_every_run(window, qtbot):
    _drifted(window, 0.5, 0.0)
    _drifted(window, 0.5, 0.0)                        # the next runs: still drifted
    assert window.log.toPlainText().count("in the status bar to open the wizard") == 1
    assert window.calibration.drift_button.isVisible()  # it stays in sight
    _drifted(window, 2.0, 0.0)                        # much worse: told again
    assert window.log.toPlainText().count("in the status bar to open the wizard") == 2


def test_wizard_focus_page_reads_focus_and_lighting(window, qtbot):
    wiz = open_wizard(window, qtbot)
    next_page(wiz)
    page = wiz.focus_page
    qtbot.waitUntil(lambda: page.reading is not None, timeout=10_000)
    r = page.reading
    assert r.chips > 50 and 0.5 < r.blur_px < 1.5 and r.cnr > 20
    assert "Good" in page.verdict.text()
    # too much light: the readout says so
    window.devices.camera.set("gain", 8.0)
    qtbot.waitUntil(lambda: page.reading.saturated > 0.01, timeout=10_000)
    qtbot.waitUntil(lambda: "saturated" in page.verdict.text(), timeout=5000)
    cancel(wiz)


def test_wizard_model_comparison_shows_why_the_choice_was_made(window, qtbot):
    sim(window).wafer_swap()
    wiz = open_wizard(window, qtbot)
    walk_to(wiz, qtbot, "verify")
    dlg = wiz.compare_models()
    qtbot.waitUntil(lambda: len(dlg.view.results) == 3, timeout=30_000)
    res = dict(dlg.view.results)
    assert res["common"].model == "common" and res["paper"].model == "paper"
    # the profile's own fit, beside the others on the pairs it was solved on (not refitted with
    # other options, nor on the chips of the verification that checks it)
    assert res["chosen"] is wiz.session.solution.final
    assert len(res["common"].residuals) == len(res["paper"].residuals) == len(res["chosen"].residuals)
    # the common model assumes the nominal scale: it leaves the swap's scale change behind
    assert res["chosen"].residual_rms_um < res["common"].residual_rms_um
    assert "held out" in dlg.view.texts[2].text()
    dlg.close()
    cancel(wiz)


def test_wizard_keeps_the_lighting_in_the_recipe_and_sets_it_when_used(window, qtbot):
    wiz = open_wizard(window, qtbot)
    next_page(wiz)
    cam = window.devices.camera
    cam.set("exposure_ms", 3.5)
    wiz.focus_page.camera.set_camera(cam)
    assert wiz.focus_page.keep_lighting() and "exposure 3.5 ms" in wiz.focus_page.kept.text()
    assert RecipeStore().get("25mil").exposure_ms == 3.5
    cancel(wiz)
    cam.set("exposure_ms", 9.0)
    window.calibration.use_recipe("25mil")
    assert cam.settings()["exposure_ms"] == pytest.approx(3.5)
    assert window.camera_panel.exposure.value() == pytest.approx(3.5)


def test_a_recipe_gone_since_the_last_run_falls_back_to_the_wafers_own(qtbot):
    settings = Settings.load()
    settings.data["hardware"]["recipe"] = "gone-since"
    settings.save()
    win = MainWindow(open_devices(preset="default", seed=3, clock=VirtualClock()), Settings.load())
    qtbot.addWidget(win)
    try:
        assert win.station is not None and win.station.recipe.name == "25mil"
        assert "'gone-since' chosen last cannot be used" in win.log.toPlainText()
        wiz = open_wizard(win, qtbot)               # and the wizard, where another is chosen, opens
        cancel(wiz)
    finally:
        win.shutdown()


def test_a_double_click_without_a_station_is_told_not_a_traceback(window, qtbot):
    window.station = None
    window.live.chipClicked.emit(100.0, 100.0, True)
    window.actions_.centre_at(100.0, 100.0)
    assert "not ready" in window.log.toPlainText()


def test_still_frames_without_chips_fail_the_step_instead_of_a_nan_budget(window, qtbot):
    window.devices.stage.move_to(20_000, 20_000)        # off the wafer: nothing in view
    wiz = open_wizard(window, qtbot)
    walk_to(wiz, qtbot, "image")
    page = run_step(wiz, qtbot)
    assert not page.isComplete() and not wiz.button(Btn.NextButton).isEnabled()
    assert "No chip was found in all" in page.problem.text() and "nan" not in page.result_label.text()
    cancel(wiz)


def test_back_stays_disabled_while_a_step_runs(window, qtbot, monkeypatch):
    import threading

    wiz = open_wizard(window, qtbot)
    walk_to(wiz, qtbot, "image")
    page = wiz.currentPage()
    release = threading.Event()
    monkeypatch.setattr(page, "work", lambda progress, cancel: release.wait(10))
    page.start_button.click()
    qtbot.waitUntil(lambda: page.running, timeout=3000)
    qtbot.wait(50)
    assert not wiz.button(Btn.BackButton).isEnabled() and not page.start_button.isEnabled()
    release.set()
    qtbot.waitUntil(lambda: not page.running, timeout=5000)
    assert wiz.button(Btn.BackButton).isEnabled()
    cancel(wiz)


def test_the_recipe_dialog_refuses_a_half_typed_number_rather_than_keep_the_old_one(qtbot):
    from PySide6.QtTest import QTest

    from ledloc_gui.core.recipes import SHIPPED
    from ledloc_gui.gui.recipe_dialog import RecipeDialog

    dlg = RecipeDialog(SHIPPED["25mil"], list(SHIPPED))
    qtbot.addWidget(dlg)
    dlg.show()
    dlg.name.setText("typed")
    dlg.chip_w.lineEdit().selectAll()
    QTest.keyClicks(dlg.chip_w.lineEdit(), "-5")          # the box holds 635 µm meanwhile
    dlg.accept()
    assert dlg.isVisible() and dlg.recipe is None
    assert "Chip width" in dlg.problem.text() and "is not a number this field takes" in dlg.problem.text()
    dlg.chip_w.setValue(600.0)
    dlg.accept()
    assert not dlg.isVisible() and dlg.recipe.chip_width_um == 600.0


def test_ok_in_the_recipe_dialog_with_nothing_changed_changes_nothing(qtbot):
    """The budget the station measured (no field of the dialog), an exposure and gain beyond
    what the boxes held, and sizes finer than their decimals: an edit keeps them all."""
    from ledloc_gui.core.recipes import Recipe
    from ledloc_gui.gui.recipe_dialog import RecipeDialog

    base = Recipe("blue", 762.25, 650.125, 900.375, 780.0, 10.00005, systematic_error_um=3.0,
                  table_accuracy_um=1.25, positioning_tolerance_um=1.5, exposure_ms=2500.0, gain=24.0)
    dlg = RecipeDialog(base, ["blue"], edit=True)
    qtbot.addWidget(dlg)
    dlg.show()
    dlg.accept()
    assert not dlg.isVisible() and dlg.recipe == base
    dlg = RecipeDialog(base, ["blue"], edit=True)
    qtbot.addWidget(dlg)
    dlg.tolerance.setValue(2.0)                            # one change: that one alone
    dlg.accept()
    assert dlg.recipe == Recipe(**{**base.__dict__, "positioning_tolerance_um": 2.0})
    dlg = RecipeDialog(base, ["blue"])                     # a new chip type from it: no budget yet
    qtbot.addWidget(dlg)
    dlg.name.setText("green")
    dlg.accept()
    assert dlg.recipe.name == "green" and dlg.recipe.systematic_error_um is None
    assert dlg.recipe.chip_width_um == 762.25 and dlg.recipe.gain == 24.0


def test_the_recipe_dialog_reads_a_decimal_comma_and_refuses_a_chip_of_a_few_hundredths_of_a_pixel(qtbot):
    from PySide6.QtTest import QTest

    from ledloc_gui.core.recipes import SHIPPED
    from ledloc_gui.gui.recipe_dialog import RecipeDialog

    dlg = RecipeDialog(SHIPPED["25mil"], list(SHIPPED))
    qtbot.addWidget(dlg)
    dlg.show()
    dlg.name.setText("comma")
    for box, text in ((dlg.pitch_x, "760,5"), (dlg.chip_w, "0,64")):
        box.lineEdit().selectAll()
        QTest.keyClicks(box.lineEdit(), text)
        box.interpretText()
    assert dlg.pitch_x.value() == 760.5, "not 7605: the comma is the decimal point"
    for text in ("1,234.5", "1.234,5", "1,2,3"):                # two marks: not typed in
        dlg.exposure.lineEdit().selectAll()
        QTest.keyClicks(dlg.exposure.lineEdit(), text)
        assert "," not in dlg.exposure.cleanText() or "." not in dlg.exposure.cleanText()
        assert dlg.exposure.cleanText().count(",") <= 1
    dlg.exposure.lineEdit().selectAll()
    QTest.keyClicks(dlg.exposure.lineEdit(), "1,500")           # 1.5 ms, or 1500 ms?
    dlg.accept()
    assert dlg.isVisible() and dlg.recipe is None
    assert "Exposure: '1,500' could be 1.500 or 1500; type it with a decimal point" in dlg.problem.text()
    dlg.exposure.lineEdit().selectAll()
    QTest.keyClicks(dlg.exposure.lineEdit(), "1500")
    dlg.accept()
    assert dlg.isVisible() and dlg.recipe is None
    assert "a chip of at least 6 px at the lens scale" in dlg.problem.text() and "0.064 x" in dlg.problem.text()


@pytest.mark.parametrize("start", ["recipe", "verify"])
def test_the_wizard_fits_a_laptop_screen(window, qtbot, start):
    wiz = open_wizard(window, qtbot, start=start)
    assert PAGES[wiz.currentId()] == start
    wiz.resize(1100, 680)                 # what a 1280 x 720 screen leaves below its panel
    qtbot.wait(50)
    assert wiz.height() <= 680, "every page, the Verify page's plots too, fits in 680 px"
    cancel(wiz)


def test_a_simulated_wafer_swap_from_the_menu_puts_the_calibration_off(window, qtbot):
    calibrate_headless(window, qtbot)
    before = window.station.profiles.dir
    swap = next(a for a in window.menuBar().findChildren(QtGui.QAction) if a.text() == "Simulate a &wafer swap")
    qtbot.waitUntil(lambda: not window.actions_.busy, timeout=5000)
    swap.trigger()
    assert sim(window).swaps == 1 and "Simulated wafer swap 1" in window.log.toPlainText()
    # the swapped station keeps profiles of its own, starting from the one before the swap
    assert window.station.profiles.dir != before and window.station.calibrated
    # the camera turned by a degree or more: chips at the field's edge land tens of px off, and
    # the run stops there rather than centre a neighbour, pointing at the calibration
    assert window.actions_.s_order_run(3)
    qtbot.waitUntil(lambda: not window.actions_.busy, timeout=60000)
    assert window.actions_.runs == [] and "check the calibration" in window.log.toPlainText()


def test_cancel_after_finish_saved_the_profile_says_the_saved_profile_stands(window, qtbot, tmp_path):
    # Finish saved a profile, its report failed, then a step was redone (which clears the saved
    # path the next Finish would use): Cancel must still tell the profile saved is the active one
    calibrate_headless(window, qtbot)
    wiz = open_wizard(window, qtbot)
    wiz.session.saved_any = window.station.profiles.active_file()
    cancel(wiz)
    qtbot.waitUntil(lambda: not wiz.isVisible(), timeout=3000)
    log = window.log.toPlainText()
    assert f"the profile {wiz.session.saved_any.name} that Finish saved is the active one" in log
    assert "still the active one" not in log


def test_cancel_asks_before_it_drops_what_was_measured(window, qtbot):
    wiz = open_wizard(window, qtbot)
    walk_to(wiz, qtbot, "table")                 # image repeatability measured
    wiz.button(Btn.CancelButton).click()
    box = wiz.leave_question
    assert box is not None and box.isVisible() and wiz.isVisible()
    assert "image repeatability" in box.text() and "no calibration is saved" in box.text()
    leave_if_asked(wiz, "Stay")
    assert wiz.isVisible() and wiz.session.done("image"), "Stay keeps the wizard and its measurement"
    assert "cancelled" not in window.log.toPlainText()
    cancel(wiz)                                  # asked again; Leave
    qtbot.waitUntil(lambda: not wiz.isVisible(), timeout=3000)
    # a fresh station has no profile to keep: the message does not speak of one
    log = window.log.toPlainText()
    assert "Calibration wizard cancelled" in log and "stays uncalibrated" in log
    assert "previous calibration profile" not in log


def test_esc_in_the_wizard_is_stop_not_cancel(window, qtbot):
    from PySide6.QtCore import Qt
    from PySide6.QtTest import QTest

    wiz = open_wizard(window, qtbot)
    walk_to(wiz, qtbot, "table")
    page = wiz.currentPage()
    pressed = []

    def esc_once(p):           # the step is under way (out and back, ten times): Esc now
        if not pressed:
            pressed.append(p.step)
            QTest.keyClick(wiz, Qt.Key.Key_Escape)
    page.start_button.click()
    page.job.progressed.connect(esc_once)
    qtbot.waitUntil(lambda: not page.running, timeout=30_000)
    assert pressed, "the step ended before Esc"
    assert not sim(window).table.is_moving() and not wiz.session.done("table"), "the step was stopped"
    assert wiz.isVisible() and wiz.leave_question is None, "Esc stopped the step; the wizard stays"
    assert "Stopped: the table was halted" in page.problem.text()
    assert wiz.session.done("image"), "and what was measured before is kept"
    QTest.keyClick(wiz, Qt.Key.Key_Escape)          # nothing running: Esc still does not close it
    assert wiz.isVisible()
    cancel(wiz)


def test_cancel_puts_back_the_recipe_the_wizard_opened_with(window, qtbot):
    calibrate_headless(window, qtbot)
    profile = active_profile(window)
    wiz = open_wizard(window, qtbot)
    wiz.recipe_page.combo.setCurrentText("35mil")
    next_page(wiz)                               # the station is rebuilt for 35 mil chips
    assert window.station.recipe.name == "35mil" and not window.station.calibrated
    cancel(wiz)
    qtbot.waitUntil(lambda: not wiz.isVisible(), timeout=3000)
    assert window.station.recipe.name == "25mil" and active_profile(window) == profile
    assert Settings.load().data["hardware"]["recipe"] == "25mil", "and so after a restart"
    log = window.log.toPlainText()
    assert "The recipe 25mil it opened with is back in use" in log
    assert "previous calibration profile is still the active one" in log
    assert "NOT calibrated" not in window.calibration_label.text()


def test_the_simulated_station_resumes_its_wafer_swaps_after_a_restart(qtbot):
    win = make_window(qtbot)
    try:
        assert win.actions_.simulate_wafer_swap()
        calibrate_headless(win, qtbot)                  # the swapped wafer's own profile
        swapped = (sim(win).truth_params(), win.station.profiles.dir)
    finally:
        win.shutdown()
    again = make_window(qtbot)                          # same preset and seed, same settings
    try:
        assert sim(again).swaps == 1 and sim(again).truth_params() == swapped[0]
        assert again.station.profiles.dir == swapped[1] and again.station.calibrated
        assert "resumes as it was left: after wafer swap 1" in again.log.toPlainText()
    finally:
        again.shutdown()
    other = make_window(qtbot, seed=4)                  # another station: no swap of the first one's
    try:
        assert sim(other).swaps == 0 and "resumes" not in other.log.toPlainText()
        assert other.actions_.simulate_wafer_swap()    # and its own swap is kept beside the first one's
    finally:
        other.shutdown()
    first = make_window(qtbot)
    try:
        assert sim(first).swaps == 1
    finally:
        first.shutdown()


def test_closing_the_window_closes_the_wizard_without_a_question_and_puts_the_recipe_back(qtbot):
    win = make_window(qtbot)
    wiz = open_wizard(win, qtbot)
    walk_to(wiz, qtbot, "table")                     # image repeatability measured
    win.close()                                      # logout, Ctrl-C, the window's close button
    assert not wiz.isVisible() and wiz.leave_question is None, "closed, nothing asked"
    win = make_window(qtbot)
    wiz = open_wizard(win, qtbot)
    wiz.recipe_page.combo.setCurrentText("35mil")
    next_page(wiz)
    assert win.station.recipe.name == "35mil" and Settings.load().data["hardware"]["recipe"] == "35mil"
    win.close()
    assert not wiz.isVisible()
    assert Settings.load().data["hardware"]["recipe"] == "25mil", "the next start is on the recipe it opened with"
    assert "chosen again for the next start" in win.log.toPlainText()


def test_the_leave_question_keeps_the_measurements_by_default(window, qtbot):
    wiz = open_wizard(window, qtbot)
    walk_to(wiz, qtbot, "table")
    wiz.button(Btn.CancelButton).click()
    box = wiz.leave_question
    assert box.defaultButton().text() == "Stay" and box.escapeButton().text() == "Stay"
    box.defaultButton().click()                       # Enter
    assert wiz.isVisible() and wiz.session.done("image")
    cancel(wiz)


def test_the_recipe_menu_takes_up_another_recipe_with_its_own_profile_without_the_wizard(window, qtbot):
    """An operator changing wafer types: Calibration → Recipe puts the station on a recipe with
    the profile it was calibrated with before, or says it has none; no wizard walk needed."""
    first = window.station.recipe.name
    calibrate_headless(window, qtbot)
    cal = window.calibration
    cal._list_recipes()
    names = [a.text() for a in cal.recipe_menu.actions()]
    assert first in names and "35mil" in names
    assert [a.text() for a in cal.recipe_menu.actions() if a.isChecked()] == [first]
    next(a for a in cal.recipe_menu.actions() if a.text() == "35mil").trigger()
    assert window.station.recipe.name == "35mil" and not window.station.calibrated
    assert "The station uses 35mil, uncalibrated" in window.log.toPlainText()
    assert Settings.load().data["hardware"]["recipe"] == "35mil"           # the next start too
    assert cal.choose_recipe(first)
    assert window.station.recipe.name == first and window.station.calibrated
    assert f"The station uses {first} with its calibration profile" in window.log.toPlainText()
    # not under a running job
    assert window.actions_.s_order_run(3)
    assert not cal.choose_recipe("35mil") and window.station.recipe.name == first
    assert "before choosing another" in window.log.toPlainText()
    window.actions_.cancel()
    qtbot.waitUntil(lambda: not window.actions_.busy, timeout=10000)
    # no station to put on another recipe: said, not a traceback
    station, window.station = window.station, None
    try:
        assert not cal.choose_recipe("35mil") and "The station is not ready" in window.log.toPlainText()
    finally:
        window.station = station


def test_a_steps_fault_is_told_in_sentences_with_one_full_stop_each():
    from ledloc_gui.core.station.positioning import ChipLost
    from ledloc_gui.gui.wizard.work_page import advice_for
    from ledloc_gui.hardware.errors import DeviceError, StageAlarm

    for exc in (DeviceError("The controller was reset during the move. Check the position."),
                DeviceError("The controller went away"), StageAlarm("Hard limit"), ChipLost("No chip was found.")):
        text = advice_for(exc, "")
        assert ".." not in text and ": ." not in text
        assert str(exc).rstrip(".") + ". " in text, text


def test_a_swap_to_35_mil_chips_from_the_menu_takes_up_their_recipe_and_survives_a_restart(qtbot):
    win = make_window(qtbot)
    try:
        act = next(a for m in win.menuBar().findChildren(QtWidgets.QMenu) if "to other chips" in m.title()
                   for a in m.actions() if a.text().startswith("35 mil chips"))
        act.trigger()
        assert sim(win).wafer.spec.chip.name == "35mil" and win.station.recipe.name == "35mil"
        assert "Recipe 35mil" in win.log.toPlainText()
        truth = sim(win).truth_params()
    finally:
        win.shutdown()
    again = make_window(qtbot)
    try:
        assert sim(again).swaps == 1 and sim(again).wafer.spec.chip.name == "35mil"
        assert sim(again).truth_params() == truth
    finally:
        again.shutdown()


def test_the_counts_of_frames_and_moves_chosen_are_kept_for_the_next_wizard_and_restart(qtbot):
    win = make_window(qtbot)
    try:
        wiz = open_wizard(win, qtbot)
        walk_to(wiz, qtbot, "image")
        wiz.currentPage().frames.setValue(7)
        page = run_step(wiz, qtbot)
        assert page.isComplete() and win.calibration.wizard.session.frames == 7
        cancel(wiz)
        qtbot.waitUntil(lambda: not wiz.isVisible(), timeout=3000)
        again = open_wizard(win, qtbot)
        assert next(p for p in map(again.page, again.pageIds()) if hasattr(p, "frames")).frames.value() == 7
        cancel(again)
    finally:
        win.shutdown()
    assert Settings.load().data["ui"]["wizard_frames"] == 7, "and after a restart"


def test_the_counts_are_kept_on_the_windows_thread_not_the_jobs(qtbot, monkeypatch):
    import threading

    win = make_window(qtbot)
    try:
        threads = []
        real = win.save_settings
        monkeypatch.setattr(win, "save_settings", lambda: (threads.append(threading.current_thread()), real()))
        wiz = open_wizard(win, qtbot)
        walk_to(wiz, qtbot, "image")
        wiz.currentPage().frames.setValue(9)
        run_step(wiz, qtbot)
        assert threads and all(t is threading.main_thread() for t in threads)
        cancel(wiz)
    finally:
        win.shutdown()


def test_the_swaps_a_settings_file_records_are_read_whatever_it_holds():
    from ledloc_gui.gui.station_actions import swaps_made

    assert swaps_made(2) == ["", ""], "an older file: the count of swaps of the same chips"
    assert swaps_made(["", "35mil"]) == ["", "35mil"]
    for bad in (10 ** 13, -1, True, "3", ["99mil"], [""] * 101, None, {"a": 1}):
        assert swaps_made(bad) == [], bad


def test_a_station_never_calibrated_shows_the_way_to_the_wizard(window, qtbot):
    """NOT calibrated in the status bar comes with a button to the wizard (after a swap to a new
    wafer type there is no drift to call for one), which opens it at its first page; once
    calibrated, the button goes until a drift calls for RECALIBRATE…."""
    st = window.station
    assert not st.calibrated and not st.drift_status().recalibrate
    button = window.calibration.drift_button
    assert button.isVisible() and button.text() == "CALIBRATE…"
    assert "NOT calibrated" in window.calibration_label.text()
    button.click()
    wiz = window.calibration.wizard
    qtbot.waitUntil(wiz.isVisible, timeout=3000)
    assert PAGES[wiz.startId()] == PAGES[wiz.currentId()] == "recipe"
    cancel(wiz)
    calibrate_headless(window, qtbot)
    window.update_station_status()
    assert not button.isVisible()
    _drifted(window, 0.5, 0.0)
    assert button.isVisible() and button.text() == "RECALIBRATE…"
    assert "Press RECALIBRATE… in the status bar" in window.log.toPlainText()


def test_the_calibrate_button_goes_with_the_station(window, qtbot, monkeypatch):
    """A device change after which no station can be set up: no button to a wizard that cannot
    run (a click on the one left raised AttributeError)."""
    import ledloc_gui.gui.main_window as mw

    def no_station(*a, **k):
        raise OSError("the data folder is gone")

    monkeypatch.setattr(mw, "build_station", no_station)
    window.switch_devices(open_devices(preset="default", seed=3, clock=VirtualClock()))
    assert window.station is None and "no station" in window.calibration_label.text()
    assert not window.calibration.drift_button.isVisible()
    assert window.calibration.open_for_drift() is None
    assert "The station is not ready" in window.log.toPlainText()


def test_the_calibration_age_goes_on_counting_and_compare_says_what_it_needs(window, qtbot):
    import os

    import ledloc_gui.gui.main_window as mw

    calibrate_headless(window, qtbot)
    window.update_station_status()
    assert "0 min old" in window.calibration_label.text()
    f = window.station.profiles.active_file()
    t = f.stat().st_mtime - 3 * 3600
    os.utime(f, (t, t))
    window._station_status_at -= mw.STATION_STATUS_EVERY_S     # as if the half minute had passed
    window._update_status()
    assert "3.0 h old" in window.calibration_label.text()
    assert window.live.um_per_px == pytest.approx(window.station.scale_um_per_px)
    assert window.live.um_per_px != window.station.recipe.nominal_scale_um_per_px, "the calibration's scale"
    # a profile of an earlier session has no pairs to compare on: the menu item says so, not greyed
    assert window.calibration.compare_action.isEnabled()
    window.calibration.compare_action.trigger()
    assert "the comparison fits the models to the chip pairs a calibration wizard run collects" \
        in window.log.toPlainText()
