"""Error plots: a quiver of per-chip positioning errors over the field, and a histogram.

All arrows of a plot are one PlotCurveItem drawn with connect="pairs" (shaft and two head
strokes per arrow as separate segments), so hundreds of chips cost one item, not hundreds.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

HEAD_FRACTION = 0.28     # arrow-head stroke length relative to the arrow
HEAD_ANGLE = np.deg2rad(25)
COLOUR_STEPS = 9         # colour levels of the error magnitude


def quiver_segments(pos: np.ndarray, vec: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """x and y arrays for connect='pairs': three segments (shaft, two head strokes) per arrow.

    pos: (N, 2) arrow tails in plot units; vec: (N, 2) errors in µm; scale: plot units per µm."""
    pos = np.asarray(pos, float).reshape(-1, 2)
    tip = pos + np.asarray(vec, float).reshape(-1, 2) * scale
    d = pos - tip
    segs = [pos, tip]
    for sgn in (1, -1):
        c, s = np.cos(sgn * HEAD_ANGLE), np.sin(sgn * HEAD_ANGLE)
        back = np.stack([d[:, 0] * c - d[:, 1] * s, d[:, 0] * s + d[:, 1] * c], 1) * HEAD_FRACTION
        segs += [tip, tip + back]
    # interleave: tail, tip, tip, head1, tip, head2 for every arrow
    pts = np.stack(segs, 1).reshape(-1, 2)
    return pts[:, 0], pts[:, 1]


def auto_scale(vec_sets: list[np.ndarray], field_px: float, n_across: float = 5.0) -> float:
    """Plot units per µm so that the largest arrow spans about one chip spacing."""
    mags = [np.hypot(*np.asarray(v, float).reshape(-1, 2).T) for v in vec_sets if len(v)]
    top = max((float(m.max()) for m in mags if m.size), default=0.0)
    return (field_px / n_across / top) if top > 0 else 1.0


class ErrorMap(pg.PlotWidget):
    """Quiver of errors at chip positions in the image (pixel coordinates, v down)."""

    def __init__(self, title: str = "", parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.setBackground("w")
        self.setTitle(title, color="#212121")
        self.getPlotItem().invertY(True)
        self.setAspectLocked(True)
        self.setLabel("bottom", "u (px)")
        self.setLabel("left", "v (px)")
        self.arrows = pg.PlotCurveItem(pen=pg.mkPen("#1565c0", width=1.5), connect="pairs")
        self.dots = pg.ScatterPlotItem(size=7, pen=None)
        self.addItem(self.arrows)
        self.addItem(self.dots)
        self.cmap = pg.colormap.get("viridis")
        # magnitudes in a few colour steps: every new brush is a symbol the scatter item must
        # draw into its atlas (tens of ms), so a fixed set is drawn once, here, at start-up
        self._brushes = [pg.mkBrush(c) for c in self.cmap.map(np.linspace(0, 1, COLOUR_STEPS), mode="qcolor")]
        self.dots.setData(pos=np.zeros((COLOUR_STEPS, 2)), brush=self._brushes)
        self.dots.setData(pos=np.zeros((0, 2)))
        self.scale = 1.0
        self._field: tuple[float, float] | None = None
        # the aspect is locked: a plot that changes shape would keep its old scale and crop the
        # field, so the whole field is shown again whenever it is resized
        self.getViewBox().sigResized.connect(self._show_field)

    def set_field(self, size: tuple[float, float]) -> None:
        """Show the whole camera field, fixed: the axes then stay as they are from run to run
        (re-laying their ticks is most of a plot's repaint)."""
        if self._field == tuple(size):
            return
        self._field = tuple(size)
        self.getPlotItem().disableAutoRange()
        self._show_field()

    def _show_field(self, *_) -> None:
        if self._field is not None:
            w, h = self._field
            self.setRange(xRange=(0, w), yRange=(0, h), padding=0.05)

    def set_errors(self, pos_px: np.ndarray, err_um: np.ndarray, scale: float, vmax_um: float | None = None) -> None:
        pos_px = np.asarray(pos_px, float).reshape(-1, 2)
        err_um = np.asarray(err_um, float).reshape(-1, 2)
        self.scale = scale
        x, y = quiver_segments(pos_px, err_um, scale)
        self.arrows.setData(x, y)
        mag = np.hypot(err_um[:, 0], err_um[:, 1])
        top = vmax_um if vmax_um else (float(mag.max()) if mag.size else 1.0)
        step = np.rint(np.clip(mag / max(top, 1e-12), 0, 1) * (COLOUR_STEPS - 1)).astype(int)
        self.dots.setData(pos=pos_px, brush=[self._brushes[k] for k in step])


class ErrorHistogram(pg.PlotWidget):
    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.setBackground("w")
        self.setTitle("Error magnitude", color="#212121")
        self.setLabel("bottom", "|error| (µm)")
        self.setLabel("left", "chips")
        # ticks in µm and whole chips: pyqtgraph's own prefix (×0.001) read as 800 µm errors
        for side in ("bottom", "left"):
            self.getAxis(side).enableAutoSIPrefix(False)
        self.addLegend(offset=(-10, 10))
        self._bars: list[pg.BarGraphItem] = []

    def set_runs(self, runs: list[tuple[str, np.ndarray, str]], bins: int = 15) -> None:
        for b in self._bars:
            self.removeItem(b)
        self._bars = []
        mags = [np.hypot(*np.asarray(e, float).reshape(-1, 2).T) for _, e, _ in runs]
        top = max((float(m.max()) for m in mags if m.size), default=1.0)
        edges = np.linspace(0, top * 1.0001, bins + 1)
        w = (edges[1] - edges[0]) / (len(runs) + 0.5)
        most = 1
        for k, ((name, _, colour), m) in enumerate(zip(runs, mags)):
            counts, _ = np.histogram(m, edges)
            most = max(most, int(counts.max(initial=0)))
            bar = pg.BarGraphItem(x=edges[:-1] + w * (k + 0.75), height=counts, width=w, brush=colour, name=name)
            self.addItem(bar)
            self._bars.append(bar)
        step = max(1, int(np.ceil(most / 5)))          # whole chips on the count axis
        self.getAxis("left").setTickSpacing(step, step)


class _FixedLabel(QtWidgets.QLabel):
    """A wrapping label that asks for no height for its width. A scroll area gives a panel whose
    layout has such a height the one it asks for (here the plots' 480 px), not the room in view:
    the maps' axes and their units ended below the fold of the dock."""

    def hasHeightForWidth(self) -> bool:
        return False


class ErrorComparison(QtWidgets.QWidget):
    """Before and after runs side by side with one arrow scale, and their histogram.

    grid: two by two (before, after; histogram, summary) for a page with room in height, such
    as the wizard's; else one row, for the dock under the live view."""

    def __init__(self, parent: QtWidgets.QWidget | None = None, grid: bool = False):
        super().__init__(parent)
        lay = QtWidgets.QGridLayout(self)
        self.before = ErrorMap("Before")
        self.after = ErrorMap("After")
        self.hist = ErrorHistogram()
        self.summary = _FixedLabel("No positioning run yet.")
        self.summary.setWordWrap(True)
        # room for every line from the start: a label that grows re-lays the plots, and
        # re-laying a plot is most of its repaint
        self.summary.setMinimumHeight(7 * self.summary.fontMetrics().lineSpacing())

        self.summary.setAlignment(QtCore.Qt.AlignmentFlag.AlignTop)
        self.same_scale = QtWidgets.QCheckBox("Same arrow scale for both")
        self.same_scale.setChecked(True)
        self.same_scale.setToolTip("Off: each plot scales its own arrows, to show the pattern of small errors")
        self.same_scale.toggled.connect(self._redraw)
        side = QtWidgets.QVBoxLayout()
        side.addWidget(self.summary)
        side.addWidget(self.same_scale)
        side.addStretch(1)
        if grid:
            for k, w in enumerate((self.before, self.after, self.hist)):
                w.setMinimumSize(240, 170)
                lay.addWidget(w, k // 2, k % 2)
            lay.addLayout(side, 1, 1)
            for k in range(2):
                lay.setColumnStretch(k, 1)
                lay.setRowStretch(k, 1)
        else:
            # one row: the dock sits under the live view, wide and low; stacked two by two each
            # plot came out a flat strip there
            for k, w in enumerate((self.before, self.after, self.hist)):
                w.setMinimumSize(160, 120)
                lay.addWidget(w, 0, k)
                lay.setColumnStretch(k, 3)
            lay.addLayout(side, 0, 3)
            lay.setColumnStretch(3, 2)
        self._last: tuple | None = None

    def title_runs(self, latest: str | None = "", previous: str | None = None) -> tuple[str, str]:
        """Title the maps as the window's runs came, the previous one and the latest (each with
        what it was made on), not before and after a calibration; returns the names set_runs
        gives them. latest None: there is no run yet."""
        if latest is None:
            self.before.setTitle("No run yet")
            self.after.setTitle("The run after it comes here")
            return ("", "")
        if previous is None:
            self.before.setTitle("Latest run" + (f" ({latest})" if latest else ""))
            self.after.setTitle("The next run comes here")
            return ("latest", "")
        self.before.setTitle(f"Previous run ({previous})")
        self.after.setTitle(f"Latest run ({latest})")
        return ("previous", "latest")

    def set_field(self, size: tuple[float, float]) -> None:
        """Both maps on the whole camera field (see ErrorMap.set_field)."""
        self.before.set_field(size)
        self.after.set_field(size)

    def _redraw(self) -> None:
        if self._last is not None:
            self.set_runs(*self._last)

    def set_runs(self, pos_before, err_before, pos_after=None, err_after=None, field_px: float = 1280.0,
                 budget_um: float | None = None, field_size: tuple[float, float] | None = None,
                 budget_measured: bool = True, names: tuple[str, str] = ("before", "after")) -> None:
        """budget_measured: False while the budget is the recipe's default, which the summary says.
        names: what the histogram and the summary call the two runs."""
        self._last = (pos_before, err_before, pos_after, err_after, field_px, budget_um, field_size, budget_measured,
                      names)
        if field_size is not None:
            self.set_field(field_size)
        sets = [err_before] + ([err_after] if err_after is not None else [])
        same = self.same_scale.isChecked()
        scale = auto_scale(sets, field_px)
        vmax = max(float(np.hypot(*np.asarray(e, float).reshape(-1, 2).T).max()) for e in sets if len(e))
        self.before.set_errors(pos_before, err_before, scale if same else auto_scale([err_before], field_px),
                               vmax if same else None)
        runs = [(names[0], err_before, "#ef6c00")]
        if err_after is not None:
            self.after.set_errors(pos_after, err_after, scale if same else auto_scale([err_after], field_px),
                                  vmax if same else None)
            runs.append((names[1], err_after, "#1565c0"))
        self.hist.set_runs(runs)
        lines = []
        for name, e, _ in runs:
            m = np.hypot(*np.asarray(e, float).reshape(-1, 2).T)
            lines.append(f"<b>{name}</b>: max {m.max():.2f} µm, RMS {np.sqrt(np.mean(m ** 2)):.2f} µm "
                         f"over {m.size} chips")
        if budget_um:
            lines.append(f"error budget (systematic error): ±{budget_um:.2f} µm on each axis"
                         + ("" if budget_measured else " (the recipe's default, not yet measured on this station)"))
        if same:
            lines.append(f"arrow scale: 1 µm = {scale:.1f} px")
        elif err_after is None:                 # one run: one scale, the other plot is empty
            lines.append(f"arrow scale: 1 µm = {self.before.scale:.1f} px")
        else:
            lines.append(f"arrow scales: {names[0]} 1 µm = {self.before.scale:.1f} px, "
                         f"{names[1]} 1 µm = {self.after.scale:.1f} px")
        self.summary.setText("<br>".join(lines))
