"""The live camera view: a pyqtgraph image with the localization-point crosshair and a scale bar."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets


class LiveView(pg.GraphicsLayoutWidget):
    """Shows frames row-major with fixed levels; zoom and pan with the mouse.

    chipClicked(x, y, double) reports a left click in image pixel coordinates."""

    chipClicked = QtCore.Signal(float, float, bool)

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.scene().sigMouseClicked.connect(self._clicked)
        self.setBackground("#1e1e1e")
        self.view = self.addViewBox(lockAspect=True, invertY=True, enableMenu=False)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.view.addItem(self.image)
        pen = pg.mkPen("#00e5ff", width=1)
        self._hline = pg.InfiniteLine(angle=0, pen=pen, movable=False)
        self._vline = pg.InfiniteLine(angle=90, pen=pen, movable=False)
        self.view.addItem(self._hline)
        self.view.addItem(self._vline)
        self._scale_bar = QtWidgets.QGraphicsRectItem()
        self._scale_bar.setBrush(QtGui.QBrush(QtGui.QColor("#ffd54f")))
        self._scale_bar.setPen(QtGui.QPen(QtCore.Qt.PenStyle.NoPen))
        self.view.addItem(self._scale_bar)
        # on a dark plate: the bar lies over chips, which are as bright as its colour
        self._scale_text = pg.TextItem(color="#ffd54f", anchor=(0, 1), fill=pg.mkBrush(0, 0, 0, 170))
        self.view.addItem(self._scale_text)
        self._shape: tuple[int, ...] | None = None
        self._levels = (0, 255)
        self.um_per_px: float | None = None

    def _clicked(self, ev) -> None:
        if ev.button() != QtCore.Qt.MouseButton.LeftButton:
            return
        p = self.view.mapSceneToView(ev.scenePos())
        self.chipClicked.emit(float(p.x()), float(p.y()), bool(ev.double()))

    def set_localization_point(self, x: float, y: float) -> None:
        self._vline.setPos(x)
        self._hline.setPos(y)

    def set_scale(self, um_per_px: float | None) -> None:
        self.um_per_px = um_per_px
        self._layout_scale_bar()

    def _layout_scale_bar(self) -> None:
        if not self._shape or not self.um_per_px:
            self._scale_bar.setVisible(False)
            self._scale_text.setVisible(False)
            return
        h, w = self._shape[:2]
        # a round length near a fifth of the width
        target = w * self.um_per_px / 5
        length_um = 10 ** np.floor(np.log10(target))
        for m in (5, 2, 1):
            if m * length_um <= target:
                length_um *= m
                break
        px = length_um / self.um_per_px
        x0, y0 = 0.04 * w, 0.95 * h
        self._scale_bar.setRect(x0, y0, px, max(3.0, h * 0.006))
        self._scale_text.setText(f"{length_um:g} µm" if length_um < 1000 else f"{length_um / 1000:g} mm")
        self._scale_text.setPos(x0, y0 - 2)
        self._scale_bar.setVisible(True)
        self._scale_text.setVisible(True)

    def show_frame(self, image: np.ndarray) -> None:
        if image.dtype == np.uint16:
            levels = (0, 65535)
        else:
            levels = (0, 255)
        first = self._shape != image.shape
        self.image.setImage(image, levels=levels, autoLevels=False)
        if first:
            self._shape = image.shape
            # pixel i covers i − ½ … i + ½, as the detector counts (the centre of the top-left
            # pixel is 0, 0): placed at 0 … W the image sat half a pixel off its outlines
            h, w = image.shape[:2]
            self.image.setRect(QtCore.QRectF(-0.5, -0.5, w, h))
            self._layout_scale_bar()
            self.fit_image()

    def image_rect(self) -> QtCore.QRectF | None:
        """The frame's extent in view coordinates (None before the first frame)."""
        if not self._shape:
            return None
        h, w = self._shape[:2]
        return QtCore.QRectF(-0.5, -0.5, w, h)

    def fit_image(self) -> None:
        """The whole frame in view, and no more (the overlay's labels and a scale bar left
        from another frame size reach beyond it)."""
        r = self.image_rect()
        if r is not None:
            self.view.setRange(rect=r, padding=0.0)
