"""The wizard's first pages: the recipe, then focus and lighting against a live readout."""

from __future__ import annotations

import json

from PySide6 import QtCore, QtWidgets

from ...core.recipe_store import RecipeExists, RecipeStore
from ...core.recipes import SHIPPED, ProfileStore
from ...core.station.calibration_flow import verified_text
from ...core.station.focus import focus_reading
from ...station_setup import recipe_for
from ..camera_panel import CameraPanel
from ..live_view import LiveView
from ..dialog_parts import save_file_name
from ..recipe_dialog import RecipeDialog


class RecipePage(QtWidgets.QWizardPage):
    def __init__(self, wizard):
        super().__init__()
        self.wiz = wizard
        self.store = RecipeStore()
        self.clash: str | None = None     # the name an import found taken (Import… then offers to replace it)
        self.setTitle("1. Chip type")
        lay = QtWidgets.QVBoxLayout(self)
        intro = QtWidgets.QLabel("Choose the recipe of the wafer now on the table. It gives the chip size the "
                                 "detector looks for, the pitch, the lighting and the error budget, and it keeps "
                                 "the calibration profiles made for it.")
        intro.setWordWrap(True)
        lay.addWidget(intro)
        row = QtWidgets.QHBoxLayout()
        self.combo = QtWidgets.QComboBox()
        self.combo.currentTextChanged.connect(self._show)
        row.addWidget(self.combo, 1)
        for text, fn in (("New…", self.new_recipe), ("Edit…", self.edit_recipe), ("Import…", self._import_dialog),
                         ("Export…", self._export_dialog), ("Delete", self._delete_asked)):
            b = QtWidgets.QPushButton(text)
            b.clicked.connect(fn)
            row.addWidget(b)
        lay.addLayout(row)
        self.details = QtWidgets.QLabel("")
        self.details.setWordWrap(True)
        self.details.setTextFormat(QtCore.Qt.TextFormat.RichText)
        self.details.setAlignment(QtCore.Qt.AlignmentFlag.AlignTop)
        lay.addWidget(self.details, 1)
        self.problem = QtWidgets.QLabel("")
        self.problem.setWordWrap(True)
        self.problem.setStyleSheet("color: #c62828;")
        lay.addWidget(self.problem)
        self.reload(self.wiz.host.station.recipe.name if self.wiz.host.station else None)

    def reload(self, select: str | None = None) -> None:
        names = self.store.names()
        self.combo.blockSignals(True)
        self.combo.clear()
        self.combo.addItems(names)
        self.combo.blockSignals(False)
        if select in names:
            self.combo.setCurrentText(select)
        self._show(self.combo.currentText())
        # what is wrong now, and nothing older (a failed import stays told until the next change)
        self.problem.setText("\n".join(self.store.problems))

    @property
    def chosen(self) -> str:
        return self.combo.currentText()

    def _profiles(self, name: str) -> ProfileStore:
        return ProfileStore(name, self.wiz.host.station.profiles.dir.parent)

    def _nominal_scale(self, r) -> float:
        """The nominal scale the station will use with recipe r (station_setup.recipe_for: on
        the simulated camera, its lens's data sheet, not the figure in the recipe's file)."""
        try:
            return recipe_for(self.wiz.host.devices, r.name).nominal_scale_um_per_px
        except ValueError:               # the recipe's file cannot be read now: the figure shown
            return r.nominal_scale_um_per_px

    def _show(self, name: str) -> None:
        if not name:
            return
        try:
            r = self.store.get(name)
        except KeyError:
            return
        ps = self._profiles(name)
        budget = ps.load_budget()
        rows = [f"<b>{r.name}</b>: chip {r.chip_width_um:g} × {r.chip_height_um:g} µm, pitch {r.pitch_x_um:g} × "
                f"{r.pitch_y_um:g} µm, lens {self._nominal_scale(r):g} µm/px nominal",
                "Lighting: " + (f"exposure {r.exposure_ms:g} ms" if r.exposure_ms else "the camera's exposure")
                + (f", gain {r.gain:g}×" if r.gain else ""),
                f"Fine positioning to within {r.positioning_tolerance_um:g} µm",
                "Error budget: " + (f"{budget:.2f} µm (measured on this station)" if budget else
                                    f"{r.budget_um:.2f} µm (not yet measured here)")]
        active = ps.active_file()
        hist = ps.history()
        if hist:
            rows.append(f"Calibration profiles ({len(hist)}, newest first):")
            for p in reversed(hist[-6:]):
                try:
                    d = json.loads(p.read_text())
                    what = ", ".join(x for x in (d.get("model", "?"), verified_text(d.get("verification"))) if x)
                except (OSError, ValueError):
                    what = "cannot be read"
                mark = " ← active" if active is not None and p.name == active.name else ""
                rows.append(f"&nbsp;&nbsp;{p.stem}: {what}{mark}")
        else:
            rows.append("No calibration profile yet for this chip type.")
        self.details.setText("<br>".join(rows))

    # ---- recipes --------------------------------------------------------------------------------
    def new_recipe(self) -> RecipeDialog:
        base = self.store.get(self.chosen) if self.chosen else self.wiz.host.station.recipe
        dlg = RecipeDialog(base, self.store.names(), self)
        dlg.accepted.connect(lambda: self._created(dlg.recipe))
        dlg.open()
        self.dialog = dlg
        return dlg

    def edit_recipe(self) -> RecipeDialog | None:
        """Change the chosen recipe (a shipped one is kept as it was shipped and overlaid)."""
        try:
            base = self.store.get(self.chosen)
        except KeyError:
            return None
        dlg = RecipeDialog(base, self.store.names(), self, edit=True)
        dlg.accepted.connect(lambda: self._edited(dlg.recipe))
        dlg.open()
        self.dialog = dlg
        return dlg

    def _edited(self, recipe) -> None:
        if self._created(recipe):
            self._take_up(recipe.name)

    def _take_up(self, name: str) -> None:
        """A recipe saved anew (edited, or imported over it) that is the recipe in use: the
        station takes the change at once, not at the next start."""
        host = self.wiz.host
        if host.station is not None and host.station.recipe.name == name:
            try:
                host.calibration.use_recipe(name)
            except (ValueError, OSError) as exc:
                told = self.problem.text()       # a damaged file set aside stays told
                self.problem.setText("\n".join(t for t in (told, f"Saved, but the station cannot use it: {exc}") if t))
                return
            self.wiz.new_session()

    def _created(self, recipe) -> bool:
        try:
            self.store.save(recipe)
        except OSError as exc:
            self.problem.setText(f"The recipe could not be saved: {exc}")
            return False
        self.wiz.recipe_changes[recipe.name] = "saved"
        self._saved(recipe.name)
        return True

    def _saved(self, name: str) -> None:
        self.problem.setText("")
        self.reload(name)
        kept = [f"The damaged file {old.name} was set aside as {new.name}." for old, new in self.store.set_aside]
        if kept:
            self.problem.setText("\n".join([*kept, self.problem.text()]).strip())

    def _import_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self, "Import recipe", "", "Recipes (*.json)")
        if path and not self.import_recipe(path) and self.clash is not None:
            ask = QtWidgets.QMessageBox.question(
                self, "Replace recipe", f"A recipe named {self.clash!r} exists already. Replace it with the one "
                                        f"in {path}? Its calibration profiles stay.")
            if ask == QtWidgets.QMessageBox.StandardButton.Yes:
                self.import_recipe(path, replace=True)

    def import_recipe(self, path: str, replace: bool = False) -> bool:
        """Import a recipe file; False (and clash: the name) when a recipe of its name exists."""
        self.clash = None
        try:
            r = self.store.import_file(path, replace=replace)
        except RecipeExists as exc:
            self.clash = exc.name
            self.problem.setText(f"Not imported: a recipe named {exc.name!r} exists already.")
            return False
        except (ValueError, OSError) as exc:
            self.problem.setText(f"Not imported: {exc}")
            return False
        self.wiz.recipe_changes[r.name] = "saved"
        self._saved(r.name)
        self._take_up(r.name)
        return True

    def _export_dialog(self) -> None:
        path = save_file_name(self, "Export recipe", f"{self.chosen}.json", "Recipes (*.json)", "json")
        if path:
            self.export_recipe(path)

    def export_recipe(self, path: str) -> bool:
        try:
            self.store.export(self.chosen, path)
        except (KeyError, OSError) as exc:
            self.problem.setText(f"Not exported: {exc}")
            return False
        self.problem.setText(f"Exported {self.chosen} to {path}.")
        return True

    def _delete_asked(self) -> None:
        shipped = self.chosen in SHIPPED
        what = (f"Delete your changes to {self.chosen}? The shipped {self.chosen} comes back." if shipped else
                f"Delete the recipe {self.chosen}? Its calibration profiles stay on disk.")
        if QtWidgets.QMessageBox.question(self, "Delete recipe", what) == QtWidgets.QMessageBox.StandardButton.Yes:
            self.delete_recipe()

    def delete_recipe(self) -> None:
        host = self.wiz.host
        in_use = {host.settings.data["hardware"].get("recipe") or None,
                  host.station.recipe.name if host.station is not None else None}
        if self.chosen in in_use:
            self.problem.setText(f"{self.chosen} is the recipe in use; choose another and move on with it "
                                 f"before deleting this one.")
            return
        name = self.chosen
        try:
            self.store.delete(name)
        except (ValueError, KeyError, OSError) as exc:
            self.problem.setText(str(exc))
            return
        self.wiz.recipe_changes[name] = "reset" if name in SHIPPED else "deleted"
        self.reload(name if name in SHIPPED else None)
        if not self.problem.text():
            self.problem.setText(f"Deleted your changes to {name}: the shipped one is back." if name in SHIPPED
                                 else f"Deleted the recipe {name}.")

    def validatePage(self) -> bool:
        """Moving on with another recipe rebuilds the station for it (its profiles, its budget)."""
        host = self.wiz.host
        if host.station is not None and self.chosen == host.station.recipe.name:
            return True
        try:
            host.calibration.use_recipe(self.chosen)
        except (ValueError, OSError) as exc:
            self.problem.setText(f"The station cannot use this recipe: {exc}")
            return False
        self.wiz.new_session()
        return True


