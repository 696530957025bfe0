"""The live view's side of the main window: each new frame and detection onto the screen,
the overlay placed on the frame shown (the table may have moved since the one it was
measured on), the chip table in step with it, and what clicks and Enter on a chip do."""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtWidgets

from ..core.detection import PARTIAL, TOUCHING
from ..core.station.chip_ids import ChipRegister
from ..core.station.live import OverlayPlacement
from .keyjog import TYPING
from .overlay import reading_order


DETECTION_OFF = "Chip detection is off: View → Chip overlay (O) turns it on, then a chip can be chosen."


class ChipViewMixin:
    """For MainWindow: needs its grabber, live_detector, live, overlay, station, stage,
    stage_panel, devices, inspection, actions_ and report."""

    @property
    def camera_sees_table(self) -> bool:
        """The frames show the table as it is (not a recorded image, which its moves leave still)."""
        return self.devices.camera.sees_table

    def _pull_frame(self) -> None:
        f = self.grabber.latest()
        if f is not None and f.index != self._last_index and f.offset == (0, 0):
            self._last_index = f.index
            self._shown_at = f.host_time_s
            self.live.show_frame(f.image)
            self.frames_shown += 1
            self._shown_frame = f
        r = self.live_detector.latest() if self.live_detector is not None else None
        if r is not None and r.frame_index != self._last_det and self.overlay.visible:
            self._last_det = r.frame_index
            live = self.station is not None and self.camera_sees_table
            self._placement = OverlayPlacement(self.stage.controller.track.at, self.station.pixel_to_table) \
                if live else None
            carry = self._shift(self._det_at, r.frame_host_time_s)
            self._det_at = r.frame_host_time_s
            table = self._table_positions(r.result, r.frame_host_time_s)
            register = self._chip_register()
            whole = (r.result.flags & (PARTIAL | TOUCHING)) == 0
            ids = None if table is None or register is None else \
                register.ids_for(table, reading_order(r.result), whole)
            self.overlay.show(r.result, carry, ids, table)
            self.detect_label.setText(f"detection {1000 * r.seconds:.1f} ms, {len(r.result)} chips")
            self._tell_detection_warning(r.result.warnings[0] if r.result.warnings else "")
            self._refresh_inspection()
        # the overlay's frame and the one shown may have been taken at different table positions
        self.overlay.set_offset(*self._shift(self._det_at, self._shown_at))

    def _tell_detection_warning(self, warn: str) -> None:
        """What the detector says is wrong (chips of another size than the recipe's: a frame of
        another lens, a recording of other chips): told once in the messages, not every frame,
        and kept on the detection label while it lasts."""
        if warn == self._det_warning:
            return
        self._det_warning = warn
        if warn:
            self.report(f"Live detection: {warn}. Calibration → Recipe takes up the recipe of these chips "
                        "(the calibration wizard's first page edits a recipe's chip size).")
        self.detect_label.setToolTip(warn)
        self.detect_label.setStyleSheet("color: #ef6c00;" if warn else "")

    def _shift(self, t_from, t_to) -> tuple[float, float]:
        """Where the chips of the frame of time t_from lie in the frame of t_to (px; 0 if unknown)."""
        d = None if self._placement is None else self._placement.shift_px(t_from, t_to)
        return (0.0, 0.0) if d is None else (float(d[0]), float(d[1]))

    def _chip_register(self) -> ChipRegister | None:
        """The ids' register of this station: a new wafer or recipe (a new station) starts afresh."""
        st = self.station
        if st is None:
            return None
        if getattr(self, "_register_of", None) is not st:
            self._register_of = st
            self._register = ChipRegister(min(st.recipe.pitch_x_um, st.recipe.pitch_y_um))
        return self._register

    def _table_positions(self, res, t) -> np.ndarray | None:
        """Where the table centres each chip of a result measured at host time t (µm; None when
        the table's position then is unknown or the frames do not show the table)."""
        if self.station is None or not self.camera_sees_table:
            return None
        at = None if self._placement is None else self._placement.table_at(t)
        if at is None and self.stage.last_status is not None:
            at = np.array([self.stage.last_status.x_um, self.stage.last_status.y_um])
        if at is None:
            return None
        return np.asarray(at, float) + self.station.pixel_to_table(res.centres - self.station.ctx.point)

    def overlay_table_position(self):
        """Where the table was (µm) for the frame the overlay was measured on, or None."""
        return None if self._placement is None else self._placement.table_at(self._det_at)

    def _refresh_inspection(self, force: bool = False) -> None:
        """The chip table follows the overlay, at most a few times a second and only when shown."""
        now = QtCore.QDateTime.currentMSecsSinceEpoch()
        if not force and (self.inspection_dock.isHidden() or not self.inspection.isVisible()
                          or now - getattr(self, "_inspected_at", 0) < 400):
            return
        self._inspected_at = now
        res = self.overlay.result
        if res is None:
            return
        self.inspection.show_chips(res, self.overlay.ids, self.overlay.table_um, self.overlay.selected)

    def _chip_chosen_in_table(self, k: int) -> None:
        self.overlay.select_index(k)

    def _overlay_toggled(self, on: bool) -> None:
        self.overlay.set_visible(on)
        if self.live_detector is not None:
            self.live_detector.set_enabled(on)
        if not on:
            # live detection stops with the overlay: its last chips would pass, in the table and
            # its export, for what is in view after the next move (and Enter would centre one)
            self.overlay.clear()
            self._last_det = None
            self.inspection.clear("detection is off (View → Chip overlay turns it on)")
            self.detect_label.setText("detection off")

    def _chip_clicked(self, x: float, y: float, double: bool) -> None:
        if double and not self.overlay_action.isChecked():
            self.report(DETECTION_OFF)
            return
        k = self.overlay.select_at(x, y)
        self.inspection.select_index(k)
        if double and k is not None:
            self.centre_selected()

    def return_pressed(self) -> None:
        """Enter: in a go-to field it means Go, in any other field nothing; elsewhere it centres
        the selected chip."""
        focus = QtWidgets.QApplication.focusWidget()
        panel = self.stage_panel
        if focus is not None and any(focus is f or f.isAncestorOf(focus) for f in (panel.go_x, panel.go_y)):
            for f in (panel.go_x, panel.go_y):
                f.interpretText()         # what was typed, before Enter reached the field
            if panel.go_button.isEnabled():
                panel.go_to()
        elif not isinstance(focus, TYPING) or focus is self.inspection.table:
            self.centre_selected()       # the chip table: its row is the chip selected

    def centre_selected(self) -> None:
        c = self.overlay.selected_chip()
        if c is None:
            self.report(DETECTION_OFF if not self.overlay_action.isChecked()
                        else "Select a chip first (click it in the live view, or its row in Inspection).")
            return
        # from the table position of the frame the chip was measured on, not where it is now
        self.actions_.centre_at(c["x"], c["y"], self.overlay_table_position())
