"""Window sizes that fit the screen they open on."""

from __future__ import annotations

from PySide6 import QtGui


def fit_to_screen(w: int, h: int) -> tuple[int, int]:
    """w x h, or the primary screen's free room where that is less (a laptop's 1280 x 720
    leaves about 680 px in height). The offscreen platform's screen is no real one."""
    screen = QtGui.QGuiApplication.primaryScreen()
    if screen is not None and QtGui.QGuiApplication.platformName() != "offscreen":
        room = screen.availableGeometry()
        w, h = min(w, room.width()), min(h, room.height())
    return w, h
