"""The guided recalibration after a wafer swap, one stage at a time (the wizard's work).

Stages: image repeatability, table repeatability and the error budget they give, collect
correspondences, solve alpha and compensate (then the tilts and the rest only if the check
misses the budget), verify on other chips (5 x 5 in S order), save. Redoing a stage clears every
later one. Nothing is written until `save`: a cancel or a fault anywhere keeps the previous
profile and budget (the noise measured is used by fine positioning at once, and given back on
leaving without saving).
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..calibration import CalibrationResult
from ..calibration.report import edge_effects, result_dict
from ..files import plain_json, write_atomic, write_json_atomic
from ..results import Run
from .analysis import STILL_FRAMES, ErrorBudget, ImageRepeatability, TableRepeatability
from .calibration_flow import CalibrationFlow, FlowSettings, Verification, calibration_run
from .control import CancelToken, Cancelled, ProgressFn, no_progress
from .positioning import anchored

STAGES = ("image", "table", "collect", "solve", "verify")
# model parameters under the names a person reads them by
READABLE = {"alpha": "alpha_deg", "scale": "scale_um_per_px", "beta": "beta_deg", "gamma": "gamma_deg",
            "psi": "nonorthogonality_deg", "ky": "y_scale_ratio", "k1": "k1"}


# why step 2 chose its model when the information criterion did (the budget left out on purpose)
STEP2_AICC = "the lowest AICc: the budget does not choose among the richer models"


@dataclass
class Solution:
    step1: CalibrationResult
    check: Verification              # step 1 verified on chips not used to solve it
    step2: CalibrationResult | None  # the tilts and the rest, when the check called for them
    decisions: list[str]

    @property
    def needs_full(self) -> bool:
        return self.step2 is not None

    @property
    def final(self) -> CalibrationResult:
        return self.step2 if self.step2 is not None else self.step1


class Recalibration:
    def __init__(self, station, frames: int | None = None, returns: int = 10):
        self.station = station
        self.frames = STILL_FRAMES if frames is None else frames
        self.returns = returns
        self.previous = station.profile       # the map before this recalibration (None: nominal)
        self.image: ImageRepeatability | None = None
        self.table: TableRepeatability | None = None
        self.budget: ErrorBudget | None = None
        self.flow: CalibrationFlow | None = None
        self.collected = 0                    # correspondences from the collect stage
        self.checked = 0                      # ... and with the solve stage's check
        self.solution: Solution | None = None
        self.verification: Verification | None = None
        self.saved_path: Path | None = None
        self.saved_any: Path | None = None      # the last profile this session saved (kept by a redo)
        self.started = self.budget_started = time.time()
        self._noise_before = (station.settings.image_sigma_um, station.settings.table_sigma_um)

    # ---- state --------------------------------------------------------------------------------
    def clear_from(self, stage: str) -> None:
        """Redoing a stage makes every later result stale."""
        later = STAGES[STAGES.index(stage):]
        if "image" in later:
            self.image = None
            self.station.settings.use_noise(*self._noise_before)
        if "table" in later:
            self.table = self.budget = None
        if "collect" in later:
            self.flow, self.collected = None, 0
        if "solve" in later:
            self.solution = None
        if "verify" in later:
            self.verification = None
        self.saved_path = None

    def done(self, stage: str) -> bool:
        return {"image": self.image, "table": self.budget, "collect": self.flow if self.collected else None,
                "solve": self.solution, "verify": self.verification}[stage] is not None

    @property
    def budget_um(self) -> float:
        """The measured budget of this session, else the one the station already had."""
        return self.budget.systematic_error_um if self.budget is not None else self.station.systematic_error_um

    @property
    def budget_source(self) -> str:
        if self.budget is not None:
            return "measured now"
        return "measured earlier on this station" if self.station.budget_measured else "the recipe's default"

    @property
    def passed(self) -> bool:
        return self.verification is not None and self.verification.within(self.budget_um)

    def _old_map(self, uv: np.ndarray) -> np.ndarray:
        if self.previous is not None:
            return self.previous.pixel_to_table(uv)
        return self.station.recipe.nominal_scale_um_per_px * np.asarray(uv, float)

    # ---- stages -------------------------------------------------------------------------------
    def measure_image(self, progress: ProgressFn = no_progress, cancel: CancelToken | None = None):
        self.clear_from("image")
        self.budget_started = time.time()
        self.image = self.station.image_repeatability(self.frames, progress, cancel)
        # fine positioning in the later stages averages out the noise measured now
        self.station.settings.use_noise(self.image.sigma_um, self.station.settings.table_sigma_um)
        return self.image

    def measure_table(self, progress: ProgressFn = no_progress, cancel: CancelToken | None = None):
        self.clear_from("table")
        if self.image is None:
            self.budget_started = time.time()
        img = self.image.sigma_um if self.image is not None else 0.0
        self.table = self.station.table_repeatability(self.returns, img, progress, cancel)
        self.budget = self.station.error_budget(img, self.table.sigma_um)
        self.station.settings.use_noise(self.station.settings.image_sigma_um, self.table.sigma_um)
        return self.budget

    def abandon(self) -> None:
        """Leaving without saving: the station goes back to the noise figures of its saved budget.
        A verification that passed is recorded, as cancelled (one that failed was recorded then)."""
        if self.saved_any is None:
            self.station.settings.use_noise(*self._noise_before)
        if self.verification is not None and self.passed and self.saved_path is None:
            self._record_calibration("cancelled", "guided recalibration: verified, but left before Finish; "
                                     "nothing was saved, the previous profile is kept")

    def collect(self, progress: ProgressFn = no_progress, cancel: CancelToken | None = None) -> None:
        self.clear_from("collect")
        self.started = time.time()        # the calibration's own start (the measurements before are runs of their own)
        st = self.station
        fs = FlowSettings(st.recipe.nominal_scale_um_per_px, self.budget_um,
                          working_distance_um=st.working_distance_um)
        flow = CalibrationFlow(st.positioner(), fs, self.previous, progress, cancel)
        self._run(flow.collect, flow.cancel)
        self.flow, self.collected = flow, len(flow.uv)

    def _prepare(self, keep: int, progress, cancel) -> CalibrationFlow:
        """The first keep correspondences only (those of the stages before this one), with this
        run's progress and cancel."""
        f = self.flow
        if f is None:
            raise RuntimeError("collect the chips first")
        del f.uv[keep:], f.w[keep:]
        f.progress = progress
        f.cancel = cancel or CancelToken()
        f.cancel.on_cancel.append(self.station.stage.stop)
        f.s.systematic_error_um = self.budget_um
        return f

    def solve(self, progress: ProgressFn = no_progress, cancel: CancelToken | None = None) -> Solution:
        """Alpha and scale from the collected chips, checked on 25 others (fewer when the field
        holds fewer unused ones); the tilts and the rest only when the check misses the budget
        (the paper's Fig. 15)."""
        self.clear_from("solve")
        f = self._prepare(self.collected, progress, cancel)
        step1, said = f.solve_first()
        check, step2, said2 = self._run(lambda: f.check(step1), f.cancel)
        decisions = [said, said2]
        if step2 is not None:
            sel = step2.selection
            # step 2 leaves the budget out on purpose (the check already called for more than step 1,
            # so the budget does not choose among richer models): say so, not "no systematic error given"
            why = ("" if not sel else f" ({STEP2_AICC})" if sel["method"] == "aicc" else f" ({sel['reason']})")
            decisions.append(f"Step 2 chose the {step2.model} model{why}.")
        self.solution = Solution(step1, check, step2, decisions)
        self.checked = len(f.uv)          # the collected chips and the check's
        return self.solution

    def verify(self, progress: ProgressFn = no_progress, cancel: CancelToken | None = None) -> Verification:
        if self.solution is None:
            raise RuntimeError("solve the calibration first")
        self.clear_from("verify")
        # the check's chips stay in the list, so the final verification uses others
        f = self._prepare(self.checked, progress, cancel)
        self.verification = self._run(lambda: f.verify_again(self.solution.final, "Final verification"), f.cancel)
        if not self.passed:           # nothing will be saved: the record is kept now
            self._record_calibration("ok", "guided recalibration: the verification missed the budget; nothing "
                                     "was saved, the previous profile is kept")
        return self.verification


    def _record_calibration(self, status: str, note: str = "") -> None:
        """The calibration in the results store, with the budget its verdict was judged by."""
        st = self.station
        st._record(calibration_run(st.recipe.name, self.solution.final, self.verification, self.passed,
                                   self.solution.decisions, self.budget_um,
                                   None if self.saved_path is None else str(self.saved_path), self.started,
                                   status, note, budget_source=self.budget_source, guided=True))

    def _run(self, fn, cancel: CancelToken):
        """Record a fault or cancel in the results store, as the station's own jobs do (a move
        that the cancel's stop cut short is the cancel, not a fault)."""
        try:
            return fn()
        except BaseException as exc:
            status = "cancelled" if isinstance(exc, Cancelled) or cancel.cancelled else "failed"
            self.station._record(Run("calibration", self.station.recipe.name, status=status, started=self.started,
                                     note=f"guided recalibration: {exc}; the previous profile is kept"))
            raise

    # ---- before and after ---------------------------------------------------------------------
    def before_errors_um(self, v: Verification) -> np.ndarray:
        """The error the previous profile (or the nominal scale) would have made on the same
        chips: its prediction minus the displacement that really centred each one."""
        uv = np.array([r.uv_px for r in v.results], float)
        need = np.array([r.centring_displacement_um for r in v.results])
        return anchored(self._old_map)(uv) - need

    def parameter_table(self, res: CalibrationResult) -> list[dict[str, Any]]:
        """Each estimated parameter, in readable units, with its uncertainty and what a one-sigma
        change of it moves at the field edge (None where no simple figure exists)."""
        W, H = self.station.camera.sensor_size
        from_theta = {READABLE.get(k, k): v for k, v in edge_effects(res, (W, H)).items()}
        s = float(res.params.get("scale_um_per_px") or self.station.recipe.nominal_scale_um_per_px)
        r_um = float(np.hypot((W - 1) / 2, (H - 1) / 2)) * s
        geometric = {"alpha_deg": lambda e: np.deg2rad(e) * r_um,
                     "nonorthogonality_deg": lambda e: np.deg2rad(e) * r_um,
                     "scale_um_per_px": lambda e: e / s * r_um,
                     "y_scale_ratio": lambda e: e * (H - 1) / 2 * s,
                     "keystone_u_ppm_per_mm": lambda e: e * 1e-9 * r_um ** 2,
                     "keystone_v_ppm_per_mm": lambda e: e * 1e-9 * r_um ** 2}
        rows = []
        for key, err in res.stderr.items():
            if err is None or key in ("tx_um", "ty_um") or not isinstance(res.params.get(key), float):
                continue
            um = from_theta.get(key)
            if um is None and key in geometric:
                um = float(geometric[key](err))
            rows.append({"name": key, "value": res.params[key], "stderr": err, "edge_effect_um": um})
        return rows

    # ---- save and report ----------------------------------------------------------------------
    def save(self) -> Path:
        """Make the verified profile the recipe's active one (and keep the budget measured)."""
        if self.verification is None or self.solution is None:
            raise RuntimeError("verify the calibration before saving it")
        if not self.passed:
            raise RuntimeError(f"the verification missed the error budget ({self.verification.max_axis_error_um:.2f} "
                               f"µm along an axis > ±{self.budget_um:.2f} µm); the profile is not saved")
        st, v, final = self.station, self.verification, self.solution.final
        if self.budget is not None:
            st.profiles.save_budget(self.budget.as_dict())
            st.use_budget(self.budget)
            st._record(Run("budget", st.recipe.name, summary={**self.budget.as_dict(), "guided": True},
                           started=self.budget_started))
        self.saved_path = self.saved_any = st.profiles.save(final, note="; ".join(self.solution.decisions),
                                                            verification=v.as_dict())
        st.profile = final.map
        st.drift.reset()
        self._record_calibration("ok")
        return self.saved_path

    def report(self) -> dict[str, Any]:
        st = self.station
        d: dict[str, Any] = {"recipe": st.recipe.to_dict(), "made": time.strftime("%Y-%m-%d %H:%M:%S"),
                             "budget_um": self.budget_um, "budget_source": self.budget_source}
        if self.image is not None:
            d["image_repeatability"] = self.image.as_dict()
        if self.table is not None:
            d["table_repeatability"] = self.table.as_dict()
        if self.budget is not None:
            d["budget"] = self.budget.as_dict()
        if self.solution is not None:
            s = self.solution
            d["step1"] = result_dict(s.step1)
            d["check"] = s.check.as_dict()
            d["step2"] = result_dict(s.step2) if s.step2 is not None else None
            sel = (d["step2"] or {}).get("selection")
            if isinstance(sel, dict) and sel.get("method") == "aicc":
                # as the decisions say it: the budget was left out on purpose, not missing
                d["step2"]["selection"] = {**sel, "reason": STEP2_AICC, "budget_left_out": True}
            d["decisions"] = s.decisions
            d["parameters"] = self.parameter_table(s.final)
        if self.verification is not None:
            v = self.verification
            d["verification"] = {**v.as_dict(), "before_errors": self.before_errors_um(v).tolist(),
                                 "passed": self.passed}
        if self.saved_path is not None:
            d["profile"] = str(self.saved_path)
        return d

    def chips_csv(self) -> str:
        """One row per verified chip: where it was, the error before (old profile) and after."""
        out = io.StringIO()
        wr = csv.writer(out)
        wr.writerow(["chip", "u_px", "v_px", "before_x_um", "before_y_um", "after_x_um", "after_y_um"])
        v = self.verification
        if v is not None:
            before = self.before_errors_um(v)
            for r, b in zip(v.results, before):
                e = r.positioning_error_um
                wr.writerow([r.chip, f"{r.uv_px[0]:.3f}", f"{r.uv_px[1]:.3f}", f"{b[0]:.3f}", f"{b[1]:.3f}",
                             f"{e[0]:.3f}", f"{e[1]:.3f}"])
        return out.getvalue()

    def write_report(self, folder: str | Path, png: bytes | None = None, stem: str | None = None) -> list[Path]:
        """report.json, report.csv (and the plots as PNG) in folder, each written atomically."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        stem = stem or f"recalibration-{self.station.recipe.name}-{time.strftime('%Y%m%d-%H%M%S')}"
        paths = [folder / f"{stem}.json", folder / f"{stem}.csv"]
        write_json_atomic(paths[0], plain_json(self.report()))
        write_atomic(paths[1], self.chips_csv().encode("utf-8"))
        if png is not None:
            paths.append(folder / f"{stem}.png")
            write_atomic(paths[2], png)
        return paths
