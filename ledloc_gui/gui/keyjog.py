"""Keyboard jogging: a held arrow key jogs, its release stops the table at once.

Arrow keys jog continuously while held (auto-repeat is ignored, so holding a key sends
one jog, not a stream); Shift+arrow makes one step of the panel's step size. Keys are
left alone while a text or number field has the focus.
"""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

Key = QtCore.Qt.Key
DIRS = {Key.Key_Left: (-1, 0), Key.Key_Right: (1, 0), Key.Key_Up: (0, -1), Key.Key_Down: (0, 1)}
TYPING = (QtWidgets.QLineEdit, QtWidgets.QAbstractSpinBox, QtWidgets.QPlainTextEdit, QtWidgets.QTextEdit,
          QtWidgets.QComboBox)


class KeyJogFilter(QtCore.QObject):
    def __init__(self, panel, window: QtWidgets.QWidget):
        super().__init__(window)
        self.panel = panel
        self.window = window
        self.held: int | None = None

    def _ours(self) -> bool:
        if QtWidgets.QApplication.activeWindow() is not self.window:
            return False
        return not isinstance(QtWidgets.QApplication.focusWidget(), TYPING)

    def eventFilter(self, obj, event) -> bool:
        et = event.type()
        if et not in (QtCore.QEvent.Type.KeyPress, QtCore.QEvent.Type.KeyRelease):
            return False
        key = event.key()
        if key not in DIRS or self.panel is None or not self._ours():
            return False
        if event.isAutoRepeat():
            return True
        dx, dy = DIRS[key]
        if et == QtCore.QEvent.Type.KeyPress:
            if event.modifiers() & QtCore.Qt.KeyboardModifier.ShiftModifier:
                self.panel.jog_step(dx, dy)
            else:
                self.held = key
                self.panel.jog_continuous(dx, dy)
        elif key == self.held:
            self.held = None
            self.panel.adapter.controller.jog_cancel()
        return True
