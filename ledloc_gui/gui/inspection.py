"""The inspection panel: a table of the chips in view, in step with the overlay both ways,
exported to CSV. Table positions are where each chip would be centred (encoder position
plus the calibrated displacement)."""

from __future__ import annotations

import csv
import io
import os

import numpy as np
from PySide6 import QtCore, QtWidgets

from ..core.detection import DetectionResult, flag_names
from ..core.files import write_atomic
from .dialog_parts import save_file_name

# table positions in mm, as the Stage panel and the chip box give them (the CSV keeps µm)
COLUMNS = ("id", "x (px)", "y (px)", "X (mm)", "Y (mm)", "angle (°)", "width (px)", "height (px)", "flags")
# table_scale: what the table positions come from ("calibration", or "nominal" before one: off by
# the lens's turn and scale error, tens of µm at the field's edge)
CSV_COLUMNS = ("id", "x_px", "y_px", "table_x_um", "table_y_um", "angle_deg", "width_px", "height_px", "flags",
               "table_scale")


class ChipTableModel(QtCore.QAbstractTableModel):
    def __init__(self):
        super().__init__()
        self.rows: list[tuple] = []
        self.nominal = False          # table positions from the nominal scale (no calibration yet)

    def set_nominal(self, on: bool) -> None:
        """Table positions from the nominal scale: the headers say so (they are off by the lens's
        turn and scale error, tens of µm at the field's edge)."""
        if on != self.nominal:
            self.nominal = on
            self.headerDataChanged.emit(QtCore.Qt.Orientation.Horizontal, 3, 4)

    def set_rows(self, rows: list[tuple]) -> None:
        self.beginResetModel()
        self.rows = rows
        self.endResetModel()

    def rowCount(self, parent=QtCore.QModelIndex()) -> int:
        return 0 if parent.isValid() else len(self.rows)

    def columnCount(self, parent=QtCore.QModelIndex()) -> int:
        return len(COLUMNS)

    def headerData(self, section, orientation, role=QtCore.Qt.ItemDataRole.DisplayRole):
        if role == QtCore.Qt.ItemDataRole.DisplayRole and orientation == QtCore.Qt.Orientation.Horizontal:
            return COLUMNS[section].replace("(mm)", "(mm, nominal)") if self.nominal else COLUMNS[section]
        return None

    def data(self, index, role=QtCore.Qt.ItemDataRole.DisplayRole):
        if role != QtCore.Qt.ItemDataRole.DisplayRole:
            return None
        v = self.rows[index.row()][index.column()]
        if v is None:                      # a chip not named yet (cut by the border, touching, ...)
            return "—"
        if isinstance(v, float):
            return "—" if not np.isfinite(v) else (f"{v / 1000:.4f}" if index.column() in (3, 4) else f"{v:.3f}")
        return str(v)


class InspectionPanel(QtWidgets.QWidget):
    chipSelected = QtCore.Signal(int)      # detection index chosen in the table
    exported = QtCore.Signal(str)          # what an export wrote, for the messages

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        lay = QtWidgets.QVBoxLayout(self)
        self.model = ChipTableModel()
        self.table = QtWidgets.QTableView()
        self.table.setModel(self.model)
        self.table.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QtWidgets.QAbstractItemView.SelectionMode.SingleSelection)
        self.table.verticalHeader().setVisible(False)
        self.table.selectionModel().currentRowChanged.connect(self._row_changed)
        lay.addWidget(self.table)
        row = QtWidgets.QHBoxLayout()
        self.count_label = QtWidgets.QLabel("no chips")
        self.export_button = QtWidgets.QPushButton("Export CSV…")
        self.export_button.clicked.connect(self._export_dialog)
        row.addWidget(self.count_label)
        row.addStretch(1)
        row.addWidget(self.export_button)
        lay.addLayout(row)
        self._index_of_row: list[int] = []
        self._syncing = False
        self.export_folder = os.path.expanduser("~")    # where the next export is offered

    def show_chips(self, res: DetectionResult, ids: np.ndarray, table_um: np.ndarray | None,
                   selected: int | None) -> None:
        # ids 0 are chips without a name yet (cut by the border, touching ...): listed last, without an id
        order = np.lexsort((ids, ids <= 0)) if len(ids) else np.zeros(0, int)
        rows = []
        for k in order:
            X, Y = (table_um[k] if table_um is not None else (np.nan, np.nan))
            rows.append((int(ids[k]) if ids[k] > 0 else None, float(res.x[k]), float(res.y[k]), float(X), float(Y), float(res.angle_deg[k]),
                         float(res.width[k]), float(res.height[k]), ", ".join(flag_names(int(res.flags[k])))))
        self._index_of_row = [int(k) for k in order]
        self._syncing = True
        try:
            self.model.set_rows(rows)
            # a refresh marks the chip again but leaves the table where the operator scrolled it
            self.select_index(selected, scroll=False)
        finally:
            self._syncing = False
        n_ok = int((res.flags == 0).sum())
        self.count_label.setText(f"{len(rows)} chips in view, {n_ok} without flags")

    def clear(self, why: str = "no chips") -> None:
        self._index_of_row = []
        self.model.set_rows([])
        self.count_label.setText(why)

    def select_index(self, k: int | None, scroll: bool = True) -> None:
        """Mark chip k's row (a chip picked in the view: and bring the row into sight)."""
        if k is None or k not in self._index_of_row:
            self.table.clearSelection()
            return
        r = self._index_of_row.index(k)
        was = self._syncing
        self._syncing = True
        # selectRow makes the row current (the keys go on from it), and the view scrolls to a
        # current row unless told not to
        self.table.setAutoScroll(scroll)
        self.table.selectRow(r)
        self.table.setAutoScroll(True)
        if scroll:
            self.table.scrollTo(self.model.index(r, 0))
        self._syncing = was

    def _row_changed(self, cur, _prev) -> None:
        if not self._syncing and cur.isValid():
            self.chipSelected.emit(self._index_of_row[cur.row()])

    def csv_text(self) -> str:
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for r in self.model.rows:
            # a row without table positions (a recorded image) has no scale to name
            scale = "" if not np.isfinite(r[3]) else "nominal" if self.model.nominal else "calibration"
            w.writerow(["" if r[0] is None else r[0], *(f"{v:.4f}" if np.isfinite(v) else "" for v in r[1:8]), r[8],
                        scale])
        return out.getvalue()

    def export_csv(self, path: str) -> None:
        write_atomic(path, self.csv_text().encode("utf-8"))

    def _export_dialog(self) -> None:
        path = save_file_name(self, "Export chips", os.path.join(self.export_folder, "chips.csv"), "CSV files (*.csv)",
                              "csv")
        if path:
            self.export_to(path)

    def export_to(self, path: str) -> bool:
        """Write the table as CSV (.csv added to a name without it) and say so in the messages;
        a failure is told in words, with the file the operator chose."""
        if not os.path.splitext(path)[1]:
            path += ".csv"
        try:
            self.export_csv(path)
        except OSError as exc:
            QtWidgets.QMessageBox.warning(self, "Export failed",
                                          f"Could not write {path}: {exc.strerror or exc}.")
            return False
        self.export_folder = os.path.dirname(os.path.abspath(path))
        self.exported.emit(f"Exported {len(self.model.rows)} chips to {path}.")
        return True