class FocusPage(QtWidgets.QWizardPage):
    """Live readout of focus and lighting; the operator adjusts lens and light against it."""

    def __init__(self, wizard):
        super().__init__()
        self.wiz = wizard
        self.setTitle("2. Focus and lighting")
        lay = QtWidgets.QHBoxLayout(self)
        left = QtWidgets.QVBoxLayout()
        intro = QtWidgets.QLabel("After a re-zoom, focus the lens and set the light while watching the numbers: "
                                 "the edge blur should be as small as you can make it, the contrast high and no "
                                 "pixel saturated. The last line says how well chips can be located with this "
                                 "picture.")
        intro.setWordWrap(True)
        left.addWidget(intro)
        self.view = LiveView()          # the operator's view: crosshair and scale bar to focus by
        left.addWidget(self.view, 1)
        lay.addLayout(left, 3)
        right = QtWidgets.QVBoxLayout()
        self.readout = QtWidgets.QLabel("Waiting for the camera…")
        self.readout.setWordWrap(True)
        self.readout.setMinimumWidth(300)
        self.verdict = QtWidgets.QLabel("")
        self.verdict.setWordWrap(True)
        right.addWidget(self.readout)
        right.addWidget(self.verdict)
        self.camera = CameraPanel()
        right.addWidget(self.camera)
        self.keep = QtWidgets.QPushButton("Keep this lighting in the recipe")
        self.keep.setToolTip("Store the exposure and gain in the recipe, so they are set whenever it is used")
        self.keep.clicked.connect(self.keep_lighting)
        right.addWidget(self.keep)
        self.kept = QtWidgets.QLabel("")
        self.kept.setWordWrap(True)
        right.addWidget(self.kept)
        right.addStretch(1)
        lay.addLayout(right, 2)
        self.reading = None
        self._timer = QtCore.QTimer(self)
        self._timer.timeout.connect(self.refresh)
        self._was_enabled = True
        self._last = self._last_det = -1

    def initializePage(self) -> None:
        host = self.wiz.host
        self.camera.set_camera(host.devices.camera)
        if host.station is not None:
            self.view.set_localization_point(*host.station.ctx.point)
            self.view.set_scale(host.station.recipe.nominal_scale_um_per_px)
        if host.live_detector is not None:
            self._was_enabled = host.live_detector.enabled
            host.live_detector.set_enabled(True)
        self._timer.start(250)

    def keep_lighting(self) -> bool:
        host = self.wiz.host
        try:
            s = host.devices.camera.settings()
        except Exception:
            s = {}
        exposure, gain = s.get("exposure_ms"), s.get("gain")
        if not isinstance(exposure, (int, float)) and not isinstance(gain, (int, float)):
            self.kept.setText("This camera does not report its exposure or gain; there is nothing to keep.")
            return False
        st = host.station
        recipe = st.recipe.with_(exposure_ms=float(exposure) if isinstance(exposure, (int, float)) else None,
                                 gain=float(gain) if isinstance(gain, (int, float)) else None)
        # the station's recipe carries this station's lens scale; the stored one keeps its own
        stored = RecipeStore().get(recipe.name).with_(exposure_ms=recipe.exposure_ms, gain=recipe.gain)
        try:
            RecipeStore().save(stored)
        except OSError as exc:
            self.kept.setText(f"The recipe could not be saved: {exc}")
            return False
        st.recipe = recipe
        what = [f"exposure {recipe.exposure_ms:g} ms"] if recipe.exposure_ms else []
        what += [f"gain {recipe.gain:g}×"] if recipe.gain else []
        self.kept.setText(f"Kept in {recipe.name}: {', '.join(what)}.")
        return True

    def leave(self) -> None:
        self._timer.stop()
        host = self.wiz.host
        if host.live_detector is not None:
            host.live_detector.set_enabled(self._was_enabled)

    def validatePage(self) -> bool:
        self.leave()
        return True

    def cleanupPage(self) -> None:
        self.leave()

    def refresh(self) -> None:
        host = self.wiz.host
        live = host.live_detector.latest() if host.live_detector is not None else None
        frame = host.grabber.latest()
        if frame is not None and frame.offset == (0, 0) and frame.index != self._last:
            self.view.show_frame(frame.image)
            self._last = frame.index
        if live is None or frame is None or live.frame_index == self._last_det:
            return                      # nothing new to read
        self._last_det = live.frame_index
        scale = host.station.recipe.nominal_scale_um_per_px if host.station else None
        self.reading = focus_reading(live.result, frame.image, scale)
        self.readout.setText("\n".join(self.reading.lines()))
        if self.reading.good:
            self.verdict.setText("Good: focus and lighting are fit for calibration.")
            self.verdict.setStyleSheet("color: #2e7d32; font-weight: bold;")
        else:
            self.verdict.setText("\n".join(self.reading.advice))
            self.verdict.setStyleSheet("color: #ef6c00; font-weight: bold;")
