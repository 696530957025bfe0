"""The calibration wizard after a wafer swap (the paper's section 4.1 and Fig. 15).

Eight pages over one Recalibration session; the work of each runs in a worker as the
window's job, so STOP in the main window halts it too. Cancel stops the table and leaves
the previous profile active; nothing is saved before Finish.
"""

from __future__ import annotations

from PySide6 import QtWidgets

from ...core.station.recalibration import Recalibration
from ..screen import fit_to_screen
from .calibrate_pages import CollectPage, SavePage, SolvePage, VerifyPage
from .measure_pages import ImagePage, TablePage
from .setup_pages import FocusPage, RecipePage
from .work_page import WorkPage

PAGES = ("recipe", "focus", "image", "table", "collect", "solve", "verify", "save")


class CalibrationWizard(QtWidgets.QWizard):
    def __init__(self, host, start: str | None = None, reason: str = ""):
        super().__init__(host)
        self.host = host
        self.session = Recalibration(host.station)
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

    def reject(self) -> None:
        """Cancel: stop the table at once and leave; the previous profile stays active."""
        page = self.running_page()
        if page is not None:
            page.job.cancel()
            page.job.join(2.0)
        self.focus_page.leave()
        self.session.abandon()
        saved = self.session.saved_any
        if saved is None:
            self.host.report("Calibration wizard cancelled: the table was stopped and the previous calibration "
                             "profile is still the active one.")
        else:
            # Finish saved the profile, then the report could not be written (and a step may have
            # been redone since): the saved profile stands
            self.host.report(f"Calibration wizard closed: the profile {saved.name} that Finish saved is the "
                             "active one; the calibration report was not written.")
            self.host.update_station_status()
        super().reject()

    def _finished(self) -> None:
        self.focus_page.leave()
        self.session.abandon()
        if self.session.saved_path is not None:
            self.host.calibration.recalibrated(self.session)
