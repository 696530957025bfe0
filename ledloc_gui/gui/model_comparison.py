"""Model comparison: the same correspondences fitted by the common model, the paper's method
and the model the station chose, side by side (residual quivers on one arrow scale, and the
numbers), so an engineer can see why the choice was made. The fits run in a worker."""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtWidgets

from ..core.calibration import CalibrationError, fit
from .error_plots import ErrorMap, auto_scale
from .jobs import Job

TITLES = {"common": "Common (nominal scale, alpha only)", "paper": "The paper's method"}


def fit_models(uv, w, scale, budget, image_size, wd=None, chosen=None) -> list[tuple[str, object]]:
    """(label, CalibrationResult or an error message) for common, paper and the chosen model.
    chosen: the model's name (fitted here), or the CalibrationResult the station saved (shown as
    it is: refitted with other options, its numbers were not the profile's)."""
    uv, w = np.asarray(uv, float), np.asarray(w, float)
    best = chosen or "auto"
    out = []
    for label, name in (("common", "common"), ("paper", "paper"), ("chosen", best)):
        if not isinstance(name, str):
            out.append((label, name))
            continue
        try:
            r = fit(uv, w, name, scale_um_per_px=scale, systematic_error_um=budget, working_distance_um=wd,
                    radial=name in ("physical", "auto") and len(uv) >= 20, image_size=tuple(image_size))
        except (CalibrationError, ValueError) as exc:
            r = str(exc)
        out.append((label, r))
    return out


class ModelComparison(QtWidgets.QWidget):
    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        lay = QtWidgets.QGridLayout(self)
        self.maps = [ErrorMap(t) for t in ("common", "paper", "chosen")]
        self.texts = [QtWidgets.QLabel("") for _ in self.maps]
        for k, (m, t) in enumerate(zip(self.maps, self.texts)):
            t.setWordWrap(True)
            t.setTextFormat(QtCore.Qt.TextFormat.RichText)
            t.setAlignment(QtCore.Qt.AlignmentFlag.AlignTop)
            lay.addWidget(m, 0, k)
            lay.addWidget(t, 1, k)
        self.status = QtWidgets.QLabel("")
        self.status.setWordWrap(True)
        lay.addWidget(self.status, 2, 0, 1, 3)
        self.results: list = []

    def show_fits(self, fits, point, image_size) -> None:
        self.results = fits
        ok = [r for _, r in fits if not isinstance(r, str)]
        errs = [-r.residuals for r in ok]          # the error each model makes: predicted minus true
        scale = auto_scale(errs, float(image_size[0]))
        vmax = max((float(np.hypot(*e.T).max()) for e in errs if len(e)), default=1.0)
        for m, t, (label, r) in zip(self.maps, self.texts, fits):
            if isinstance(r, str):
                m.setTitle(f"{TITLES.get(label, label)}: not fitted")
                t.setText(f"Cannot be fitted to these pairs: {r}")
                m.set_errors(np.zeros((0, 2)), np.zeros((0, 2)), scale)
                continue
            title = TITLES.get(label, f"Chosen: {r.model}")
            m.setTitle(title)
            uv = np.asarray(r.residuals, float)
            m.set_errors(self._uv + point, -uv, scale, vmax)
            loo = "—" if r.loo_rms_um is None else f"{r.loo_rms_um:.2f} µm"
            lines = [f"<b>{r.model}</b>, {r.map.model.n_params} parameters, {r.n_points} pairs",
                     f"residual RMS {r.residual_rms_um:.2f} µm, max {r.residual_max_um:.2f} µm",
                     f"held out (leave one out) RMS {loo}"]
            a = r.params.get("alpha_deg")
            if a is not None:
                lines.append(f"alpha {a:.4f}°")
            if r.selection:
                lines.append(f"why: {r.selection.get('reason', '')}")
            lines += [f"<i>{w}</i>" for w in r.warnings[:2]]
            t.setText("<br>".join(lines))
        self.status.setText(f"Arrows: the error each model leaves at each pair, 1 µm = {scale:.1f} px, "
                            "the same scale in all three. The held-out RMS is the fair figure: it is the error "
                            "on a chip the fit did not see.")

    def set_pairs(self, uv) -> None:
        self._uv = np.asarray(uv, float)


def compare_session(session, parent: QtWidgets.QWidget) -> "ModelComparisonDialog":
    """Open the comparison over the pairs the session's calibration was solved on: its profile's
    own fit beside the other two models on the same pairs. The chips of the verification that
    came after the solve are left out (they are its independent check)."""
    st = session.station
    final = session.solution.final if session.solution else None
    n = len(final.residuals) if final is not None else len(session.flow.uv)
    dlg = ModelComparisonDialog(parent)
    dlg.compare(session.flow.uv[:n], session.flow.w[:n], st.recipe.nominal_scale_um_per_px, session.budget_um,
                st.ctx.point, st.camera.sensor_size, st.working_distance_um, chosen=final)
    dlg.open()
    return dlg


class ModelComparisonDialog(QtWidgets.QDialog):
    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.setWindowTitle("Model comparison")
        self.resize(1200, 560)
        lay = QtWidgets.QVBoxLayout(self)
        self.view = ModelComparison()
        lay.addWidget(self.view)
        self.job: Job | None = None

    def compare(self, uv, w, scale, budget, point, image_size, wd=None, chosen=None) -> None:
        uv, w = np.array(uv, float), np.array(w, float)
        self.view.set_pairs(uv)
        self.view.status.setText(f"Fitting three models to {len(uv)} pairs…")
        self.job = Job("Model comparison", lambda progress, cancel: fit_models(uv, w, scale, budget, image_size,
                                                                                wd, chosen), self)
        self.job.finished.connect(lambda fits: self.view.show_fits(fits, np.asarray(point, float), image_size))
        self.job.failed.connect(self.view.status.setText)
        self.job.start()

    @property
    def busy(self) -> bool:
        return self.job is not None and self.job.running
