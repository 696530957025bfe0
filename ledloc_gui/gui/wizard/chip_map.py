"""The image the chips were chosen from, with the chips numbered in the order they are
visited: waiting (white), being centred (red), done (green)."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6 import QtWidgets

WAITING, CURRENT, DONE = "#ffffff", "#ff1744", "#00e676"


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
        self._labels: list[pg.TextItem] = []
        self.plan = np.zeros((0, 2))
        self.visited = -1
        self.current = -1

    def set_plan(self, image: np.ndarray | None, plan_px: np.ndarray) -> None:
        if image is not None:
            levels = (0, 65535) if image.dtype == np.uint16 else (0, 255)
            self.image.setImage(image, levels=levels, autoLevels=False)
            self.view.autoRange(padding=0.0)
        for t in self._labels:
            self.view.removeItem(t)
        self.plan = np.asarray(plan_px, float).reshape(-1, 2)
        self._labels = []
        for k, (x, y) in enumerate(self.plan):
            t = pg.TextItem(str(k + 1), color="#ffd54f", anchor=(0, 1))
            t.setPos(float(x) + 10, float(y) - 10)
            self.view.addItem(t)
            self._labels.append(t)
        self.visited, self.current = -1, -1
        self._paint()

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
        pens = [pg.mkPen(c, width=2) for c in self.states()]
        self.dots.setData(pos=self.plan, pen=pens, brush=None)
