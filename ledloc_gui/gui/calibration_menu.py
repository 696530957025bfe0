"""The Calibration menu: the wizard, the model comparison of the last calibration, and the
drift warning in the status bar that opens the wizard at the step the drift calls for."""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

from ..core.station.drift import where_to_recalibrate
from ..station_setup import build_station


class CalibrationActions(QtCore.QObject):
    def __init__(self, win):
        super().__init__(win)
        self.w = win
        self.wizard = None
        self.last_session = None
        menu = win.calibration_menu
        wiz = menu.addAction("Calibration &wizard…")
        wiz.setShortcut(QtGui.QKeySequence("Ctrl+K"))
        wiz.triggered.connect(lambda: self.open_wizard())
        self.compare_action = menu.addAction("&Compare models on the last calibration…")
        # always there: a greyed item says nothing of why, compare_last does (the pairs of a
        # wizard run of this session are what it compares on)
        self.compare_action.triggered.connect(self.compare_last)
        menu.addSeparator()
        # another wafer type with a profile of its own: no wizard needed to take it up again
        self.recipe_menu = menu.addMenu("&Recipe")
        self.recipe_menu.aboutToShow.connect(self._list_recipes)
        self._recipe_group = QtGui.QActionGroup(self)
        self.drift_button = QtWidgets.QPushButton("RECALIBRATE…")
        self.drift_button.setStyleSheet("color: #c62828; font-weight: bold;")
        self.drift_button.setToolTip("The calibration has drifted: open the wizard where the drift calls for")
        self.drift_button.setVisible(False)
        self.drift_button.clicked.connect(self.open_for_drift)
        win.statusBar().addPermanentWidget(self.drift_button)

    def open_wizard(self, start: str | None = None, reason: str = ""):
        from .wizard import CalibrationWizard

        if self.wizard is not None and self.wizard.isVisible():
            self.wizard.raise_()
            return self.wizard
        if self.w.station is None:
            self.w.report("The station is not ready (see the messages); the wizard needs it.")
            return None
        if self.w.actions_.busy:
            self.w.report(f"{self.w.actions_.job.name} is still running; wait for it or press STOP.")
            return None
        self.wizard = CalibrationWizard(self.w, start, reason)
        self.wizard.open()
        return self.wizard

    def _list_recipes(self) -> None:
        from ..core.recipe_store import RecipeStore

        for act in self._recipe_group.actions():
            self._recipe_group.removeAction(act)
        self.recipe_menu.clear()
        current = self.w.station.recipe.name if self.w.station is not None else None
        for name in RecipeStore().names():
            act = self.recipe_menu.addAction(name)
            act.setCheckable(True)
            act.setChecked(name == current)
            self._recipe_group.addAction(act)
            act.triggered.connect(lambda _=False, n=name: self.choose_recipe(n))

    def choose_recipe(self, name: str) -> bool:
        """Put the station on another recipe, with that recipe's active calibration profile (or
        none yet, which is said); a running job or a wizard keeps the one it has."""
        w = self.w
        if w.station is None:
            w.report("The station is not ready (see the messages); no recipe can be taken up.")
            return False
        if name == w.station.recipe.name:
            return True
        if w.actions_.busy:
            w.report(f"{w.actions_.job.name} is running on the recipe {w.station.recipe.name}; "
                     "wait for it or press STOP before choosing another.")
            return False
        if self.wizard is not None and self.wizard.isVisible():
            w.report("The calibration wizard is open: choose the recipe on its first page.")
            return False
        try:
            self.use_recipe(name)
        except (KeyError, ValueError, OSError) as exc:
            w.report(f"The recipe {name} cannot be used: {exc}. The station stays on {w.station.recipe.name}.")
            return False
        st = w.station
        if st.calibrated:
            w.report(f"The station uses {st.recipe.name} with its calibration profile {st.profile.name}.")
        else:
            w.report(f"The station uses {st.recipe.name}, uncalibrated: this recipe has no usable calibration "
                     "profile yet; the calibration wizard (Ctrl+K) makes one.")
        return st.recipe.name == name

    def open_for_drift(self):
        st = self.w.station
        if st is None or (not st.calibrated and not st.drift_status().recalibrate):
            # never calibrated, and nothing measured since: the wizard from its first page (which
            # says so when there is no station to calibrate)
            return self.open_wizard()
        step, why = where_to_recalibrate(st.drift_status(), st.systematic_error_um)
        return self.open_wizard(step, why)

    def show_drift(self, recalibrate: bool, calibrated: bool = True) -> None:
        """The status bar's button: RECALIBRATE… on a drift, CALIBRATE… while the recipe has no
        calibration (a new wafer type, or a station never calibrated), so that the way to the
        wizard is in sight wherever the label says the station is not calibrated."""
        self.drift_button.setVisible(recalibrate or not calibrated)
        if calibrated:
            self.drift_button.setText("RECALIBRATE…")
            self.drift_button.setToolTip("The calibration has drifted: open the wizard where the drift calls for")
        else:
            self.drift_button.setText("CALIBRATE…")
            self.drift_button.setToolTip("This recipe has no calibration: the station runs on the nominal scale. "
                                         "Open the calibration wizard (Ctrl+K)")

    # ---- the wizard's hooks into the window ------------------------------------------------------
    def use_recipe(self, name: str) -> None:
        """Rebuild the station for another recipe (its profiles and budget) and remember it."""
        w = self.w
        station = build_station(w.devices, name)
        if w.station is not None and w.station.results is not None:
            w.station.results.close()
        w.station = station
        for m in station.messages:
            w.report(m)
        w.live_detector.chip_size_px = station.ctx.chip_size_px
        w.settings.data["hardware"]["recipe"] = name
        w.save_settings()
        w.report(f"Recipe {name}: chip {station.recipe.chip_width_um:g} x {station.recipe.chip_height_um:g} µm.")
        self.apply_lighting(station.recipe)
        w.update_station_status()

    def apply_lighting(self, recipe) -> None:
        """The recipe's exposure and gain, where it has them and the camera takes them."""
        cam = self.w.devices.camera
        for key, value in (("exposure_ms", recipe.exposure_ms), ("gain", recipe.gain)):
            if value:
                try:
                    cam.set(key, value)
                except Exception as exc:   # told, and the camera keeps its own setting
                    self.w.report(f"The recipe's {key.replace('_ms', '')} ({value:g}) could not be set: {exc}")
        self.w.camera_panel.set_camera(cam)

    def recalibrated(self, session) -> None:
        self.last_session = session
        v = session.verification
        self.w.report(f"Calibration wizard: profile {session.saved_path.name} saved and active "
                      f"({session.solution.final.model}, verified within ±{v.max_axis_error_um:.2f} µm on each axis, "
                      f"budget ±{session.budget_um:.2f} µm).")
        self.w.update_station_status()

    def compare_last(self):
        from .model_comparison import compare_session

        s = self.last_session
        if s is None or s.flow is None:
            self.w.report("No calibration made in this session yet: the comparison fits the models to the chip "
                          "pairs a calibration wizard run collects (a profile saved before keeps only its fit). "
                          "Run the calibration wizard first (Ctrl+K).")
            return None
        self.dialog = compare_session(s, self.w)
        return self.dialog
