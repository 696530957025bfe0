"""A new chip type, or a change to one: the sizes and settings a recipe needs, checked before
anything is saved."""

from __future__ import annotations

from PySide6 import QtWidgets

from ..core.recipes import Recipe
from .dialog_parts import problem_and_buttons


def _spin(value: float, suffix: str, decimals: int = 1, top: float = 50_000.0) -> QtWidgets.QDoubleSpinBox:
    s = QtWidgets.QDoubleSpinBox()
    s.setRange(0.0, top)        # impossible values are allowed here and explained on OK
    s.setDecimals(decimals)
    s.setValue(value)
    s.setSuffix(suffix)
    return s


class RecipeDialog(QtWidgets.QDialog):
    """Fill in a recipe; OK only when it makes sense. `recipe` holds it afterwards."""

    def __init__(self, base: Recipe, taken: list[str], parent: QtWidgets.QWidget | None = None,
                 edit: bool = False):
        """edit: change base itself (its name stays); otherwise a new recipe starting from base."""
        super().__init__(parent)
        self.setWindowTitle(f"Edit recipe {base.name}" if edit else "New recipe")
        self.taken = set(taken) - ({base.name} if edit else set())
        self.recipe: Recipe | None = None
        form = QtWidgets.QFormLayout(self)
        self.name = QtWidgets.QLineEdit(base.name if edit else "")
        self.name.setReadOnly(edit)     # profiles and settings know the recipe by its name
        self.name.setPlaceholderText("e.g. 30mil-blue")
        self.chip_w = _spin(base.chip_width_um, " µm")
        self.chip_h = _spin(base.chip_height_um, " µm")
        self.pitch_x = _spin(base.pitch_x_um, " µm")
        self.pitch_y = _spin(base.pitch_y_um, " µm")
        self.scale = _spin(base.nominal_scale_um_per_px, " µm/px", 4, 1000.0)
        self.accuracy = _spin(base.table_accuracy_um, " µm", 2, 1000.0)
        self.tolerance = _spin(base.positioning_tolerance_um, " µm", 2, 1000.0)
        self.tolerance.setToolTip("Fine positioning ends when the chip is this close to the localization point. "
                                  "Below the table's repeatability, chips run out of corrections.")
        self.exposure = _spin(base.exposure_ms or 0.0, " ms", 2, 1000.0)
        self.exposure.setSpecialValueText("camera's own")
        self.gain = _spin(base.gain or 0.0, " ×", 2, 16.0)
        self.gain.setSpecialValueText("camera's own")
        self.fields = (("Name", self.name), ("Chip width", self.chip_w), ("Chip height", self.chip_h),
                       ("Pitch X (chip to chip)", self.pitch_x), ("Pitch Y", self.pitch_y),
                       ("Lens scale (nominal)", self.scale), ("Table accuracy (data sheet)", self.accuracy),
                       ("Positioning tolerance", self.tolerance),
                       ("Exposure", self.exposure), ("Gain", self.gain))
        for label, w in self.fields:
            form.addRow(label, w)
        self.problem = problem_and_buttons(self, form)

    def accept(self) -> None:
        for label, w in self.fields:
            # a half-typed number ("-", "-5" where no minus is allowed) leaves the box holding its
            # old value: saving that would silently replace what was typed
            if isinstance(w, QtWidgets.QDoubleSpinBox) and not w.hasAcceptableInput():
                self._tell(f"{label}: {w.cleanText()!r} is not a number this field takes; type one from "
                           f"{w.minimum():g} to {w.maximum():g}{w.suffix()}. Nothing was saved.")
                w.setFocus()
                return
        name = self.name.text().strip()
        if name in self.taken:
            self._tell(f"A recipe named {name!r} exists already: choose another name.")
            return
        try:
            self.recipe = Recipe(name, self.chip_w.value(), self.chip_h.value(), self.pitch_x.value(),
                                 self.pitch_y.value(), self.scale.value(),
                                 table_accuracy_um=self.accuracy.value(),
                                 positioning_tolerance_um=self.tolerance.value(),
                                 exposure_ms=self.exposure.value() or None, gain=self.gain.value() or None)
        except ValueError as exc:
            self._tell(f"This recipe cannot be used: {exc}. Nothing was saved.")
            return
        super().accept()

    def _tell(self, text: str) -> None:
        self.problem.setText(text)
        self.adjustSize()           # the dialog grows to show the whole message
