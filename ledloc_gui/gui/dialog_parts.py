"""Pieces the window's small dialogs share."""

from __future__ import annotations

from PySide6 import QtWidgets


def problem_and_buttons(dialog: QtWidgets.QDialog, form: QtWidgets.QFormLayout,
                        ok_text: str | None = None) -> QtWidgets.QLabel:
    """A red line for why OK was refused, then OK and Cancel, at the foot of the form; the
    dialog's accept() decides (and stays open on a refusal). Returns the red line."""
    problem = QtWidgets.QLabel("")
    problem.setWordWrap(True)
    problem.setStyleSheet("color: #c62828;")
    form.addRow(problem)
    buttons = QtWidgets.QDialogButtonBox(QtWidgets.QDialogButtonBox.StandardButton.Ok
                                         | QtWidgets.QDialogButtonBox.StandardButton.Cancel)
    if ok_text:
        buttons.button(QtWidgets.QDialogButtonBox.StandardButton.Ok).setText(ok_text)
    buttons.accepted.connect(dialog.accept)
    buttons.rejected.connect(dialog.reject)
    form.addRow(buttons)
    return problem


def save_file_name(parent: QtWidgets.QWidget, title: str, start: str, name_filter: str, suffix: str) -> str:
    """A file name to save to, with the suffix added by the dialog itself, so that its question
    before replacing a file sees the name written ("chips" typed is chips.csv, and an earlier
    chips.csv is asked about); "" when cancelled."""
    dlg = QtWidgets.QFileDialog(parent, title, start, name_filter)
    dlg.setAcceptMode(QtWidgets.QFileDialog.AcceptMode.AcceptSave)
    dlg.setDefaultSuffix(suffix)
    if dlg.exec() != QtWidgets.QDialog.DialogCode.Accepted or not dlg.selectedFiles():
        return ""
    return dlg.selectedFiles()[0]
