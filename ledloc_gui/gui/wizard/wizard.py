"""The calibration wizard after a wafer swap (the paper's section 4.1 and Fig. 15).

Eight pages over one Recalibration session; the work of each runs in a worker as the
window's job, so STOP in the main window halts it too. Esc is STOP here as there. Cancel
stops the table, asks before it drops what was measured, and leaves everything as it was:
the recipe in use when the wizard opened and its profile; no calibration is saved before
Finish (a recipe made or changed on the first page is saved at once, and said to be).
"""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

from ...core.station.recalibration import STAGES, Recalibration
from ...core.words import listing
from ..screen import fit_to_screen
from .calibrate_pages import CollectPage, SavePage, SolvePage, VerifyPage
from .measure_pages import ImagePage, TablePage
from .setup_pages import FocusPage, RecipePage
from .work_page import WorkPage

PAGES = ("recipe", "focus", "image", "table", "collect", "solve", "verify", "save")


def kept(station) -> str:
    """What stays in force when the wizard saves nothing, for the station in use."""
    if station is not None and station.calibrated:
        return "No calibration was saved: the previous calibration profile is still the active one."
    why = ("its profile cannot be used; see the messages" if station is not None and station.profile_unusable
           else "this recipe has no calibration profile yet")
    return f"No calibration was saved: the station stays uncalibrated ({why})."


