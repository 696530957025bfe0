"""Centring a chip on the localization point: a coarse move by encoder, then fine
positioning by visual feedback (grab, detect the chip nearest the localization point in a
region of interest, map its offset through the calibration, correct) until the residual
is within tolerance or the corrections run out.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from ..detection import DetectionResult, detect, roi_around
from ..detection.repeatability import track_chips
from .control import CancelToken, Cancelled

if TYPE_CHECKING:   # core sees devices only through these interfaces, never imports a driver
    from ...hardware.camera import Camera, Frame
    from ...hardware.stage import Stage


class ChipLost(RuntimeError):
    """No usable chip where one was expected (moved out of view, missing, or ambiguous)."""


NOISE_PER_TOLERANCE = 3.0   # frames are averaged until the image's σ per axis is at most tolerance / this
TABLE_SIGMAS = 2.0          # a tolerance under this many table σ is missed by most corrections' landing


@dataclass
class PositioningSettings:
    tolerance_um: float = 1.0
    max_corrections: int = 3
    settle_s: float = 0.03           # wait after the controller reports the move done
    max_offset_pitch: float = 0.35   # a nearest chip further than this (in pitches) may be a neighbour
    image_sigma_um: float | None = None   # one frame's σ of a chip centre per axis (the measured budget's)
    table_sigma_um: float | None = None   # one move's random error per axis (the measured budget's)
    max_frames: int = 16             # most frames one check averages (each costs a grab)

    def frames(self) -> int:
        """Frames each fine-positioning check averages. A correction moves by what was measured,
        noise and all, and the check decides on it: with one frame's noise near the tolerance the
        table wanders by that noise and few checks pass. One frame while the noise is unknown."""
        return self.frames_for(self.image_sigma_um)

    def frames_for(self, image_sigma_um: float | None) -> int:
        """frames() for an image noise of image_sigma_um (µm per frame and axis; None: unknown)."""
        if not image_sigma_um or not self.tolerance_um > 0:
            return 1
        n = math.ceil((NOISE_PER_TOLERANCE * image_sigma_um / self.tolerance_um) ** 2 - 1e-9)
        return int(min(max(n, 1), max(self.max_frames, 1)))

    def use_noise(self, image_sigma_um: float | None, table_sigma_um: float | None) -> None:
        """The station's measured noise figures (0 or None: not known)."""
        self.image_sigma_um, self.table_sigma_um = image_sigma_um or None, table_sigma_um or None

    def shortfall(self, calibrated: bool = True, drifted: bool = False) -> str:
        """Why chips may run out of corrections here, and what to do about it: what the station
        knows of its table, map and image, most telling first."""
        tol, table = self.tolerance_um, self.table_sigma_um
        why = []
        below = bool(table and tol < TABLE_SIGMAS * table)
        if below:   # no frame count helps: each correction lands with the table's own spread
            why.append(f"the tolerance is below what the table repeats (σ {table:.2f} µm a move): raise the "
                       f"recipe's positioning tolerance to {TABLE_SIGMAS * table:.1f} µm or more")
        if not calibrated:
            why.append("the station is not calibrated, so it moves by the nominal scale and every correction "
                       "misses by that scale's error: calibrate the station")
        elif drifted:
            why.append("the calibration has drifted, so every correction misses by its error: recalibrate")
        if below:
            return "; ".join(why)
        if not self.image_sigma_um:
            why.append("the image noise is not measured yet, so each check looks at one frame only: measure the "
                       "error budget, and each check then averages as many frames as the noise needs")
            return "; ".join(why)
        n = self.frames()
        left = self.image_sigma_um / math.sqrt(n)
        if left * NOISE_PER_TOLERANCE > tol * 1.001:
            why.append(f"even {n} frames a check leave image noise of σ {left:.2f} µm, near the tolerance: "
                       f"raise the recipe's positioning tolerance")
        elif not why:
            why.append(f"each check averages {n} frame{'s' if n > 1 else ''} (image noise σ {left:.2f} µm): the "
                       f"table does not come to rest within {tol:g} µm reliably; raise the recipe's "
                       f"positioning tolerance")
        return "; ".join(why)


