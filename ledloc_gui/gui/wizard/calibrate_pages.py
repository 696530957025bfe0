"""The calibration pages: collect, solve (alpha first, the tilts only if needed), verify, save."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6 import QtCore, QtWidgets

from ...core.settings import data_dir
from ..error_plots import ErrorComparison
from .chip_map import ChipMap
from .work_page import WorkPage


def _verdict(label: QtWidgets.QLabel, ok: bool, text: str) -> None:
    label.setText(text)
    label.setStyleSheet(f"font-size: 15px; font-weight: bold; color: {'#2e7d32' if ok else '#c62828'};")


class CollectPage(WorkPage):
    stage = "collect"
    start_text = "Collect the chips"
    again_text = "Collect again"

    def __init__(self, wizard):
        super().__init__(wizard, "5. Collect",
                         "The table centres five well-spread chips of one image, nearest to the crosshair first, "
                         "after one a couple of chips out that fixes the rotation well enough to find the far ones. "
                         "The map is refined after each, so even a large rotation after the swap cannot make it "
                         "centre a neighbour. Each chip gives a pair: where it was in the image, and the table move "
                         "that centred it.")
        self.map = ChipMap()
        self.body.insertWidget(0, self.map, 4)

    def work(self, progress, cancel):
        return self.session.collect(progress, cancel)

    def on_progress(self, p) -> None:
        self.map.follow(p)

    def show_result(self) -> None:
        s = self.session
        if not s.done("collect"):
            self.result_label.setText("")
            return
        self.map.finish()
        self.result_label.setText(f"{s.collected} chips collected.")


class SolvePage(WorkPage):
    stage = "solve"
    start_text = "Solve and check"
    again_text = "Solve again"

    def __init__(self, wizard):
        super().__init__(wizard, "6. Solve",
                         "First the camera rotation alpha and the scale are solved from the collected chips and "
                         "compensated. The result is checked by positioning other chips (5 × 5 in S order, fewer "
                         "when the field holds fewer unused ones): if the largest error stays inside the error "
                         "budget, and the chips collected and checked so far show no pattern that a richer model "
                         "would explain by more than a quarter of the budget at the field corners, that is the "
                         "calibration. Only otherwise are the tilts beta and gamma (and lens distortion) solved as "
                         "well: they matter far less than alpha and need more points to be seen at all.")
        self.compare = QtWidgets.QPushButton("Compare models…")
        self.compare.setToolTip("The same pairs fitted by the common, the paper's and the chosen model")
        self.compare.clicked.connect(self.wiz.compare_models)
        self.compare.setEnabled(False)
        self.options.addStretch(1)
        self.options.addWidget(self.compare)

    def work(self, progress, cancel):
        return self.session.solve(progress, cancel)

    def show_result(self) -> None:
        s = self.session
        self.compare.setEnabled(s.solution is not None)
        if s.solution is None:
            self.result_label.setText("")
            return
        sol = s.solution
        c = sol.check
        rows = [f"<b>Step 1, rotation and scale: alpha = {sol.step1.params['alpha_deg']:.4f}° "
                f"± {sol.step1.stderr.get('alpha_deg') or 0:.4f}°, "
                f"scale = {sol.step1.params['scale_um_per_px']:.5f} µm/px</b>",
                _param_table(s.parameter_table(sol.step1)),
                f"Check on {len(c.errors_um)} other chips: max error {c.max_axis_error_um:.2f} µm along an axis "
                f"({c.max_error_um:.2f} µm in length), RMS {c.rms_error_um:.2f} µm, against the budget of "
                f"±{s.budget_um:.2f} µm on each axis ({s.budget_source})."]
        if sol.needs_full:
            rows.append(f"<b>{sol.decisions[1]}</b> Model chosen: {sol.step2.model}.")
            rows.append(_param_table(s.parameter_table(sol.step2)))
            rows += [f"<i>Note: {w}.</i>" for w in sol.step2.warnings[:3]]
        else:
            rows.append("<b>Within the budget: beta and gamma are not needed.</b> Solving them from so few points "
                        "would add their noise to every move.")
        self.result_label.setText("<br>".join(rows))


PLAIN_NAMES = {"alpha_deg": "alpha, camera rotation (°)", "scale_um_per_px": "scale (µm/px)",
               "beta_deg": "beta, tilt about x (°)", "gamma_deg": "gamma, tilt about y (°)",
               "nonorthogonality_deg": "table axes out of square (°)", "y_scale_ratio": "y scale / x scale",
               "k1": "lens distortion k1", "keystone_u_ppm_per_mm": "keystone along u (ppm/mm)",
               "keystone_v_ppm_per_mm": "keystone along v (ppm/mm)"}


def _param_table(rows) -> str:
    cells = "".join(
        f"<tr><td>{PLAIN_NAMES.get(r['name'], r['name'])}</td><td>{_num(r['value'])}</td><td>± {_num(r['stderr'], 2)}</td>"
        f"<td>{_um(r['edge_effect_um'])}</td></tr>" for r in rows)
    return ("<table cellspacing='6'><tr><th align='left'>parameter</th><th>value</th><th>uncertainty</th>"
            f"<th>what ±1 uncertainty moves at the field edge</th></tr>{cells}</table>")


def _um(v) -> str:
    return "—" if v is None else f"{v:.3f} µm"


def _num(v, digits: int = 5) -> str:
    """A value to 5 significant digits; an uncertainty to 2 (more say nothing)."""
    return "—" if v is None else f"{v:.{digits}g}"


class VerifyPage(WorkPage):
    stage = "verify"
    start_text = "Verify"
    again_text = "Verify again"

    def __init__(self, wizard):
        super().__init__(wizard, "7. Verify",
                         "The new calibration positions chips none of the earlier steps used (5 × 5 in S order, fewer "
                         "when the field holds fewer). "
                         "Left: the error the old calibration would have made on them; right: the error now.")
        self.map = ChipMap()
        self.map.setMinimumWidth(260)
        self.plots = ErrorComparison(grid=True)
        self.plots.setMinimumHeight(360)       # two rows of plots; the wizard fits a 720 px screen
        self.verdict = QtWidgets.QLabel("")
        self.verdict.setWordWrap(True)
        self.verdict.setMinimumHeight(3 * self.verdict.fontMetrics().lineSpacing())   # no re-layout when it fills
        self.body.insertWidget(0, self.verdict)
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.plots, 4)
        row.addWidget(self.map, 1)
        self.body.insertLayout(1, row, 3)

    def initializePage(self) -> None:
        self.plots.set_field(self.session.station.camera.sensor_size)   # laid out now, not with the results
        super().initializePage()

    def work(self, progress, cancel):
        return self.session.verify(progress, cancel)

    def on_progress(self, p) -> None:
        self.map.follow(p)

    def show_result(self) -> None:
        s = self.session
        v = s.verification
        if v is None:
            self.verdict.setText("")
            self.result_label.setText("")
            return
        self.map.finish()
        pt = s.station.ctx.point
        w, h = s.station.camera.sensor_size
        # what the left map shows the errors of: the profile in use before, or none at all
        self.plots.before.setTitle("Before (previous calibration)" if s.previous is not None
                                   else "Before (no calibration: the nominal scale)")
        self.plots.after.setTitle("After (new calibration)")
        before = s.before_errors_um(v)
        # after a swap the old errors are a hundred times the new: one arrow scale would hide the new ones
        ratio = np.hypot(*before.T).max() / max(float(np.hypot(*v.errors_um.T).max()), 1e-9)
        self.plots.same_scale.setChecked(bool(ratio < 10))
        self.plots.set_runs(v.uv_px + pt, before, v.uv_px + pt, v.errors_um, field_px=float(w),
                            budget_um=s.budget_um, field_size=(w, h),
                            budget_measured=s.budget is not None or s.station.budget_measured)
        if s.passed:
            _verdict(self.verdict, True, f"PASS: every chip within ±{v.max_axis_error_um:.2f} µm on each axis "
                                         f"(largest error {v.max_error_um:.2f} µm in length, RMS {v.rms_error_um:.2f} µm), "
                                         f"inside the error budget of ±{s.budget_um:.2f} µm.")
        else:
            _verdict(self.verdict, False,
                     f"FAIL: the largest error along an axis is {v.max_axis_error_um:.2f} µm, more than the budget "
                     f"of ±{s.budget_um:.2f} µm. "
                     "Go Back: check focus and lighting, measure the budget again, or collect the chips again.")
        self.result_label.setText(v.note)

    def plots_png(self) -> bytes:
        buf = QtCore.QBuffer()
        buf.open(QtCore.QIODevice.OpenModeFlag.WriteOnly)
        self.plots.grab().save(buf, "PNG")
        return bytes(buf.data())


class SavePage(QtWidgets.QWizardPage):
    def __init__(self, wizard):
        super().__init__()
        self.wiz = wizard
        self.setTitle("8. Save")
        self.setFinalPage(True)
        lay = QtWidgets.QVBoxLayout(self)
        self.summary = QtWidgets.QLabel("")
        self.summary.setWordWrap(True)
        lay.addWidget(self.summary)
        self.decisions = QtWidgets.QLabel("")
        self.decisions.setWordWrap(True)
        lay.addWidget(self.decisions)
        self.write_report = QtWidgets.QCheckBox("Also save a report: the plots as PNG, the numbers as JSON and CSV")
        self.write_report.setChecked(True)
        lay.addWidget(self.write_report)
        row = QtWidgets.QHBoxLayout()
        self.folder = QtWidgets.QLineEdit(wizard.host.settings.data["ui"].get("report_folder")
                                          or str(data_dir() / "reports"))
        browse = QtWidgets.QPushButton("Choose folder…")
        browse.clicked.connect(self._browse)
        row.addWidget(QtWidgets.QLabel("Report folder:"))
        row.addWidget(self.folder, 1)
        row.addWidget(browse)
        lay.addLayout(row)
        self.problem = QtWidgets.QLabel("")
        self.problem.setWordWrap(True)
        self.problem.setStyleSheet("color: #c62828;")
        lay.addWidget(self.problem)
        lay.addStretch(1)
        self.report_paths: list[Path] = []

    def _browse(self) -> None:
        d = QtWidgets.QFileDialog.getExistingDirectory(self, "Report folder", self.folder.text())
        if d:
            self.folder.setText(d)

    def initializePage(self) -> None:
        s = self.wiz.session
        self.problem.setText("")
        if s.passed:
            sol = s.solution
            self.summary.setText(
                f"The {sol.final.model} calibration passed its verification (within ±"
                f"{s.verification.max_axis_error_um:.2f} µm on each axis, budget ±{s.budget_um:.2f} µm). Finish makes it the active profile of the recipe "
                f"{s.station.recipe.name}" + (" and keeps the error budget measured today." if s.budget else "."))
            self.decisions.setText("How it was decided:\n" + "\n".join(f"• {d}" for d in sol.decisions))
        else:
            self.decisions.setText("")
            self.summary.setText("The calibration did not pass its verification, so it cannot be saved. "
                                 "Go Back and redo the step that failed, or Cancel to keep the previous profile.")
        self.completeChanged.emit()

    def isComplete(self) -> bool:
        return self.wiz.session.passed

    def validatePage(self) -> bool:
        s = self.wiz.session
        try:
            if s.saved_path is None:      # a second Finish after a report failure saves once
                s.save()
        except (RuntimeError, OSError) as exc:
            self.problem.setText(f"The profile was not saved: {exc}")
            return False
        for m in s.station.take_problems():      # saved, but its run could not be recorded
            self.wiz.host.report(m)
        self.wiz.host.update_station_status()    # active from now, whatever becomes of the report
        if self.write_report.isChecked():
            # "~" is the home folder; a folder left empty or given relative would land wherever the
            # program was started from
            folder = Path(self.folder.text().strip()).expanduser()
            if not self.folder.text().strip() or not folder.is_absolute():
                self.problem.setText("The profile is saved. For the report, choose a folder (a full path, or "
                                     "Choose folder…) and press Finish again, or untick the report.")
                return False
            try:
                self.report_paths = s.write_report(folder, self.wiz.verify_page.plots_png())
            except OSError as exc:
                self.problem.setText(f"The profile is saved, but the report could not be written to "
                                     f"{folder}: {exc}. Choose another folder and press Finish again.")
                return False
            self.wiz.host.report(f"Calibration report written: {', '.join(str(p) for p in self.report_paths)}.")
            settings = self.wiz.host.settings
            settings.data["ui"]["report_folder"] = str(folder)      # offered again next time
            try:
                settings.save()
            except OSError:
                pass      # the folder is only a convenience; the report itself is written
        return True