class CalibrationWizard(QtWidgets.QWizard):
    def __init__(self, host, start: str | None = None, reason: str = ""):
        super().__init__(host)
        self.host = host
        self.session = Recalibration(host.station)
        self.start_recipe = host.station.recipe.name     # what Cancel goes back to
        # what page 1 did to recipe files, which it does at once: name -> saved, deleted or reset
        self.recipe_changes: dict[str, str] = {}
        self._stopped_a_step = False                     # Cancel stopped a running step
        self.leave_question: QtWidgets.QMessageBox | None = None
        self.setWindowTitle("Calibration wizard")
        self.setWizardStyle(QtWidgets.QWizard.WizardStyle.ClassicStyle)
        self.setOption(QtWidgets.QWizard.WizardOption.NoBackButtonOnStartPage, True)
        self.resize(*fit_to_screen(1100, 820))     # its buttons must stay on a laptop's screen
        self.recipe_page = RecipePage(self)
        self.focus_page = FocusPage(self)
        self.image_page = ImagePage(self)
        self.table_page = TablePage(self)
        self.collect_page = CollectPage(self)
        self.solve_page = SolvePage(self)
        self.verify_page = VerifyPage(self)
        self.save_page = SavePage(self)
        for i, p in enumerate((self.recipe_page, self.focus_page, self.image_page, self.table_page,
                               self.collect_page, self.solve_page, self.verify_page, self.save_page)):
            self.setPage(i, p)
        if start is not None:
            self.setStartId(PAGES.index(start))
        if reason:
            self.page(self.startId()).setSubTitle(reason)
        self.comparison = None
        self.accepted.connect(self._finished)

    def page_named(self, name: str) -> QtWidgets.QWizardPage:
        return self.page(PAGES.index(name))

    def new_session(self) -> None:
        """A new recipe (a rebuilt station): start the measurements afresh."""
        self.session = Recalibration(self.host.station, self.session.frames, self.session.returns)

    def running_page(self) -> WorkPage | None:
        p = self.currentPage()
        return p if isinstance(p, WorkPage) and p.running else None

    def compare_models(self):
        from ..model_comparison import compare_session

        if self.session.flow is None or not len(self.session.flow.uv):
            return None
        self.comparison = compare_session(self.session, self)
        return self.comparison

    def keyPressEvent(self, event) -> None:
        # Esc is STOP in the whole station: halt the table and the running step, keep the wizard
        # and what it measured (a dialog's Esc would throw them away)
        if event.key() == QtCore.Qt.Key.Key_Escape:
            self.host.stop_all()
            event.accept()
            return
        super().keyPressEvent(event)

    def measured(self) -> list[str]:
        """The steps whose results Cancel would drop."""
        return [name for name in STAGES if self.session.done(name)]

    def kept_words(self) -> str:
        """What stays in force if nothing is saved, as the pages tell it."""
        host = self.host
        if host.station is not None and host.station.recipe.name != self.start_recipe:
            return (f"No calibration was saved; Cancel goes back to the recipe {self.start_recipe} and its profile "
                    f"(this one, {host.station.recipe.name}, has none yet)." + self.recipes_note())
        return kept(host.station) + self.recipes_note()

    def recipes_note(self) -> str:
        """What page 1 did to recipe files (at once, as it does), which leaving does not take back."""
        parts = []
        for what, words in (("saved", "made or changed here stay as saved"), ("deleted", "deleted here stay deleted"),
                            ("reset", "put back to the shipped ones here stay so")):
            names = [n for n, w in self.recipe_changes.items() if w == what]
            if names:
                parts.append(f"Recipes {words}: {listing(names)}.")
        return "".join(" " + p for p in parts)

    def reject(self, ask: bool = True) -> None:
        """Cancel: stop the table at once; then, if anything was measured and not saved, ask
        before dropping it (ask=False: the window is closing); leaving puts back the recipe the
        wizard opened with."""
        page = self.running_page()
        self._stopped_a_step = page is not None
        if page is not None:
            page.job.cancel()
            page.job.join(2.0)
        done = self.measured()
        if ask and done and self.session.saved_any is None:
            self._ask_leave(done)
            return
        self.leave(closing=not ask)

    def _ask_leave(self, done: list[str]) -> None:
        names = {"image": "image repeatability", "table": "table repeatability", "collect": "the collected chips",
                 "solve": "the solution", "verify": "the verification"}
        box = QtWidgets.QMessageBox(QtWidgets.QMessageBox.Icon.Question, "Leave the calibration wizard?",
                                    "Leave the wizard? What it measured (" + ", ".join(names[d] for d in done) +
                                    ") is dropped, and no calibration is saved.", parent=self)
        leave = box.addButton("Leave", QtWidgets.QMessageBox.ButtonRole.DestructiveRole)
        stay = box.addButton("Stay", QtWidgets.QMessageBox.ButtonRole.RejectRole)
        box.setDefaultButton(stay)             # Enter and Esc keep the measurements
        box.setEscapeButton(stay)
        box.finished.connect(lambda _: self.leave() if box.clickedButton() is leave else None)
        self.leave_question = box
        box.open()             # not exec(): the live view goes on behind it

    LEAVE_WAIT_TRIES = 100     # x 20 ms: how long leaving waits for a cancelled step's end to arrive

    def leave(self, closing: bool = False, tries: int = 0) -> None:
        """Close without saving (or after Finish saved and the report failed). closing: the
        window closes too (its devices with it): the recipe is put back for the next start only."""
        if not closing and self.host.actions_.busy and tries < self.LEAVE_WAIT_TRIES:
            # a cancelled step's end is still on its way to this thread: the station it ran on must
            # not be rebuilt under it (the table is stopped already)
            QtCore.QTimer.singleShot(20, lambda: self.leave(closing, tries + 1))
            return
        if self.leave_question is not None and self.leave_question.isVisible():
            self.leave_question.done(0)        # the window closes under it
        self.leave_question = None
        self.focus_page.leave()
        self.session.abandon()
        saved = self.session.saved_any
        if saved is None:
            stopped = ": the table was stopped" if self._stopped_a_step else ""
            self.host.report(f"Calibration wizard cancelled{stopped}. " + self._put_back(closing) + self.recipes_note())
        else:
            # Finish saved the profile, then the report could not be written (and a step may have
            # been redone since): the saved profile stands
            self.host.report(f"Calibration wizard closed: the profile {saved.name} that Finish saved is the "
                             "active one; the calibration report was not written.")
            self.host.update_station_status()
        super().reject()

    def _put_back(self, closing: bool) -> str:
        """The recipe the wizard opened with back in use (its first page may have changed it), in words."""
        host = self.host
        if host.station is None or host.station.recipe.name == self.start_recipe:
            return kept(host.station)
        if closing:
            host.settings.data["hardware"]["recipe"] = self.start_recipe
            return f"The recipe {self.start_recipe} it opened with is chosen again for the next start."
        if host.actions_.busy:
            return (f"The station stays on the recipe {host.station.recipe.name}: the cancelled step did not end. "
                    f"Calibration → Recipe takes {self.start_recipe} up again once it has.")
        try:
            host.calibration.use_recipe(self.start_recipe)
        except (ValueError, OSError) as exc:
            return (f"The recipe {self.start_recipe} it opened with could not be put back ({exc}); "
                    f"the station uses {host.station.recipe.name}.")
        return f"The recipe {self.start_recipe} it opened with is back in use. " + kept(host.station)

    def _finished(self) -> None:
        self.focus_page.leave()
        self.session.abandon()
        if self.session.saved_path is not None:
            self.host.calibration.recalibrated(self.session)