@dataclass
class StationContext:
    """What positioning needs to know about the station, all in plain numbers."""

    camera: "Camera"
    stage: "Stage"
    clock: Any                                   # .now() and .sleep(s): the station's clock
    chip_size_px: tuple[float, float]
    pitch_px: tuple[float, float] | None = None
    localization_point: tuple[float, float] | None = None   # default: the image centre
    detect_options: dict[str, Any] = field(default_factory=dict)
    settings: PositioningSettings = field(default_factory=PositioningSettings)

    @property
    def point(self) -> np.ndarray:
        if self.localization_point is not None:
            return np.asarray(self.localization_point, float)
        w, h = self.camera.sensor_size
        return np.array([(w - 1) / 2, (h - 1) / 2])


@dataclass
class Timings:
    move_s: float = 0.0
    settle_s: float = 0.0
    grab_s: float = 0.0
    detect_s: float = 0.0

    def add(self, other: "Timings") -> None:
        for k in ("move_s", "settle_s", "grab_s", "detect_s"):
            setattr(self, k, getattr(self, k) + getattr(other, k))

    @property
    def total_s(self) -> float:
        return self.move_s + self.settle_s + self.grab_s + self.detect_s

    def as_dict(self) -> dict[str, float]:
        return {"move_s": self.move_s, "settle_s": self.settle_s, "grab_s": self.grab_s,
                "detect_s": self.detect_s, "total_s": self.total_s}


@dataclass
class PositioningResult:
    chip: str
    uv_px: tuple[float, float]                    # offset of the chip in the image it was chosen from
    start_um: tuple[float, float]                 # table (encoder) before the coarse move
    target_um: tuple[float, float]                # where the calibration sent the table
    residuals_um: list[tuple[float, float]]       # displacement still needed after the coarse move, then after each correction
    final_um: tuple[float, float] = (0.0, 0.0)    # table (encoder) at the end
    success: bool = False
    timings: Timings = field(default_factory=Timings)

    @property
    def positioning_error_um(self) -> tuple[float, float]:
        """The error of the coarse move, in the paper's sign (eq. 2: e = predicted − true
        displacement). The true displacement is the centring one (where fine positioning took
        the table, by encoder, plus what it still saw at the end), so the map under test enters
        only through that last, small residual. Read as the first residual, the whole miss went
        through the map: before calibration every error vector came out turned by −α."""
        e = np.asarray(self.target_um) - np.asarray(self.start_um) - self.centring_displacement_um
        return (float(e[0]), float(e[1]))

    @property
    def centring_displacement_um(self) -> np.ndarray:
        """The displacement that centres the chip: where the table went, plus the residual still
        seen at the end (so a chip need not be centred exactly to give an exact correspondence)."""
        return self.displacement_um + np.asarray(self.residuals_um[-1])

    @property
    def corrections(self) -> int:
        return len(self.residuals_um) - 1

    @property
    def final_residual_um(self) -> float:
        return float(np.hypot(*self.residuals_um[-1]))

    @property
    def displacement_um(self) -> np.ndarray:
        """The table displacement that centred the chip (start to end, by encoder)."""
        return np.asarray(self.final_um) - np.asarray(self.start_um)

    def as_dict(self) -> dict[str, Any]:
        return {"chip": self.chip, "uv_px": list(self.uv_px), "start_um": list(self.start_um),
                "target_um": list(self.target_um), "final_um": list(self.final_um),
                "positioning_error_um": list(self.positioning_error_um),
                "residuals_um": [list(r) for r in self.residuals_um], "corrections": self.corrections,
                "success": self.success, "timings": self.timings.as_dict()}


class ErrorSummary:
    """Figures of a set of positioning errors (``errors_um``, (N, 2) µm)."""

    errors_um: np.ndarray

    @property
    def max_error_um(self) -> float:
        return float(np.hypot(*self.errors_um.T).max()) if len(self.errors_um) else float("nan")

    @property
    def rms_error_um(self) -> float:
        return float(np.sqrt(np.mean(np.sum(self.errors_um ** 2, 1)))) if len(self.errors_um) else float("nan")

    @property
    def max_axis_error_um(self) -> float:
        """The largest error in x or y alone: what the paper's "±6 µm" bounds."""
        return float(np.abs(self.errors_um).max()) if len(self.errors_um) else float("nan")

    def within(self, budget_um: float) -> bool:
        """Every error inside the budget on each axis. The budget bounds an axis: its terms are
        per-axis spreads (3 σ) and the table's ± accuracy, as the paper's ±6 µm is; against the
        length of the error, a chip off by the budget in x and y both would count √2 times it."""
        return self.max_axis_error_um <= budget_um


