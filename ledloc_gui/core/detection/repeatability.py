"""Repeatability (the paper's section 3.1 test): N frames of a still scene, each chip's spread."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .types import DetectionResult


@dataclass
class RepeatabilityResult:
    x: np.ndarray              # (n,) mean centre of each chip tracked through all frames, px
    y: np.ndarray
    std_x: np.ndarray          # (n,) spread per chip, px
    std_y: np.ndarray
    range_x: np.ndarray        # (n,) max − min, px (the paper quotes this kind of figure)
    range_y: np.ndarray
    frames: int
    scale_um_per_px: float | None = None
    xs: np.ndarray | None = None   # (frames, n) each chip's centre in each frame, px (the paper's Fig. 5)
    ys: np.ndarray | None = None

    def track(self, point) -> dict | None:
        """The frame-by-frame centre of the chip nearest the point (px): the paper's Fig. 5."""
        if self.xs is None or not len(self.x):
            return None
        k = int(np.argmin(np.hypot(self.x - point[0], self.y - point[1])))
        return {"x_px": [float(v) for v in self.xs[:, k]], "y_px": [float(v) for v in self.ys[:, k]],
                "mean_px": [float(self.x[k]), float(self.y[k])]}

    def summary(self) -> dict:
        s = {"frames": self.frames, "chips": int(len(self.x)),
             "std_x_px": float(np.sqrt(np.mean(self.std_x ** 2))) if len(self.x) else None,
             "std_y_px": float(np.sqrt(np.mean(self.std_y ** 2))) if len(self.x) else None,
             "range_max_px": float(max(self.range_x.max(), self.range_y.max())) if len(self.x) else None}
        if self.scale_um_per_px and len(self.x):
            k = self.scale_um_per_px
            s.update(std_x_um=s["std_x_px"] * k, std_y_um=s["std_y_px"] * k, range_max_um=s["range_max_px"] * k)
        return s


def track_chips(results: list[DetectionResult], match_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The usable chips of the first frame through the others (nearest usable centre within
    match_px): their indices in the first frame, and (frames, chips) x and y, NaN where a
    frame did not have the chip."""
    ref = results[0]
    keep = np.flatnonzero(ref.usable)
    xs, ys = [ref.x[keep]], [ref.y[keep]]
    for r in results[1:]:
        ok = np.flatnonzero(r.usable)
        if not len(ok) or not len(keep):
            xs.append(np.full(len(keep), np.nan))
            ys.append(np.full(len(keep), np.nan))
            continue
        d = np.hypot(xs[0][:, None] - r.x[ok][None], ys[0][:, None] - r.y[ok][None])
        j = np.argmin(d, 1)
        hit = d[np.arange(len(keep)), j] <= match_px
        xs.append(np.where(hit, r.x[ok][j], np.nan))
        ys.append(np.where(hit, r.y[ok][j], np.nan))
    return keep, np.array(xs).reshape(len(results), len(keep)), np.array(ys).reshape(len(results), len(keep))


def repeatability(results: list[DetectionResult], scale_um_per_px: float | None = None,
                  match_px: float = 5.0) -> RepeatabilityResult:
    """Track the usable chips of the first frame through the others (nearest centre within
    match_px) and give each one's spread; chips lost in any frame are left out."""
    if len(results) < 2:
        raise ValueError("repeatability needs at least two frames")
    _, X, Y = track_chips(results, match_px)
    alive = ~np.isnan(X).any(0)
    X, Y = X[:, alive], Y[:, alive]
    return RepeatabilityResult(X.mean(0), Y.mean(0), X.std(0, ddof=1), Y.std(0, ddof=1),
                               np.ptp(X, 0), np.ptp(Y, 0), len(results), scale_um_per_px, X, Y)
