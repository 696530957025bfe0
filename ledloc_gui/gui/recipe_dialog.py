"""A new chip type, or a change to one: the sizes and settings a recipe needs, checked before
anything is saved."""

from __future__ import annotations

import re
from dataclasses import replace

from PySide6 import QtCore, QtGui, QtWidgets

from ..core.recipes import RANGES, Recipe
from .dialog_parts import problem_and_buttons


_AMBIGUOUS = re.compile(r"\d{1,3},\d{3}")       # 1,500: 1.5 with a decimal comma, 1500 with a group comma


class DecimalSpin(QtWidgets.QDoubleSpinBox):
    """A number box that reads a decimal comma as the decimal point: "760,5" is 760.5 (Qt takes
    the comma for a thousands separator, and 760,5 became 7605), in whatever locale. A comma
    that could be either ("1,500") is not taken, nor two marks ("1,234.5")."""

    def __init__(self):
        super().__init__()
        c = QtCore.QLocale.c()
        c.setNumberOptions(QtCore.QLocale.NumberOption.OmitGroupSeparator
                           | QtCore.QLocale.NumberOption.RejectGroupSeparator)
        self.setLocale(c)

    def _number(self, text: str) -> str:
        if self.suffix() and text.endswith(self.suffix()):
            text = text[:-len(self.suffix())]
        return text.strip()

    def ambiguous(self) -> bool:
        """The text typed has a comma that may be a decimal or a thousands mark."""
        return bool(_AMBIGUOUS.fullmatch(self._number(self.lineEdit().text())))

    def validate(self, text: str, pos: int):
        body = self._number(text)
        if "," in body and ("." in body or body.count(",") > 1):
            return QtGui.QValidator.State.Invalid, text, pos
        if _AMBIGUOUS.fullmatch(body):        # typing may go on; OK refuses it as it stands
            return QtGui.QValidator.State.Intermediate, text, pos
        state, _, _ = super().validate(text.replace(",", "."), pos)
        return state, text, pos

    def valueFromText(self, text: str) -> float:
        return super().valueFromText(text.replace(",", "."))


def _spin(value: float, suffix: str, field: str, decimals: int = 3) -> DecimalSpin:
    s = DecimalSpin()
    # impossible values are allowed here and explained on OK; the top is the recipe's own
    s.setRange(0.0, float(RANGES[field][1]))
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
        # by case too: on Windows and macOS, ABC.json is abc.json
        self.taken = {t.casefold() for t in taken} - ({base.name.casefold()} if edit else set())
        self.recipe: Recipe | None = None
        form = QtWidgets.QFormLayout(self)
        self.name = QtWidgets.QLineEdit(base.name if edit else "")
        self.name.setReadOnly(edit)     # profiles and settings know the recipe by its name
        self.name.setPlaceholderText("e.g. 30mil-blue")
        self.base, self.edit = base, edit
        self.chip_w = _spin(base.chip_width_um, " µm", "chip_width_um")
        self.chip_h = _spin(base.chip_height_um, " µm", "chip_height_um")
        self.pitch_x = _spin(base.pitch_x_um, " µm", "pitch_x_um")
        self.pitch_y = _spin(base.pitch_y_um, " µm", "pitch_y_um")
        self.scale = _spin(base.nominal_scale_um_per_px, " µm/px", "nominal_scale_um_per_px", 5)
        self.accuracy = _spin(base.table_accuracy_um, " µm", "table_accuracy_um")
        self.tolerance = _spin(base.positioning_tolerance_um, " µm", "positioning_tolerance_um")
        self.tolerance.setToolTip("Fine positioning ends when the chip is this close to the localization point. "
                                  "Below the table's repeatability, chips run out of corrections.")
        self.exposure = _spin(base.exposure_ms or 0.0, " ms", "exposure_ms")
        self.exposure.setSpecialValueText("camera's own")
        self.gain = _spin(base.gain or 0.0, " ×", "gain")
        self.gain.setSpecialValueText("camera's own")
        self.fields = (("Name", self.name), ("Chip width", self.chip_w), ("Chip height", self.chip_h),
                       ("Pitch X (chip to chip)", self.pitch_x), ("Pitch Y", self.pitch_y),
                       ("Lens scale (nominal)", self.scale), ("Table accuracy (data sheet)", self.accuracy),
                       ("Positioning tolerance", self.tolerance),
                       ("Exposure", self.exposure), ("Gain", self.gain))
        for label, w in self.fields:
            form.addRow(label, w)
        # what each box showed at the start: a box left alone keeps the recipe's own figure (the
        # box shows it rounded to its decimals)
        self._shown = {w: w.value() for _, w in self.fields if isinstance(w, QtWidgets.QDoubleSpinBox)}
        self.problem = problem_and_buttons(self, form)

    def accept(self) -> None:
        for label, w in self.fields:
            # a half-typed number ("-", "-5" where no minus is allowed) leaves the box holding its
            # old value: saving that would silently replace what was typed
            if isinstance(w, DecimalSpin) and w.ambiguous():
                self._tell(f"{label}: {w.cleanText()!r} could be {w.cleanText().replace(',', '.')} or "
                           f"{w.cleanText().replace(',', '')}; type it with a decimal point. Nothing was saved.")
                w.setFocus()
                return
            if isinstance(w, QtWidgets.QDoubleSpinBox) and not w.hasAcceptableInput():
                self._tell(f"{label}: {w.cleanText()!r} is not a number this field takes; type one from "
                           f"{w.minimum():g} to {w.maximum():g}{w.suffix()}. Nothing was saved.")
                w.setFocus()
                return
        name = self.name.text().strip()
        if name.casefold() in self.taken:
            self._tell(f"A recipe named {name!r} exists already: choose another name.")
            return
        b = self.base

        def value(box, own):
            return own if box.value() == self._shown[box] and own is not None else box.value()

        try:
            fields = dict(chip_width_um=value(self.chip_w, b.chip_width_um),
                          chip_height_um=value(self.chip_h, b.chip_height_um),
                          pitch_x_um=value(self.pitch_x, b.pitch_x_um), pitch_y_um=value(self.pitch_y, b.pitch_y_um),
                          nominal_scale_um_per_px=value(self.scale, b.nominal_scale_um_per_px),
                          table_accuracy_um=value(self.accuracy, b.table_accuracy_um),
                          positioning_tolerance_um=value(self.tolerance, b.positioning_tolerance_um),
                          exposure_ms=value(self.exposure, b.exposure_ms) or None, gain=value(self.gain, b.gain) or None)
            # an edit keeps what the dialog does not show (the budget the station measured); a new
            # chip type starts without one
            self.recipe = replace(b, name=name, **fields) if self.edit else \
                Recipe(name, **{**fields, "systematic_error_um": None})
        except ValueError as exc:
            self._tell(f"This recipe cannot be used: {exc}. Nothing was saved.")
            return
        super().accept()

    def _tell(self, text: str) -> None:
        self.problem.setText(text)
        self.adjustSize()           # the dialog grows to show the whole message
