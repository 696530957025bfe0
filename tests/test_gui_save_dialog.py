"""Save dialogs add the file's suffix themselves, so that their question before replacing a
file sees the name that will be written."""

from PySide6 import QtCore, QtWidgets
from PySide6.QtTest import QTest

from ledloc_gui.gui.dialog_parts import save_file_name


def _type_name_then(name, answer_replace, asked):
    """Type a file name into the save dialog open now and press Enter; answer a question to
    replace a file (and note it); then close the dialog if it is still open."""
    def visible(kind):
        return [w for w in QtWidgets.QApplication.topLevelWidgets() if isinstance(w, kind) and w.isVisible()]

    def answer():
        for box in visible(QtWidgets.QMessageBox):
            asked.append(box.text())
            box.done(QtWidgets.QMessageBox.StandardButton.Yes if answer_replace else QtWidgets.QMessageBox.StandardButton.No)
        for dlg in visible(QtWidgets.QFileDialog):
            dlg.reject()

    def drive():
        (dlg,) = visible(QtWidgets.QFileDialog)
        edit = dlg.findChild(QtWidgets.QLineEdit, "fileNameEdit")
        edit.setText(name)
        QtCore.QTimer.singleShot(300, answer)
        QTest.keyClick(edit, QtCore.Qt.Key.Key_Return)

    QtCore.QTimer.singleShot(200, drive)


def test_a_name_typed_without_its_suffix_is_asked_about_before_an_earlier_file_is_replaced(qtbot, tmp_path):
    earlier = tmp_path / "chips.csv"
    earlier.write_text("yesterday's export\n")
    asked: list[str] = []
    _type_name_then("chips", False, asked)
    got = save_file_name(None, "Export chips", str(tmp_path / "chips.csv"), "CSV files (*.csv)", "csv")
    assert asked and "chips.csv already exists" in asked[0]
    assert got == "" and earlier.read_text() == "yesterday's export\n"


def test_a_new_name_gets_the_suffix(qtbot, tmp_path):
    asked: list[str] = []
    _type_name_then("wafer17", False, asked)
    got = save_file_name(None, "Export recipe", str(tmp_path / "x.json"), "Recipes (*.json)", "json")
    assert not asked and got == str(tmp_path / "wafer17.json")
