"""The chip overlay on the live view: outlines, centres and ids of every chip, the selected
chip highlighted with its numbers. A handful of items for any number of chips: outlines are
connected-pairs curves (one per kind), ids are painted by one item."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from ..core.detection import PARTIAL, TOUCHING, DetectionResult, flag_names

COLOURS = {"ok": "#00e676", "partial": "#9e9e9e", "flagged": "#ff9100", "selected": "#ff1744"}


def outline_segments(res: DetectionResult, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x, y for connect='pairs': the four sides of each selected chip (8 points a chip)."""
    if not len(sel):
        return np.zeros(0), np.zeros(0)
    th = np.deg2rad(res.angle_deg[sel])
    c, s = np.cos(th), np.sin(th)
    hw, hh = res.width[sel] / 2, res.height[sel] / 2
    cx, cy = res.x[sel], res.y[sel]
    corners = []
    for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
        corners.append(np.stack([cx + sx * hw * c - sy * hh * s, cy + sx * hw * s + sy * hh * c], 1))
    q = np.stack(corners, 1)                         # (n, 4, 2)
    seg = np.stack([q, np.roll(q, -1, axis=1)], 2)   # (n, 4, 2 ends, 2)
    pts = seg.reshape(-1, 2)
    return pts[:, 0], pts[:, 1]


def reading_order(res: DetectionResult) -> np.ndarray:
    """Chip ids in reading order (rows top to bottom, left to right), stable while the table
    is still (where the table's position is known, a ChipRegister keeps them through moves).
    A new row starts where the centres jump down by more than half a chip."""
    n = len(res)
    if not n:
        return np.zeros(0, int)
    h = float(np.nanmedian(res.height)) if np.isfinite(res.height).any() else 50.0
    by_y = np.argsort(res.y, kind="stable")
    rows = np.empty(n, int)
    rows[by_y] = np.concatenate([[0], np.cumsum(np.diff(res.y[by_y]) > 0.5 * h)])
    return np.lexsort((res.x, rows))


class ChipLabels(QtWidgets.QGraphicsObject):
    """All chip ids in one item, drawn at a fixed screen size whatever the zoom.

    The texts are recorded once into a QPicture per set of labels and view transform and
    replayed on every paint: the camera repaints the view 30 times a second while the ids
    change only with a new detection, and replaying is C++ work with no Python loop."""

    def __init__(self):
        super().__init__()
        self._pts = np.zeros((0, 2))
        self._text: list[str] = []
        self._rect = QtCore.QRectF()
        self.font = QtGui.QFont()
        self.font.setPointSize(8)
        self._picture: QtGui.QPicture | None = None
        self._key: tuple | None = None
        self.bounds: tuple[float, float, float, float] | None = None   # (x0, y0, x1, y1) of the image
        self.recorded = 0                 # how many times the labels were laid out, and painted
        self.painted = 0

    def set_labels(self, pts: np.ndarray, texts: list[str]) -> None:
        self.prepareGeometryChange()
        self._pts, self._text = np.asarray(pts, float).reshape(-1, 2), texts
        self._key = None
        if len(pts):
            lo, hi = self._pts.min(0), self._pts.max(0)
            self._rect = QtCore.QRectF(lo[0] - 50, lo[1] - 50, hi[0] - lo[0] + 100, hi[1] - lo[1] + 100)
        else:
            self._rect = QtCore.QRectF()
        self.update()

    def boundingRect(self) -> QtCore.QRectF:
        return self._rect

    def _record(self, tr: QtGui.QTransform) -> QtGui.QPicture:
        pic = QtGui.QPicture()
        q = QtGui.QPainter(pic)
        q.setFont(self.font)
        m = np.array([[tr.m11(), tr.m12()], [tr.m21(), tr.m22()]])
        xy = self._pts @ m + np.array([tr.dx() + 4, tr.dy() - 4])
        shown = [(QtCore.QPointF(x, y), t) for (x, y), t, s in zip(xy.tolist(), self._text, self.inside().tolist()) if s]
        # a dark shadow first: white ids alone vanish on bright (saturated) chips
        for colour, d in (("#000000", 1.0), ("#ffffff", 0.0)):
            q.setPen(QtGui.QColor(colour))
            for p, t in shown:
                q.drawText(p + QtCore.QPointF(d, d), t)
        q.end()
        self.recorded += 1
        return pic

    def inside(self) -> np.ndarray:
        """Which labels are drawn: those of chips whose centre, as shifted, is in the image (the
        ids of chips that moved out of it are left out)."""
        if self.bounds is None:
            return np.ones(len(self._pts), bool)
        x0, y0, x1, y1 = self.bounds
        p = self._pts + np.array([self.pos().x(), self.pos().y()])
        return (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)

    def paint(self, p: QtGui.QPainter, *args) -> None:
        if not self._text:
            return
        self.painted += 1
        tr = p.transform()
        key = (tr.m11(), tr.m12(), tr.m21(), tr.m22(), tr.dx(), tr.dy())
        if key != self._key or self._picture is None:
            self._picture, self._key = self._record(tr), key
        p.resetTransform()
        p.drawPicture(0, 0, self._picture)


