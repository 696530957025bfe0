"""The two-step calibration flow (the paper's Fig. 15), on any camera and stage.

1. Collect correspondences: centre a few well-spread chips from one image (or track one
   chip while the table steps over the field) and record, for each, its pixel offset in
   the first image and the table displacement that centred it.
2. Solve alpha (and the scale, first order), compensate, and verify on other chips (5 x 5
   in S order, fewer when the field holds fewer unused ones) against the systematic error.
3. Only if the verification misses the budget, fit the full model (tilts, perspective,
   distortion, table non-orthogonality) on every correspondence gathered so far, saying
   why, and verify again on other chips.

Chips are visited nearest to the localization point first and the map is refitted after
each, so a large rotation after a wafer swap cannot make the flow centre the wrong chip.
Nothing is saved here: the caller saves the profile only when the flow ends well, so a
cancel or a fault keeps the previous profile.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..calibration import CalibrationError, CalibrationResult, fit
from .analysis import VERIFY_FRAMES
from .control import CancelToken, Progress, ProgressFn, no_progress
from .positioning import ChipLost, ErrorSummary, Positioner, PositioningResult, anchored, chosen_or_why
from .sorder import grid_chips, spread_chips


MIN_VERIFY_K = 3        # a verification on fewer than 3 x 3 chips says too little about the field
GUIDE_PITCHES = 2.0     # how far out the first chip is when the plan would jump to the corners
EDGE_SHIFT_FRACTION = 0.25   # a richer model that moves the field corners by more than this share
                             # of the budget is taken even when the check is within the budget


@dataclass
class FlowSettings:
    nominal_scale_um_per_px: float
    systematic_error_um: float = 6.0
    n_chips: int = 5
    verify_k: int = 5                      # verification on k x k chips
    first_model: str = "similarity"        # step 1: alpha and scale
    full_model: str = "auto"               # step 2, only if step 1 misses the budget
    method: str = "chips"                  # "chips" (centre chips of one image) or "track" (one chip, known steps)
    track_k: int = 5                       # track method: k x k table steps
    margin_px: float = 60.0                # keep chosen chips this far from the image border
    frames_per_point: int = VERIFY_FRAMES  # frames averaged for each calibration correspondence
    working_distance_um: float | None = None


@dataclass
class Verification(ErrorSummary):
    results: list[PositioningResult]
    errors_um: np.ndarray                  # (N, 2) positioning error after the coarse move
    uv_px: np.ndarray                      # (N, 2) where each chip was in the image
    note: str = ""                         # why fewer chips than planned were verified

    def as_dict(self) -> dict[str, Any]:
        return {"max_error_um": self.max_error_um, "max_axis_error_um": self.max_axis_error_um,
                "rms_error_um": self.rms_error_um,
                "errors": self.errors_um.tolist(), "uv_px": self.uv_px.tolist(), "n": len(self.errors_um)}


def verified_text(verification: dict | None) -> str:
    """How a saved profile's verification came out, in a few words ('' when it has none): per
    axis, as the budget is judged; the length for profiles saved before that was recorded."""
    v = verification or {}
    if v.get("max_axis_error_um") is not None:
        return f"verified within ±{v['max_axis_error_um']:.2f} µm"
    if v.get("max_error_um") is not None:
        return f"verified max {v['max_error_um']:.2f} µm"
    return ""


@dataclass
class FlowResult:
    step1: CalibrationResult
    verification1: Verification
    step2: CalibrationResult | None = None
    verification2: Verification | None = None
    uv_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    w_um: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    decisions: list[str] = field(default_factory=list)
    budget_um: float = 6.0
    problems: list[str] = field(default_factory=list)   # after the flow: what could not be kept
    saved_profile: str | None = None                     # where the profile was saved, if it was

    @property
    def final(self) -> CalibrationResult:
        return self.step2 if self.step2 is not None else self.step1

    @property
    def final_verification(self) -> Verification:
        return self.verification2 if self.verification2 is not None else self.verification1

    @property
    def passed(self) -> bool:
        return self.final_verification.within(self.budget_um)


class CalibrationFlow:
    def __init__(self, positioner: Positioner, settings: FlowSettings, previous=None,
                 progress: ProgressFn = no_progress, cancel: CancelToken | None = None):
        self.pos = positioner
        self.s = settings
        self.progress = progress
        self.cancel = cancel or CancelToken()
        self.cancel.on_cancel.append(positioner.ctx.stage.stop)
        self._map = previous if previous is not None else self._nominal
        self.uv: list[np.ndarray] = []
        self.w: list[np.ndarray] = []

    # the map used while collecting: the previous profile, then refits as points arrive
    def _nominal(self, uv: np.ndarray) -> np.ndarray:
        return self.s.nominal_scale_um_per_px * np.asarray(uv, float)

    def _current(self, uv):
        return self._map(uv) if callable(self._map) else self._map.pixel_to_table(uv)

    def _refit(self) -> None:
        if len(self.uv) < 3:
            self._map = self._through_origin() or self._map
            return
        if len(self.uv) >= 3:
            try:
                r = fit(np.array(self.uv), np.array(self.w), "similarity", robust=False, loo=False, stderr=False)
                self._map = r.map
            except CalibrationError:
                pass    # keep the map we had: a degenerate set early on is no reason to stop

    def _through_origin(self):
        """Rotation and scale from the first one or two chips: the map is held to w(0) = 0, so
        one chip away from the localization point fixes both (as a complex factor w = c·uv)."""
        uv = np.array(self.uv, float)
        w = np.array(self.w, float)
        zu, zw = uv[:, 0] + 1j * uv[:, 1], w[:, 0] + 1j * w[:, 1]
        den = float(np.sum(np.abs(zu) ** 2))
        if den < (0.5 * min(self.pos.ctx.chip_size_px)) ** 2:
            return None             # a chip on the localization point says nothing about rotation
        c = complex(np.sum(np.conj(zu) * zw) / den)

        def m(q):
            z = (np.asarray(q, float)[:, 0] + 1j * np.asarray(q, float)[:, 1]) * c
            return np.column_stack([z.real, z.imag])
        return m

    def _guide_chip(self, uv_all: np.ndarray, plan: np.ndarray) -> int | None:
        """A chip a couple of pitches out, visited first when the plan jumps from the centre
        to the corners: with an unknown rotation of a few degrees the map's error grows with
        the distance, and a near chip fixes the rotation well enough for the far ones."""
        ctx = self.pos.ctx
        pitch = min(ctx.pitch_px) if ctx.pitch_px else 1.25 * max(ctx.chip_size_px)
        r = np.hypot(*uv_all.T)
        far = r[plan][r[plan] > 0.5 * pitch]
        if not len(far) or far.min() <= GUIDE_PITCHES * pitch * 1.5:
            return None
        free = np.setdiff1d(np.arange(len(uv_all)), plan)
        if not len(free):
            return None
        return int(free[np.argmin(np.abs(r[free] - GUIDE_PITCHES * pitch))])

    def _say(self, step: str, done: int, total: int, **data) -> None:
        self.cancel.check()
        self.progress(Progress(step, done, total, data or None))

    # ---- collection ---------------------------------------------------------------------------
    def _image_at_origin(self):
        ctx = self.pos.ctx
        origin = np.asarray(ctx.stage.position(), float)
        # averaged as each chip's last check is: this image is where every move starts from
        frame, det = self.pos.full_frame_mean(self.s.frames_per_point)
        ok = np.flatnonzero(det.usable)
        return origin, det.centres[ok] - ctx.point, ok, frame

    def collect_chips(self) -> None:
        ctx = self.pos.ctx
        self._say("Looking for well-spread chips", 0, self.s.n_chips)
        origin, uv_all, _, frame = self._image_at_origin()
        size = ctx.camera.sensor_size
        idx = chosen_or_why(spread_chips, self.pos.last_detection, uv_all + ctx.point, self.s.n_chips, size,
                            self.s.margin_px)
        idx = idx[np.argsort(np.hypot(*uv_all[idx].T))]      # nearest first, refitting as we go
        guide = self._guide_chip(uv_all, idx)
        if guide is not None:
            idx = np.concatenate([[guide], idx])
        self._say("Chips chosen", 0, len(idx), plan_px=uv_all[idx] + ctx.point, image=frame.image)
        for k, i in enumerate(idx):
            self._say(f"Centring calibration chip {k + 1} of {len(idx)}", k, len(idx), visit=k)
            pos = Positioner(ctx, self._current)
            r = pos.centre(uv_all[i], f"cal-{k + 1}", self.cancel, origin)
            # the correspondence: where the table went plus what is still needed, seen over a few frames
            still = pos.residual_um(self.s.frames_per_point)
            self.uv.append(uv_all[i])
            self.w.append(r.displacement_um + still)
            self._refit()
        self.pos.return_to(origin, self.cancel)

    def collect_track(self) -> None:
        """Track one chip while the table steps over the field: no reliance on the wafer's layout."""
        ctx = self.pos.ctx
        self._say("Centring the chip nearest the localization point", 0, 1)
        off = self.pos.nearest_in_full_frame()
        pos = Positioner(ctx, self._current)
        r = pos.centre(off, "track", self.cancel)
        home = np.asarray(r.final_um)
        # it need not sit exactly on the point (fine positioning may run out of corrections on a
        # noisy station): where it sits, seen over a few frames, enters every correspondence
        uv_home = pos.mean_offset(self.s.frames_per_point)
        still = pos.pixel_to_table(uv_home[None, :])[0]
        W, H = ctx.camera.sensor_size
        k = self.s.track_k
        g = np.linspace(-1, 1, k)
        half = np.array([W / 2 - self.s.margin_px, H / 2 - self.s.margin_px])
        nodes = np.array([(x, y) for y in g for x in g]) * half     # pixel offsets to put the chip at
        nodes = nodes[np.argsort(np.hypot(*nodes.T))]
        for j, uv_goal in enumerate(nodes):
            self._say(f"Tracking the chip: step {j + 1} of {len(nodes)}", j, len(nodes))
            d = -self._current(uv_goal[None, :])[0]        # moving by d puts the chip near uv_goal
            self.pos._move(*(home + d), _scratch(), self.cancel)
            uv = np.mean([self._find_near(uv_goal + uv_home) for _ in range(self.s.frames_per_point)], axis=0)
            self.uv.append(uv)
            self.w.append(still - (np.asarray(ctx.stage.position()) - home))
            self._refit()
        self.pos.return_to(home, self.cancel)

    def _find_near(self, uv_goal: np.ndarray) -> np.ndarray:
        """The tracked chip's offset, looked for in a region around where it should be."""
        from ..detection import roi_around

        ctx = self.pos.ctx
        W, H = ctx.camera.sensor_size
        roi = roi_around(ctx.point + uv_goal, ctx.chip_size_px, (H, W), ctx.pitch_px)
        frame, _ = self.pos.grab(roi)
        det, _ = self.pos.detect_frame(frame, roi)
        ok = np.flatnonzero(det.whole)
        if not len(ok):
            raise ChipLost("The tracked chip is out of view.")
        uv = det.centres[ok] - ctx.point
        j = int(np.argmin(np.hypot(*(uv - uv_goal).T)))
        pitch = min(ctx.pitch_px) if ctx.pitch_px else 1.25 * max(ctx.chip_size_px)
        if np.hypot(*(uv[j] - uv_goal)) > 0.35 * pitch:
            raise ChipLost("The tracked chip is not where it should be; it may have moved out of view.")
        return uv[j]

    # ---- verification -------------------------------------------------------------------------
    def verify(self, result: CalibrationResult, label: str, exclude_uv: np.ndarray | None = None,
               field_fraction: float = 1.0) -> Verification:
        ctx = self.pos.ctx
        origin, uv_all, _, frame = self._image_at_origin()
        exclude = set()
        if exclude_uv is not None and len(exclude_uv):
            d = np.linalg.norm(uv_all[:, None, :] - np.asarray(exclude_uv)[None, :, :], axis=2)
            exclude = set(np.flatnonzero(d.min(1) < 0.5 * min(ctx.chip_size_px)).tolist())
        # a field of big chips may not hold k x k chips that no earlier stage used: verify on
        # as large a grid as it does (a verification on used chips would not be independent)
        fresh = len(uv_all) - len(exclude)
        k = min(self.s.verify_k, math.isqrt(fresh))
        if k < min(self.s.verify_k, MIN_VERIFY_K):
            raise CalibrationError(
                f"{label}: the field of view holds only {fresh} chips that no earlier step used; "
                f"at least {MIN_VERIFY_K} x {MIN_VERIFY_K} = {MIN_VERIFY_K ** 2} are needed. Use a recipe with "
                f"fewer calibration chips, or a lens with a wider field.")
        note = "" if k == self.s.verify_k else (
            f"{label} on {k} x {k} chips: the field holds only {fresh} that no earlier step used "
            f"({self.s.verify_k} x {self.s.verify_k} planned).")
        idx = chosen_or_why(grid_chips, self.pos.last_detection, uv_all + ctx.point, k, ctx.camera.sensor_size,
                            self.s.margin_px, exclude, field_fraction)
        positioner = Positioner(ctx, result.map.pixel_to_table)
        out = []
        self._say(f"{label}: chips chosen", 0, len(idx), plan_px=uv_all[idx] + ctx.point, image=frame.image)
        for k, i in enumerate(idx):
            self._say(f"{label}: chip {k + 1} of {len(idx)}", k, len(idx), visit=k)
            r = positioner.centre(uv_all[i], f"{label}-{k + 1}", self.cancel, origin, self.s.frames_per_point)
            out.append(r)
            self.uv.append(uv_all[i])     # every verified chip is a fresh correspondence
            self.w.append(r.centring_displacement_um)
        self.pos.return_to(origin, self.cancel)
        return Verification(out, np.array([r.positioning_error_um for r in out]), uv_all[idx], note)

    # ---- the flow -----------------------------------------------------------------------------
    def _fit(self, model: str, radial: bool = False, refine: bool = False) -> CalibrationResult:
        """refine (step 2): the first step already missed the budget, so the budget says nothing
        about which richer model to take; without the nominal scale (no rigid `common`) and
        without a budget, `auto` takes the one the information criterion prefers."""
        W, H = self.pos.ctx.camera.sensor_size
        return fit(np.array(self.uv), np.array(self.w), model,
                   scale_um_per_px=None if refine and model == "auto" else self.s.nominal_scale_um_per_px,
                   systematic_error_um=None if refine and model == "auto" else self.s.systematic_error_um,
                   working_distance_um=self.s.working_distance_um, radial=radial, image_size=(W, H))

    # the flow's stages, which the guided recalibration runs one page at a time
    def collect(self) -> None:
        (self.collect_track if self.s.method == "track" else self.collect_chips)()

    def solve_first(self) -> tuple[CalibrationResult, str]:
        step1 = self._fit(self.s.first_model)
        a = step1.params.get("alpha_deg", float("nan"))
        return step1, (f"Step 1 ({step1.model}) on {len(self.uv)} chips: alpha = {a:.4f}°, "
                       f"scale = {step1.params.get('scale_um_per_px', float('nan')):.5f} µm/px.")

    def check(self, step1: CalibrationResult) -> tuple[Verification, CalibrationResult | None, str]:
        """Verify step 1 on chips not used to solve it; with the fit of the tilts and the rest
        when they are needed (None when they are not), and why."""
        v1 = self.verify(step1, "Verification", np.array(self.uv))
        full, said = self._judge(step1, v1)
        return v1, full, said + (f" {v1.note}" if v1.note else "")

    def _judge(self, step1: CalibrationResult, v1: Verification) -> tuple[CalibrationResult | None, str]:
        """The fit of the tilts and the rest when the check v1 says they are needed, and why."""
        b = self.s.systematic_error_um
        # the check of step 1, not the verification (which comes after, on other chips again)
        check = f"The check of step 1 on other chips: max error {v1.max_axis_error_um:.2f} µm (along an axis)"
        if not v1.within(b):
            return self.solve_full(), (
                f"{check} exceeds the systematic error ±{b:.2f} µm: "
                f"solving the tilts and the rest ({self.s.full_model}) on all {len(self.uv)} correspondences.")
        # within the budget; yet with the check's 25 chips the pairs may show a pattern the
        # tilts explain (a budget is a bound, the pattern is evidence): take them then too
        full, shift = self._edge_shift(step1)
        if shift > EDGE_SHIFT_FRACTION * b:
            return full, (f"{check} is within the systematic error ±{b:.2f} µm, but the {len(self.uv)} pairs "
                          f"show a pattern the {full.model} model explains better, and it moves the field "
                          f"corners by {shift:.2f} µm: solving the tilts and the rest ({self.s.full_model}) on them.")
        return None, f"{check} is within the systematic error ±{b:.2f} µm: beta and gamma are not needed."

    def _edge_shift(self, step1: CalibrationResult) -> tuple[CalibrationResult | None, float]:
        """The model the information criterion prefers on every pair so far, and how far it moves
        the field corners from step 1's prediction (0 when it prefers step 1's own model)."""
        try:
            full = self.solve_full()
        except CalibrationError:
            return None, 0.0
        if full.model == step1.model:
            return full, 0.0
        W, H = self.pos.ctx.camera.sensor_size
        hx, hy = (W - 1) / 2, (H - 1) / 2
        c = np.array([[-hx, -hy], [hx, -hy], [-hx, hy], [hx, hy]])
        d = anchored(full.map.pixel_to_table)(c) - anchored(step1.map.pixel_to_table)(c)
        return full, float(np.max(np.hypot(*d.T)))

    def solve_full(self) -> CalibrationResult:
        # with the verification's 25 chips there are points enough to see lens distortion too
        return self._fit(self.s.full_model, radial=True, refine=True)

    def verify_again(self, result: CalibrationResult, label: str = "Second verification") -> Verification:
        """Verify on chips none of the earlier stages used."""
        return self.verify(result, label, np.array(self.uv), field_fraction=0.85)

    def run(self) -> FlowResult:
        s = self.s
        self.collect()
        step1, said = self.solve_first()
        decisions = [said]
        v1, step2, said = self.check(step1)
        decisions.append(said)
        res = FlowResult(step1, v1, budget_um=s.systematic_error_um, decisions=decisions)
        if step2 is not None:
            v2 = self.verify_again(step2)
            res.step2, res.verification2 = step2, v2
            decisions.append(f"Step 2 ({step2.model}): verification max error {v2.max_axis_error_um:.2f} µm "
                             f"along an axis ({v2.max_error_um:.2f} µm in length), RMS {v2.rms_error_um:.2f} µm.")
            if v2.note:
                decisions.append(v2.note)
        res.uv_px, res.w_um = np.array(self.uv), np.array(self.w)
        decisions.append("PASS: within the error budget." if res.passed else
                         "FAIL: the verification misses the error budget; check focus, lighting and the budget.")
        return res


def _scratch():
    from .positioning import Timings

    return Timings()


def calibration_run(recipe: str, final: CalibrationResult, verification: Verification, passed: bool,
                    decisions: list[str], budget_um: float, saved_profile: str | None, started: float,
                    status: str = "ok", note: str = "", **summary: Any):
    """The results store's record of a verified calibration (the station's command and the
    wizard alike): the verdict, the budget it was judged by, and the profile it saved, if any."""
    from ..results import ChipRecord, Run

    chips = [ChipRecord(r.chip, *r.uv_px, *r.final_um, *r.positioning_error_um) for r in verification.results]
    return Run("calibration", recipe, final.model, params=final.params,
               summary={"passed": passed, "max_error_um": verification.max_error_um,
                        "max_axis_error_um": verification.max_axis_error_um,
                        "rms_error_um": verification.rms_error_um, "decisions": decisions,
                        "budget_um": budget_um, "saved_profile": saved_profile, **summary},
               chips=chips, started=started, status=status, note=note)
