"""Keyboard jogging: a held arrow key jogs, its release stops the table at once.

Arrow keys jog continuously while held (auto-repeat is ignored, so holding a key sends
one jog, not a stream); Shift+arrow makes one step of the panel's step size. Keys are
left alone while a field that uses arrows (text, numbers, lists, tables) has the focus.
A held jog ends on the key's release wherever the focus went meanwhile, when another
arrow takes over, and when the window loses the keyboard (a dialog, another program):
a release the window never sees must not leave the table running.
"""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

Key = QtCore.Qt.Key
DIRS = {Key.Key_Left: (-1, 0), Key.Key_Right: (1, 0), Key.Key_Up: (0, -1), Key.Key_Down: (0, 1)}
TYPING = (QtWidgets.QLineEdit, QtWidgets.QAbstractSpinBox, QtWidgets.QPlainTextEdit, QtWidgets.QTextEdit,
          QtWidgets.QComboBox, QtWidgets.QAbstractItemView, QtWidgets.QAbstractSlider)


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

    def _end_held(self) -> None:
        self.held = None
        self.panel.adapter.controller.jog_cancel()

    def eventFilter(self, obj, event) -> bool:
        et = event.type()
        # the keyboard went elsewhere: the window's, or the whole program's
        lost = ((et == QtCore.QEvent.Type.WindowDeactivate and obj is self.window)
                or et == QtCore.QEvent.Type.ApplicationDeactivate)
        if self.held is not None and lost:
            self._end_held()
            return False
        if et not in (QtCore.QEvent.Type.KeyPress, QtCore.QEvent.Type.KeyRelease):
            return False
        key = event.key()
        if key not in DIRS or self.panel is None:
            return False
        if et == QtCore.QEvent.Type.KeyRelease and key == self.held and not event.isAutoRepeat():
            self._end_held()                  # wherever the focus is now
            return True
        if not self._ours():
            return False
        if event.isAutoRepeat():
            return True
        dx, dy = DIRS[key]
        if et == QtCore.QEvent.Type.KeyPress:
            if self.held is not None:         # another arrow takes over: the first jog ends first
                self._end_held()
            if event.modifiers() & QtCore.Qt.KeyboardModifier.ShiftModifier:
                self.panel.jog_step(dx, dy)
            elif self.panel.jog_continuous(dx, dy):
                self.held = key
        return True
