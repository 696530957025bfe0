"""The station as one object: devices, recipe, active profile, results store, drift watch.

The command line and the GUI both drive the station through this; every run is recorded,
and a profile is saved only when a calibration flow has ended with its verification.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..recipes import ProfileStore, Recipe
from ..results import ChipRecord, ResultsStore, Run
from .analysis import (STILL_FRAMES, VERIFY_FRAMES, ErrorBudget, ImageRepeatability, TableRepeatability,
                       image_repeatability, table_repeatability)
from .calibration_flow import CalibrationFlow, FlowResult, FlowSettings, calibration_run
from .control import CancelToken, Cancelled, ProgressFn, no_progress
from .drift import DriftStatus, DriftWatch
from .positioning import (ErrorSummary, Positioner, PositioningResult, PositioningSettings, StationContext,
                          chosen_or_why)
from .sorder import far_chips, grid_chips


@dataclass
class PositionRun(ErrorSummary):
    results: list[PositioningResult]
    uv_px: np.ndarray
    errors_um: np.ndarray
    far: bool = False         # the chips farthest from the localization point, not spread over the field

    @property
    def centred(self) -> int:
        """Chips that fine positioning brought within its tolerance."""
        return sum(1 for r in self.results if r.success)

    def centring_line(self, tolerance_um: float, why: str) -> str:
        """How fine positioning went, in one line (the error map shows the coarse moves only),
        and when chips ran out of corrections, why (Station.shortfall)."""
        n, ok = len(self.results), self.centred
        if ok == n:
            return f"fine positioning: all {n} chips centred within {tolerance_um:g} µm"
        worst = max(r.final_residual_um for r in self.results if not r.success)
        return (f"fine positioning: {ok} of {n} chips centred within {tolerance_um:g} µm; the other {n - ok} "
                f"stopped short, up to {worst:.2f} µm off after the last correction. Why: {why}")

    def as_dict(self) -> dict[str, Any]:
        return {"max_error_um": self.max_error_um, "rms_error_um": self.rms_error_um,
                "errors": self.errors_um.tolist(), "uv_px": self.uv_px.tolist(),
                "centred": self.centred, "far": self.far, "chips": [r.as_dict() for r in self.results]}


@dataclass
class Station:
    camera: Any
    stage: Any
    clock: Any
    recipe: Recipe
    profiles: ProfileStore
    results: ResultsStore | None = None
    settings: PositioningSettings | None = None     # default: from the recipe and the measured budget
    working_distance_um: float | None = None
    messages: list[str] = field(default_factory=list)
    # what a job could not keep (its record, the budget file), until the caller takes it
    problems: list[str] = field(default_factory=list)
    unrecorded: str | None = None      # why there is no results store (told after every job)

    def __post_init__(self):
        if self.settings is None:
            self.settings = PositioningSettings(tolerance_um=self.recipe.positioning_tolerance_um)
        self.ctx = StationContext(self.camera, self.stage, self.clock, self.recipe.chip_size_px(),
                                  self.recipe.pitch_px(), settings=self.settings)
        self.profile_unusable = False      # an active profile there is, damaged or for another lens (told)
        try:
            self.profile = self.profiles.load_active()
        except Exception as exc:   # a damaged profile is reported; the nominal map stands in
            self.profile, self.profile_unusable = None, True
            self.messages.append(f"The active calibration profile could not be loaded ({exc}); "
                                 "positioning uses the nominal scale until the station is calibrated.")
        if self.profile is not None and not self._profile_fits():
            self.profile, self.profile_unusable = None, True
        measured = self.profiles.load_budget()
        damaged = self.profiles.budget_problem()
        if damaged:
            self.messages.append(f"The measured error budget could not be read: {damaged}. The recipe's "
                                 f"{self.recipe.budget_um:g} µm stands in until the budget is measured again.")
        self.systematic_error_um = measured or self.recipe.budget_um
        self.budget_measured = measured is not None
        self.drift = DriftWatch(self.systematic_error_um, self.camera.sensor_size, self.recipe.nominal_scale_um_per_px)
        if measured is not None:
            self.settings.use_noise(self.profiles.budget_figure("image_sigma_um"),
                                    self.profiles.budget_figure("table_sigma_um"))

    def error_budget(self, image_sigma_um: float, table_sigma_um: float) -> ErrorBudget:
        """The budget of these repeatabilities: a verification's check after the coarse move
        averages at least VERIFY_FRAMES frames, more where the image noise calls for them."""
        return ErrorBudget(image_sigma_um, table_sigma_um, self.recipe.table_accuracy_um,
                           frames_after=max(VERIFY_FRAMES, self.settings.frames_for(image_sigma_um)))

    def use_budget(self, b: ErrorBudget) -> None:
        """Judge by a budget measured on this station, and average its image noise out of fine
        positioning's checks."""
        self.systematic_error_um = b.systematic_error_um
        self.budget_measured = True
        self.drift.budget_um = b.systematic_error_um
        self.settings.use_noise(b.image_sigma_um, b.table_sigma_um)

    def _profile_fits(self) -> bool:
        """A profile made for another lens or zoom would send the table far off: refuse it."""
        try:
            w = self.profile.pixel_to_table(np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]]))
        except Exception as exc:
            self.messages.append(f"The active calibration profile cannot be used ({exc}); recalibrate.")
            return False
        scale = _mean_scale(w)
        nominal = self.recipe.nominal_scale_um_per_px
        if not 0.8 <= scale / nominal <= 1.25:
            self.messages.append(
                f"The active calibration profile does not fit this camera: it says {scale:.3f} µm/px where the "
                f"recipe's lens gives {nominal:.3f} µm/px. It is not used; calibrate the station again.")
            return False
        return True

    # ---- maps ---------------------------------------------------------------------------------
    @property
    def scale_um_per_px(self) -> float:
        """The scale positioning uses at the localization point: the calibration's (its mean
        over both image axes), or the recipe's nominal scale before one."""
        if self.profile is None:
            return self.recipe.nominal_scale_um_per_px
        p = np.asarray(self.ctx.point, float)
        return _mean_scale(self.profile.pixel_to_table(np.array([p, p + (100.0, 0.0), p + (0.0, 100.0)])))

    def pixel_to_table(self, uv: np.ndarray) -> np.ndarray:
        if self.profile is not None:
            return self.profile.pixel_to_table(uv)
        return self.recipe.nominal_scale_um_per_px * np.asarray(uv, float)

    @property
    def calibrated(self) -> bool:
        return self.profile is not None

    def shortfall(self, drift: DriftStatus | None = None) -> str:
        """Why fine positioning may run out of corrections on this station, and what to do
        (drift: the drift status, when the caller has it already)."""
        return self.settings.shortfall(self.calibrated, (drift or self.drift_status()).recalibrate)

    def positioner(self) -> Positioner:
        return Positioner(self.ctx, self.pixel_to_table)

    def _record(self, run: Run) -> None:
        """Record a run. A results store that cannot be written (damaged, read-only, a full
        disk) must not cost the job its results: the reason goes to problems instead."""
        if self.results is None:
            if self.unrecorded:
                self.problems.append(self.unrecorded)
            return
        try:
            self.results.record(run)
        except Exception as exc:    # sqlite3 or OSError
            where = getattr(self.results, "path", "the results store")
            self.problems.append(f"The {run.kind} run could not be recorded in {where}: {exc}. Its results "
                                 "are shown all the same; see `ledloc results` for what the store holds.")

    def take_problems(self) -> list[str]:
        """What the jobs since the last call could not keep, for the caller to show once."""
        out, self.problems = list(dict.fromkeys(self.problems)), []     # each once, in order
        return out

    # ---- jobs ---------------------------------------------------------------------------------
    def calibrate(self, method: str = "chips", n_chips: int = 5, full_model: str = "auto",
                  progress: ProgressFn = no_progress, cancel: CancelToken | None = None,
                  save: bool = True, track_k: int = 5) -> FlowResult:
        fs = FlowSettings(self.recipe.nominal_scale_um_per_px, self.systematic_error_um, n_chips=n_chips,
                          method=method, full_model=full_model, working_distance_um=self.working_distance_um,
                          track_k=track_k)
        flow = CalibrationFlow(self.positioner(), fs, self.profile, progress, cancel)
        started = time.time()
        try:
            res = flow.run()
        except Cancelled:
            self._record(Run("calibration", self.recipe.name, status="cancelled", started=started,
                             note="cancelled; the previous profile is kept"))
            raise
        except Exception as exc:
            # a move that the cancel's stop cut short is the cancel, not a fault
            status = "cancelled" if cancel is not None and cancel.cancelled else "failed"
            self._record(Run("calibration", self.recipe.name, status=status, started=started, note=str(exc)))
            raise
        ver = res.final_verification
        # the profile first: it is what the work was for, and a results store that cannot be
        # written must not cost it (nor a profile folder that cannot, the run's record)
        if save and res.passed:
            try:
                self.profiles.save(res.final, note="; ".join(res.decisions), verification=ver.as_dict())
                res.saved_profile = str(self.profiles.active_file())
                self.profile = res.final.map
                self.drift.reset()
            except OSError as exc:
                res.problems.append(f"The calibration passed but its profile could not be saved in "
                                    f"{self.profiles.dir}: {exc.strerror or exc}. The previous profile "
                                    f"stays in use; make the folder writable and calibrate again.")
        self._record(calibration_run(self.recipe.name, res.final, ver, res.passed, res.decisions,
                                     self.systematic_error_um, res.saved_profile, started,
                                     "failed" if res.problems else "ok", " ".join(res.problems)))
        res.problems.extend(self.take_problems())
        return res

    def position_run(self, k: int = 5, progress: ProgressFn = no_progress,
                     cancel: CancelToken | None = None, margin_px: float = 60.0, far: bool = False) -> PositionRun:
        """S-order positioning of k x k chips from one image (the paper's Fig. 16): spread over
        the field, or with far the k x k farthest from the localization point (Fig. 21)."""
        cancel = cancel or CancelToken()
        cancel.on_cancel.append(self.stage.stop)
        pos = self.positioner()
        origin = np.asarray(self.stage.position(), float)
        # averaged as fine positioning's checks are: every move of the run starts from this image
        _, det = pos.full_frame_mean(self.settings.frames())
        ok = np.flatnonzero(det.usable)
        uv_all = det.centres[ok] - self.ctx.point
        if far:
            idx = chosen_or_why(far_chips, det, uv_all, (0.0, 0.0), k)
        else:
            idx = chosen_or_why(grid_chips, det, uv_all + self.ctx.point, k, self.camera.sensor_size, margin_px)
        order = "round the field" if far else "S order"
        started = time.time()
        out: list[PositioningResult] = []
        from .control import Progress

        try:
            for j, i in enumerate(idx):
                cancel.check()
                progress(Progress(f"Positioning chip {j + 1} of {len(idx)} ({order})", j, len(idx)))
                r = pos.centre(uv_all[i], f"S{j + 1}", cancel, origin)
                out.append(r)
                self.drift.add(self.pixel_to_table(uv_all[i][None, :])[0], r.positioning_error_um)
            pos.return_to(origin, cancel)
        except BaseException as exc:
            # an interrupt (Ctrl-C at the command line) is the operator's cancel too
            stopped = isinstance(exc, (Cancelled, KeyboardInterrupt)) or cancel.cancelled
            note = "interrupted (Ctrl-C)" if isinstance(exc, KeyboardInterrupt) else str(exc) or type(exc).__name__
            self._record(self._position_record(out, started, "cancelled" if stopped else "failed", note, far))
            raise
        run = PositionRun(out, uv_all[idx], np.array([r.positioning_error_um for r in out]), far)
        # the run itself went well; what its errors say of the calibration goes with it
        drift = self.drift_status()
        self._record(self._position_record(out, started, "ok", drift.message if drift.recalibrate else "", far))
        return run

    def _position_record(self, out, started, status, note, far: bool) -> Run:
        chips = [ChipRecord(r.chip, *r.uv_px, *r.final_um, *r.positioning_error_um,
                            extra={"corrections": r.corrections, "success": r.success}) for r in out]
        errs = np.array([r.positioning_error_um for r in out]) if out else np.zeros((0, 2))
        summary = {"chips": len(out), "centred": sum(1 for r in out if r.success),
                   "max_error_um": float(np.hypot(*errs.T).max()) if len(out) else None, "far": far}
        return Run("positioning", self.recipe.name, self.profile.name if self.profile else "nominal",
                   params=self.profile.params() if self.profile else {}, summary=summary, chips=chips,
                   status=status, note=note, started=started)

    def drift_status(self) -> DriftStatus:
        """The drift watch's verdict; on a station never calibrated there is no calibration to
        drift, so the same figures say how far the nominal scale is off."""
        return self.drift.status(calibrated=self.calibrated)

    def image_repeatability(self, frames: int = STILL_FRAMES, progress: ProgressFn = no_progress,
                            cancel: CancelToken | None = None) -> ImageRepeatability:
        started = time.time()
        res = image_repeatability(self.positioner(), self.recipe.nominal_scale_um_per_px, frames, progress, cancel)
        self._record(Run("repeatability", self.recipe.name, summary=res.as_dict(), started=started))
        return res

    def table_repeatability(self, returns: int = 10, image_sigma_um: float = 0.0, progress: ProgressFn = no_progress,
                            cancel: CancelToken | None = None) -> TableRepeatability:
        cancel = cancel or CancelToken()
        cancel.on_cancel.append(self.stage.stop)
        # seen as precisely as fine positioning sees a chip with that image noise
        started = time.time()
        res = table_repeatability(self.positioner(), returns, image_sigma_um=image_sigma_um,
                                  progress=progress, cancel=cancel, frames=self.settings.frames_for(image_sigma_um))
        self._record(Run("repeatability", self.recipe.name, summary={"table": res.as_dict()}, started=started))
        return res

    def measure_budget(self, frames: int = STILL_FRAMES, returns: int = 10, progress: ProgressFn = no_progress,
                       cancel: CancelToken | None = None) -> tuple[ErrorBudget, ImageRepeatability, TableRepeatability]:
        started = time.time()
        img = self.image_repeatability(frames, progress, cancel)
        tab = self.table_repeatability(returns, img.sigma_um, progress, cancel)
        b = self.error_budget(img.sigma_um, tab.sigma_um)
        if b.usable:         # one that is not is neither saved nor used (the caller tells it)
            try:
                self.profiles.save_budget(b.as_dict())
            except OSError as exc:
                self.problems.append(f"The error budget could not be saved in {self.profiles.dir}: "
                                     f"{exc.strerror or exc}. It is used until the station is closed; make the "
                                     "folder writable and measure it again to keep it.")
            self.use_budget(b)
        self._record(Run("budget", self.recipe.name, summary=b.as_dict(), started=started))
        return b, img, tab


def _mean_scale(w: np.ndarray) -> float:
    """µm per px from the table positions of a point and of the points 100 px from it along u and v."""
    return float(np.mean([np.hypot(*(w[1] - w[0])), np.hypot(*(w[2] - w[0]))])) / 100.0
