"""Error analysis of the station (the paper's section 3): image repeatability, table
repeatability measured by vision, and the error budget (systematic error) they give.

Budget: the errors a perfect calibration still leaves after a coarse move, added as the
paper adds them (image ±3σ, table ±3σ, plus the table's stated accuracy, i.e. the
repeatable screw error that out-and-back moves cannot see). Each σ is that of the error
of a coarse move, which is a difference: the chip is seen in one frame before the move
and again after it (over the frames the verification averages), and the table's random
error enters at the start and at the end of the move. The paper adds single σs and so
undercounts both by up to √2.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..detection import RepeatabilityResult, repeatability
from .control import CancelToken, Progress, ProgressFn, no_progress
from .positioning import ChipLost, Positioner, detector_said

K_SIGMA = 3.0
VERIFY_FRAMES = 3      # frames averaged when a chip's error after a coarse move is measured
# still frames for the image repeatability: vibration moves every chip of a frame together, so
# the chips do not average it and ten frames (the paper's) give sigma only to about ±17 % (the
# budget then differed by 1.5 µm between two runs); fifty give it to about ±7 %
STILL_FRAMES = 50


@dataclass
class ImageRepeatability:
    result: RepeatabilityResult
    scale_um_per_px: float

    @property
    def sigma_px(self) -> float:
        r = self.result
        return float(np.sqrt(np.mean(np.concatenate([r.std_x, r.std_y]) ** 2))) if len(r.x) else float("nan")

    @property
    def sigma_um(self) -> float:
        return self.sigma_px * self.scale_um_per_px

    def as_dict(self) -> dict[str, Any]:
        d = self.result.summary()
        d.update(sigma_px=self.sigma_px, sigma_um=self.sigma_um)
        return d


@dataclass
class TableRepeatability:
    offsets_um: np.ndarray        # (N, 2) where the chip was seen after each return, µm
    image_sigma_um: float         # one frame's spread of the image, taken out of the table's
    distance_um: float
    frames: int = 1               # frames averaged after each return

    @property
    def measured_sigma_um(self) -> float:
        return float(np.sqrt(np.mean(np.var(self.offsets_um, axis=0, ddof=1))))

    @property
    def sigma_um(self) -> float:
        left = self.image_sigma_um ** 2 / max(self.frames, 1)
        return float(np.sqrt(max(self.measured_sigma_um ** 2 - left, 0.0)))

    @property
    def range_um(self) -> float:
        return float(np.ptp(self.offsets_um, axis=0).max())

    def as_dict(self) -> dict[str, Any]:
        return {"returns": len(self.offsets_um), "distance_um": self.distance_um, "frames": self.frames,
                "measured_sigma_um": self.measured_sigma_um, "sigma_um": self.sigma_um, "range_um": self.range_um}


@dataclass
class ErrorBudget:
    image_sigma_um: float          # one frame's spread of a chip centre, per axis
    table_sigma_um: float          # one move's random error, per axis
    table_accuracy_um: float
    frames_after: int = VERIFY_FRAMES

    @property
    def image_um(self) -> float:
        return K_SIGMA * self.image_sigma_um * float(np.sqrt(1.0 + 1.0 / self.frames_after))

    @property
    def table_um(self) -> float:
        return K_SIGMA * self.table_sigma_um * float(np.sqrt(2.0))

    @property
    def usable(self) -> bool:
        """A budget to judge by: one of 0 µm (nothing repeats short of exactly, as only a
        noise-free simulated station does) would fail every verification."""
        return self.systematic_error_um > 0

    @property
    def systematic_error_um(self) -> float:
        return self.image_um + self.table_um + self.table_accuracy_um

    def as_dict(self) -> dict[str, Any]:
        return {"image_um": self.image_um, "table_um": self.table_um,
                "table_accuracy_um": self.table_accuracy_um, "systematic_error_um": self.systematic_error_um,
                "k_sigma": K_SIGMA, "image_sigma_um": self.image_sigma_um, "table_sigma_um": self.table_sigma_um,
                "frames_after": self.frames_after}


def image_repeatability(pos: Positioner, scale_um_per_px: float, frames: int = STILL_FRAMES,
                        progress: ProgressFn = no_progress, cancel: CancelToken | None = None) -> ImageRepeatability:
    """N frames of a still scene; each chip's spread (the paper's Fig. 5)."""
    if frames < 2:
        raise ValueError("image repeatability needs at least 2 frames")
    # a recorded image can come again and again (a live camera's never do: no frame compared
    # there); same: every frame so far is the first one
    results, first, same = [], None, not pos.ctx.camera.sees_table
    for k in range(frames):
        if cancel:
            cancel.check()
        progress(Progress(f"Still frame {k + 1} of {frames}", k, frames))
        f, res = pos.full_frame()
        if same:
            first = f.image if first is None else first
            same = f.image is first or bool(np.array_equal(f.image, first))
        results.append(res)
    if same:
        # one recorded image shown again and again: a spread of exactly 0 would pass for a perfect camera
        raise ValueError(f"The {frames} still frames are one and the same recorded image: it shows no "
                         "repeatability. Measure it on the camera, or on a recording of still frames.")
    match = 0.25 * min(pos.ctx.chip_size_px)
    rep = repeatability(results, scale_um_per_px, match_px=match)
    if not len(rep.x):
        # a spread of no chips is no measurement: a budget made of it would judge nothing
        # the detector's own words say why, most often: chips of another size than the recipe's
        why = detector_said(results)
        raise ChipLost(f"No chip was found in all {frames} still frames" + (f" ({why})." if why else "."))
    return ImageRepeatability(rep, scale_um_per_px)


def table_repeatability(pos: Positioner, returns: int = 10, distance_um: float = 5_000.0,
                        image_sigma_um: float = 0.0, progress: ProgressFn = no_progress,
                        cancel: CancelToken | None = None, frames: int = 1) -> TableRepeatability:
    """Out and back N times (alternating directions), seeing where the chip comes back to, over
    a few frames each time: a noisy image would otherwise bury the table's spread in its own."""
    if returns < 2:
        raise ValueError("table repeatability needs at least 2 returns")
    ctx = pos.ctx
    # start from a chip centred on the localization point, so each return finds it there
    r = pos.centre(pos.nearest_in_full_frame(), "repeatability", cancel)
    home = np.asarray(r.final_um, float)
    tr = ctx.stage.travel
    dirs = [np.array(d, float) for d in ((1, 0), (0, 1), (-1, 0), (0, -1))]
    seen = []
    from .positioning import Timings

    tm = Timings()
    for k in range(returns):
        if cancel:
            cancel.check()
        progress(Progress(f"Out and back {k + 1} of {returns}", k, returns))
        out = home + dirs[k % 4] * distance_um
        if not tr.contains(*out):
            out = home - dirs[k % 4] * distance_um
        pos._move(*out, tm, cancel)
        pos._move(*home, tm, cancel)
        seen.append(pos.residual_um(frames))
    return TableRepeatability(np.array(seen), image_sigma_um, distance_um, max(int(frames), 1))