def chosen_or_why(choose: Callable[..., np.ndarray], det: DetectionResult | None, *args, **kw) -> np.ndarray:
    """choose(*args, **kw), one of sorder's choosers of chips; when the image holds too few,
    the refusal also says what the detection saw (most often: chips of another size than the
    recipe's, on another wafer)."""
    try:
        return choose(*args, **kw)
    except ValueError as exc:
        why = detector_said([det] if det is not None else [])
        raise ValueError(f"{exc} ({why})" if why else str(exc)) from None


def detector_said(results) -> str:
    """What the detections' warnings say, each once (most often: chips of another size than
    the recipe's), or ""."""
    return "; ".join(dict.fromkeys(w for r in results for w in r.warnings))


MapFn = Callable[[np.ndarray], np.ndarray]     # (N, 2) pixel offsets -> (N, 2) table displacements µm


def anchored(fn: MapFn) -> MapFn:
    """A map held to w(0) = 0: a chip already on the localization point needs no move, by
    definition, so a fitted offset (noise of the fit) must not pull fine positioning off it."""
    def m(uv):
        return fn(uv) - fn(np.zeros((1, 2)))
    return m


class Positioner:
    def __init__(self, ctx: StationContext, pixel_to_table: MapFn):
        self.ctx = ctx
        self.pixel_to_table = anchored(pixel_to_table)
        self.last_detection: DetectionResult | None = None

    # ---- seeing -------------------------------------------------------------------------------
    def grab(self, roi: tuple[int, int, int, int] | None = None) -> tuple["Frame", float]:
        cam = self.ctx.camera
        t0 = self.ctx.clock.now()
        has_roi = "roi" in cam.settings()
        if has_roi:
            cam.set("roi", roi)
        try:
            f = cam.grab()
        finally:
            if has_roi and roi is not None:
                cam.set("roi", None)
        return f, self.ctx.clock.now() - t0

    def detect_frame(self, frame: "Frame", roi=None) -> tuple[DetectionResult, float]:
        """Detect on a frame; coordinates returned on the full sensor."""
        t0 = time.perf_counter()
        img = frame.image
        local_roi = None
        if roi is not None and frame.offset == (0, 0) and img.shape[:2] != (roi[3], roi[2]):
            local_roi = roi     # the camera gave the whole sensor: let the detector crop
        res = detect(img, self.ctx.chip_size_px, roi=local_roi, **self.ctx.detect_options)
        if frame.offset != (0, 0):
            res.x = res.x + frame.offset[0]
            res.y = res.y + frame.offset[1]
        self.last_detection = res
        return res, time.perf_counter() - t0

    def full_frame(self) -> tuple["Frame", DetectionResult]:
        f, _ = self.grab(None)
        res, _ = self.detect_frame(f)
        return f, res

    def full_frame_mean(self, frames: int = 1) -> tuple["Frame", DetectionResult]:
        """full_frame with each usable chip's centre averaged over frames frames of the still
        table. A frame's vibration moves every chip in it alike: the image every move of a run
        starts from would give all of the run's errors that one offset."""
        f, det = self.full_frame()
        if frames <= 1 or not det.usable.any():
            return f, det
        results = [det] + [self.full_frame()[1] for _ in range(frames - 1)]
        ok, X, Y = track_chips(results, 0.25 * min(self.ctx.chip_size_px))
        det = det.select(np.arange(len(det.x)))      # a copy: the first frame's, centres averaged
        det.x[ok], det.y[ok] = np.nanmean(X, 0), np.nanmean(Y, 0)
        self.last_detection = det
        return f, det

    def nearest_in_full_frame(self) -> np.ndarray:
        """Pixel offset of the usable chip nearest the localization point, from a whole frame
        (the chip right under it may be missing, and then its neighbour is a pitch away)."""
        _, res = self.full_frame()
        k = res.nearest(self.ctx.point)
        if k is None:
            why = detector_said([res])
            raise ChipLost(f"No usable chip in view{f' ({why})' if why else ''}: check the camera, focus, "
                           "lighting and the recipe.")
        return res.centres[k] - self.ctx.point

    def offset_of_nearest(self, timings: Timings | None = None) -> np.ndarray:
        """Pixel offset (from the localization point) of the usable chip nearest to it."""
        ctx = self.ctx
        p = ctx.point
        w, h = ctx.camera.sensor_size
        roi = roi_around(p, ctx.chip_size_px, (h, w), ctx.pitch_px)
        frame, t_grab = self.grab(roi)
        res, t_det = self.detect_frame(frame, roi)
        if timings is not None:
            timings.grab_s += t_grab
            timings.detect_s += t_det
        # a chipped or dusty chip still has a trustworthy centre (its fit ignores the notch);
        # only chips cut by the border or merged with a neighbour are unfit
        k = res.nearest(p, usable_only=False)
        if k is None:
            raise ChipLost("No usable chip near the localization point: the chip may be missing, damaged, "
                           "or out of view.")
        off = res.centres[k] - p
        pitch = min(ctx.pitch_px) if ctx.pitch_px else 1.25 * max(ctx.chip_size_px)
        if np.hypot(*off) > ctx.settings.max_offset_pitch * pitch:
            raise ChipLost(f"The nearest chip is {np.hypot(*off):.0f} px from the localization point, too far "
                           "to be sure it is the chip that was meant; check the calibration (after a wafer "
                           "swap or a change of zoom, recalibrate).")
        return off

    def mean_offset(self, frames: int = 1, timings: Timings | None = None) -> np.ndarray:
        """offset_of_nearest averaged over a few frames (image noise and vibration average out;
        the table is still)."""
        return np.mean([self.offset_of_nearest(timings) for _ in range(max(1, frames))], axis=0)

    def residual_um(self, frames: int = 1, timings: Timings | None = None) -> np.ndarray:
        """The displacement still needed to centre the chip nearest the localization point,
        seen over a few frames."""
        return self.pixel_to_table(self.mean_offset(frames, timings)[None, :])[0]

    # ---- moving -------------------------------------------------------------------------------
    def _move(self, x: float, y: float, timings: Timings, cancel: CancelToken | None = None) -> None:
        """One move of a job, and the settle after it. The stage's count of halts is read before
        the job's cancel is looked at: a STOP that comes after that look (in the settle before,
        or while this move is being sent) is then one the stage drops the move for, so the table
        never sets off again after it."""
        clock, stage = self.ctx.clock, self.ctx.stage
        marks = stage.halt_marks()
        if cancel is not None:
            cancel.check()
        t0 = clock.now()
        try:
            with stage.asked_at(marks):
                stage.move_to(float(x), float(y), wait=True)
        except Exception:
            # the move dropped for the job's own STOP (the stage's StageStopped): a cancel, told as one
            if cancel is not None and cancel.cancelled:
                raise Cancelled("cancelled by the operator") from None
            raise
        t1 = clock.now()
        clock.sleep(self.ctx.settings.settle_s)
        timings.move_s += t1 - t0
        timings.settle_s += clock.now() - t1

    def return_to(self, where, cancel: CancelToken | None = None) -> None:
        """A job's last move, back to where it started: a STOP before it is its last move too."""
        self._move(*np.asarray(where, float), Timings(), cancel)
        if cancel is not None:
            cancel.check()            # a STOP that came during it ends the job as cancelled, not "ok"

    def centre(self, uv_px, chip: str = "", cancel: CancelToken | None = None,
               origin_um=None, error_frames: int = 1) -> PositioningResult:
        """Centre the chip seen at pixel offset uv_px (from the localization point) in the
        image taken with the table at origin_um (default: where the table is now).
        error_frames > 1 averages the last check of the position over that many frames (the
        move's error is read from it: a verification wants the error of the move, not the noise
        of one frame); the checks before it average as the station's noise calls for."""
        s = self.ctx.settings
        uv = np.asarray(uv_px, float).reshape(2)
        start = np.asarray(self.ctx.stage.position() if origin_um is None else origin_um, float)
        w = self.pixel_to_table(uv[None, :])[0]
        target = start + w
        tm = Timings()
        res = PositioningResult(chip, (float(uv[0]), float(uv[1])), tuple(start), tuple(target), [], timings=tm)
        self._move(*target, tm, cancel)
        pos = target
        frames = max(1, s.frames())
        while True:
            if cancel:
                cancel.check()
            e = self.residual_um(frames, tm)
            res.residuals_um.append((float(e[0]), float(e[1])))
            if np.hypot(*e) <= s.tolerance_um:
                res.success = True
                break
            if res.corrections >= s.max_corrections:
                break
            pos = pos + e
            self._move(*pos, tm, cancel)
        if error_frames > frames:
            # the move's error is read from this last check (positioning_error_um): the same
            # place seen again over more frames (the table has not moved since)
            e = self.residual_um(error_frames, tm)
            res.residuals_um[-1] = (float(e[0]), float(e[1]))
        res.final_um = tuple(float(v) for v in self.ctx.stage.position())
        return res