class ChipOverlay:
    def __init__(self, view: pg.ViewBox):
        self.view = view
        self.curves = {k: pg.PlotCurveItem(pen=pg.mkPen(COLOURS[k], width=1.5 if k != "selected" else 2.5),
                                           connect="pairs") for k in ("ok", "partial", "flagged", "selected")}
        self.centres = pg.ScatterPlotItem(size=5, pen=None, brush=pg.mkBrush(COLOURS["ok"]), symbol="+")
        self.labels = ChipLabels()
        self.info = pg.TextItem(color="#ffffff", fill=pg.mkBrush(0, 0, 0, 170), anchor=(0, 0))
        # the chips are drawn inside the image only: shifted with a moving table, those that
        # left the view would otherwise hang in the dark around it
        self.clip = QtWidgets.QGraphicsRectItem()
        self.clip.setPen(QtGui.QPen(QtCore.Qt.PenStyle.NoPen))
        self.clip.setZValue(10)
        view.addItem(self.clip)
        for it in (*self.curves.values(), self.centres):
            it.setParentItem(self.clip)
        for it in (self.labels, self.info):      # an id may run past the image's edge
            view.addItem(it)
            it.setZValue(10)
        self.result: DetectionResult | None = None
        self.ids = np.zeros(0, int)          # ids[k] = chip id of detection k
        self.stable_ids = False              # the ids stay with their chips as the table moves
        self.table_um: np.ndarray | None = None   # (n, 2) where the table centres each chip, if known
        self.selected: int | None = None     # index into the current result
        self.selected_id: int | None = None  # the id selected, kept while its chip is out of view
        self.visible = True
        self.nominal = False      # table positions from the nominal scale (no calibration yet)
        # where the result's chips are in the frame shown, relative to where they were measured
        # (the table moved in between): the items are drawn shifted by it, clicks shifted back
        self.offset = np.zeros(2)

    def set_visible(self, on: bool) -> None:
        self.visible = on
        for it in (self.clip, self.labels):
            it.setVisible(on)
        self.info.setVisible(on and self.selected is not None)

    def set_image_size(self, width: int, height: int) -> None:
        """The image's extent in px, outside which no chip is drawn."""
        self.clip.setRect(-0.5, -0.5, width, height)
        self.labels.bounds = (-0.5, -0.5, width - 0.5, height - 0.5)
        self.clip.setFlag(QtWidgets.QGraphicsItem.GraphicsItemFlag.ItemClipsChildrenToShape)

    def set_offset(self, dx: float, dy: float) -> None:
        """Draw the chips shifted by (dx, dy) px: where they are in the frame on screen."""
        if dx == self.offset[0] and dy == self.offset[1]:
            return
        self.offset = np.array([dx, dy], float)
        for it in (*self.curves.values(), self.centres, self.labels):
            it.setPos(dx, dy)
        self._place_info()

    def show(self, res: DetectionResult, carry=(0.0, 0.0), ids: np.ndarray | None = None,
             table_um: np.ndarray | None = None) -> None:
        """A new result; carry (px) takes the previous result's coordinates to this one's (the
        table moved between their frames), so that the selection stays on its chip. ids: each
        chip's id (a ChipRegister's, which stay with the chips as the table moves; default: the
        reading order of this frame). table_um: where the table centres each chip, when known."""
        prev = None
        if self.result is not None and self.selected is not None and self.selected < len(self.result):
            prev = (self.result.x[self.selected] + carry[0], self.result.y[self.selected] + carry[1])
        self.result = res
        self.table_um = None if table_um is None else np.asarray(table_um, float).reshape(-1, 2)
        if ids is None:
            # reading order of the whole chips; those cut by the border (or touching) get no id,
            # as where a ChipRegister names them
            order = reading_order(res)
            whole = ((res.flags & (PARTIAL | TOUCHING)) == 0)[order]
            self.ids = np.zeros(len(res), int)
            self.ids[order[whole]] = np.arange(1, int(whole.sum()) + 1)
            self.stable_ids = False
        else:
            self.ids = np.asarray(ids, int).reshape(-1)
            self.stable_ids = True
        partial = (res.flags & (PARTIAL | TOUCHING)) != 0
        flagged = (res.flags != 0) & ~partial
        ok = res.flags == 0
        for key, m in (("ok", ok), ("partial", partial), ("flagged", flagged)):
            self.curves[key].setData(*outline_segments(res, np.flatnonzero(m)))
        self.centres.setData(res.x[~partial], res.y[~partial])
        self.labels.set_labels(res.centres, [str(i) if i > 0 else "" for i in self.ids])
        # keep the selection on the same chip as the frames go by: by its id where ids are
        # stable (a chip that left the view is selected again when it comes back), else by place
        if self.stable_ids and self.selected_id:
            same = np.flatnonzero(self.ids == self.selected_id)
            self.selected = int(same[0]) if len(same) else None
        else:
            self.selected = None if prev is None else self.nearest(*prev, max_px=0.3 * float(np.nanmedian(res.width)))
            self.selected_id = None if self.selected is None else int(self.ids[self.selected])
        self._show_selection()

    def select_index(self, k: int | None) -> None:
        """Select detection k of the current result (None: nothing)."""
        ok = k is not None and self.result is not None and 0 <= k < len(self.result)
        self.selected = int(k) if ok else None
        self.selected_id = int(self.ids[k]) if ok else None
        self._show_selection()

    def clear(self) -> None:
        """No result (the camera changed: the chips of its last frame are not in the next)."""
        self.result, self.selected, self.selected_id, self.table_um = None, None, None, None
        self.ids, self.stable_ids = np.zeros(0, int), False
        for c in self.curves.values():
            c.setData([], [])
        self.centres.setData([], [])
        self.labels.set_labels(np.zeros((0, 2)), [])
        self.info.setText("")
        self.info.setVisible(False)

    def nearest(self, x: float, y: float, max_px: float | None = None) -> int | None:
        res = self.result
        if res is None or not len(res):
            return None
        d = np.hypot(res.x - x, res.y - y)
        k = int(np.argmin(d))
        lim = max_px if max_px is not None else 0.6 * float(np.nanmax([res.width[k], res.height[k]]))
        return k if d[k] <= lim else None

    def select_at(self, x: float, y: float) -> int | None:
        """Select the chip drawn at (x, y) of the frame on screen."""
        self.select_index(self.nearest(x - self.offset[0], y - self.offset[1]))
        return self.selected

    def selected_chip(self) -> dict | None:
        if self.result is None or self.selected is None:
            return None
        k = self.selected
        r = self.result
        at = None if self.table_um is None or k >= len(self.table_um) else self.table_um[k]
        return {"id": int(self.ids[k]), "x": float(r.x[k]), "y": float(r.y[k]), "angle_deg": float(r.angle_deg[k]),
                "width": float(r.width[k]), "height": float(r.height[k]), "flags": flag_names(int(r.flags[k])),
                "table_um": None if at is None else (float(at[0]), float(at[1]))}

    def _show_selection(self) -> None:
        c = self.selected_chip()
        if c is None:
            self.curves["selected"].setData([], [])
            self.info.setText("")
            self.info.setVisible(False)       # its dark plate would stay as a box at (0, 0)
            return
        self.info.setVisible(self.visible)
        self.curves["selected"].setData(*outline_segments(self.result, np.array([self.selected])))
        flags = ", ".join(c["flags"]) or "no flags"
        if c["table_um"] is None:
            at = ""
        elif self.nominal:     # no calibration: the lens's turn and scale error are in it, tens of µm
            at = f"centred at about X {c['table_um'][0] / 1000:.2f}, Y {c['table_um'][1] / 1000:.2f} mm (nominal scale)\n"
        else:
            at = f"centred at X {c['table_um'][0] / 1000:.3f}, Y {c['table_um'][1] / 1000:.3f} mm\n"
        self.info.setText(f"chip {c['id'] if c['id'] > 0 else '(no id yet)'}\nx {c['x']:.3f} px, y {c['y']:.3f} px\n{at}angle {c['angle_deg']:.3f}°\n"
                          f"{c['width']:.2f} × {c['height']:.2f} px\n{flags}")
        self._place_info()

    def _place_info(self) -> None:
        """The chip box beside its chip, on the side toward the middle of the image: beside a
        chip near the right or bottom edge it would run out of the view."""
        c = self.selected_chip()
        if c is None:
            return
        x0, y0, x1, y1 = self.labels.bounds or (0.0, 0.0, 2 * c["x"], 2 * c["y"])
        left, up = c["x"] > 0.5 * (x0 + x1), c["y"] > 0.5 * (y0 + y1)
        dx, dy = c["width"] / 2 + 6, c["height"] / 2
        self.info.setAnchor((1 if left else 0, 1 if up else 0))
        self.info.setPos(c["x"] + (-dx if left else dx) + self.offset[0], c["y"] + (dy if up else -dy) + self.offset[1])
