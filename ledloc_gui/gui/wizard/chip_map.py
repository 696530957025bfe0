"""The image the chips were chosen from, with the chips numbered in the order they are
visited: waiting (white), being centred (red), done (green). The image is shown at half
size (the chips' positions stay in full-resolution pixels) and the numbers are one item,
so a new plan costs the GUI thread little while the table works."""

from __future__ import annotations

import cv2
import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

from ..overlay import ChipLabels

WAITING, CURRENT, DONE = "#ffffff", "#ff1744", "#00e676"
PENS = {c: pg.mkPen(c, width=2) for c in (WAITING, CURRENT, DONE)}


class ChipMap(pg.GraphicsLayoutWidget):
    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.setBackground("#1e1e1e")
        self.setMinimumHeight(260)
        self.view = self.addViewBox(lockAspect=True, invertY=True, enableMenu=False)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.view.addItem(self.image)
        self.dots = pg.ScatterPlotItem(size=16, pen=pg.mkPen(width=2), brush=None, symbol="s")
        self.view.addItem(self.dots)
        self.labels = ChipLabels()
        self.view.addItem(self.labels)
        self.plan = np.zeros((0, 2))
        self.visited = -1
        self.current = -1
        self._shape: tuple[int, int] | None = None

    def set_plan(self, image: np.ndarray | None, plan_px: np.ndarray) -> None:
        if image is not None:
            h, w = image.shape[:2]
            small = cv2.resize(image, ((w + 1) // 2, (h + 1) // 2), interpolation=cv2.INTER_AREA)
            levels = (0, 65535) if small.dtype == np.uint16 else (0, 255)
            self.image.setImage(small, levels=levels, autoLevels=False)
            self.image.setRect(QtCore.QRectF(-0.5, -0.5, w, h))     # full-resolution pixel coordinates
            if self._shape != (h, w):
                self._shape = (h, w)
                self.view.autoRange(padding=0.0)
        self.plan = np.asarray(plan_px, float).reshape(-1, 2)
        self.labels.set_labels(self.plan + np.array([6.0, -6.0]), [str(k + 1) for k in range(len(self.plan))])
        self.visited, self.current = -1, -1
        self._paint()

    def follow(self, p) -> None:
        """Follow a job's progress: the chips it plans, the one it is centring."""
        d = p.data or {}
        if "plan_px" in d:
            self.set_plan(d.get("image"), d["plan_px"])
        elif "visit" in d:
            self.visit(d["visit"])

    def visit(self, k: int) -> None:
        """Chip k is being centred: the ones before it are done."""
        self.current, self.visited = k, k - 1
        self._paint()

    def finish(self) -> None:
        self.current, self.visited = -1, len(self.plan) - 1
        self._paint()

    def states(self) -> list[str]:
        return [DONE if k <= self.visited else CURRENT if k == self.current else WAITING
                for k in range(len(self.plan))]

    def _paint(self) -> None:
        self.dots.setData(pos=self.plan, pen=[PENS[c] for c in self.states()], brush=None)
