"""What the operator asks of the station from the window: centre a chip, run S-order
positioning. Each runs as a Job; the live view pauses its own grabbing meanwhile so the job
has the camera (and its region of interest) to itself."""

from __future__ import annotations

import time

import numpy as np
from PySide6 import QtCore

from ..core.recipe_store import RecipeStore
from .jobs import Job


MAX_SWAPS = 100     # swaps a settings file may ask a simulated station to replay


def swaps_made(value) -> list[str]:
    """The wafer swaps a settings file records for a simulated station: each one's chip type
    ("" for the same chips). An older file kept the count alone; anything else (a damaged
    entry, an unknown chip, a count beyond MAX_SWAPS) is no swaps."""
    from ..hardware.sim.wafer import CHIP_TYPES

    if isinstance(value, int) and not isinstance(value, bool):
        return [""] * value if 0 <= value <= MAX_SWAPS else []
    if isinstance(value, list) and len(value) <= MAX_SWAPS and all(c == "" or c in CHIP_TYPES for c in value):
        return list(value)
    return []


class StationActions(QtCore.QObject):
    def __init__(self, window):
        super().__init__(window)
        self.w = window
        self.job: Job | None = None
        self._active = False
        self.last_centring = None
        self.runs: list = []            # S-order runs, newest last
        self._stamps: list[str] = []    # ... when each was made, and on what calibration

    @property
    def busy(self) -> bool:
        """From the start of a job until its end has been handled here (its thread may take a
        moment longer to finish, but it does nothing more)."""
        return self._active

    def _start(self, name: str, fn, done) -> bool:
        return self.run_job(name, fn, done) is not None

    def run_job(self, name: str, fn, done, failed=None, cancelled=None, progress=None) -> Job | None:
        """Run fn(progress, cancel) as the window's one job (STOP cancels it); None if refused.
        failed/cancelled/progress default to the window's messages and progress bar."""
        if self.busy:
            self.w.report(f"{self.job.name} is still running; wait for it or press STOP.")
            return None
        if self.w.station is None:
            self.w.report("The station is not ready (see the messages).")
            return None
        if not self.w.camera_sees_table:
            # the table would move and the picture would not: every correction would be wrong
            self.w.report(f"{name} needs the live camera: a recorded image does not follow the table. "
                          "File → Back to the live camera returns to it.")
            return None
        mixed = self.w.half_simulated()
        if mixed:                  # the table would move by what a picture of another table shows
            self.w.report(f"{name} is refused. {mixed}")
            return None
        self.w.grabber.pause()
        job = Job(name, fn, self)
        job.progress.connect(self.w.show_progress)
        if progress is not None:
            job.progressed.connect(progress)
        # the window's own messages are written before the job counts as over (whoever waits for
        # the end finds them); then the window hears that it is over, so whoever is told next may
        # start another
        if failed is None:
            job.failed.connect(self.w.report)
        if cancelled is None:
            job.cancelled.connect(self._report_cancel)
        for sig in (job.finished, job.failed, job.cancelled):
            sig.connect(self._ended)
        job.finished.connect(done)
        if failed is not None:
            job.failed.connect(failed)
        if cancelled is not None:
            job.cancelled.connect(cancelled)
        self.job = job
        self._active = True
        self.w.stage_panel.set_job(name)
        self.w.cancel_action.setEnabled(True)
        self.w.show_progress(name, 0.0)
        job.start()
        return job

    def _report_cancel(self) -> None:
        self.w.report(f"{self.job.name} cancelled; the table was stopped.")

    def _ended(self, *_):
        self._active = False
        if self.w.station is not None:
            for m in self.w.station.take_problems():    # e.g. a results store that could not be written
                self.w.report(m)
        self.w.stage_panel.set_job(None)
        self.w.cancel_action.setEnabled(False)
        self.w.show_progress("", 1.0)
        # the results are painted first: a resumed camera and live detection compete for the
        # interpreter, and every Qt call of the GUI thread would wait for it
        QtCore.QTimer.singleShot(30, self._resume_camera)

    def _resume_camera(self) -> None:
        # a job started within those 30 ms (the wizard's next step, say) has the camera now
        if not self._active:
            self.w.grabber.resume()

    def cancel(self) -> None:
        if self.busy:
            self.job.cancel()

    def shutdown(self, timeout_s: float = 1.5) -> bool:
        if self.job is None:
            return True
        self.job.cancel()
        return self.job.join(timeout_s)

    # ---- actions --------------------------------------------------------------------------------
    def centre_at(self, x: float, y: float, origin_um=None) -> bool:
        """Centre the chip at image pixel (x, y) of a frame taken with the table at origin_um
        (default: where it is now): coarse move plus fine positioning."""
        st = self.w.station
        if st is None:
            self.w.report("The station is not ready (see the messages): no chip can be centred.")
            return False
        uv = np.array([x, y]) - st.ctx.point
        return self._start("Centring", lambda progress, cancel: st.positioner().centre(uv, "selected", cancel,
                                                                                        origin_um=origin_um),
                           self._centred)

    def _centred(self, r) -> None:
        self.last_centring = r
        e = r.positioning_error_um
        st = self.w.station
        verdict = "centred" if r.success else "NOT centred"
        why = "" if r.success else f" The tolerance is {st.settings.tolerance_um:g} µm: {st.shortfall()}."
        self.w.report(f"Chip {verdict}: error after the coarse move ({e[0]:+.2f}, {e[1]:+.2f}) µm, "
                      f"{r.corrections} correction(s), final residual {r.final_residual_um:.2f} µm, "
                      f"{1000 * r.timings.total_s:.0f} ms.{why}")
        self.w.update_station_status()

    def s_order_run(self, k: int = 5, far: bool = False) -> bool:
        """k x k chips spread over the field, or (far) the k x k farthest from the localization point."""
        st = self.w.station
        what = f"{k * k} chips far from the localization point" if far else f"{k} x {k} chips"
        return self._start(f"{'Positioning' if far else 'S-order positioning'} ({what})",
                           lambda progress, cancel: st.position_run(k, progress, cancel, far=far), self._ran)

    def simulate_wafer_swap(self, chip: str | None = None) -> bool:
        """Simulated station only: a new wafer and a re-zoomed lens, as after a real swap, so that
        the drift watch and the recalibration can be tried. The swapped station keeps profiles of
        its own, starting from the one before the swap (as `ledloc station --wafer-swap` does).
        chip: the new wafer's chip type (default: the same as before); another one brings its
        recipe with it, where there is one."""
        w = self.w
        sim = w.devices.station
        if sim is None or w.station is None:
            w.report("A wafer swap can be simulated on the simulated station only.")
            return False
        if self.busy or (w.calibration.wizard is not None and w.calibration.wizard.isVisible()):
            w.report("Finish or stop what is running (and close the calibration wizard) before swapping the wafer.")
            return False
        before = sim.wafer.spec.chip.name
        sim.wafer_swap(chip=chip)
        # the next start resumes this wafer (its profiles are this wafer's, not the first one's),
        # each swap with its chip type
        swaps = w.settings.data["hardware"]["sim_swaps"]
        key = f"{sim.preset_name}/{sim.seed}"
        swaps[key] = swaps_made(swaps.get(key))[:sim.swaps - 1] + [chip or ""]
        w.save_settings()
        now_chip = sim.wafer.spec.chip.name
        recipe = w.station.recipe.name
        if now_chip != before and now_chip in RecipeStore().names():
            recipe = now_chip          # the recipe of the chips now on the table, as an engineer would choose
        w.calibration.use_recipe(recipe)
        now = ("The profile from before the swap is still in use: an S-order run (Ctrl+R) shows how far it is "
               "now off." if w.station.calibrated else "The station is not calibrated: the calibration wizard "
               "(Ctrl+K) makes its first profile.")
        w.report(f"Simulated wafer swap {sim.swaps}: a new wafer is on the table and the lens was re-zoomed, so "
                 f"the camera turned and its scale changed a little. {now}")
        return True

    def _ran(self, run) -> None:
        self.runs.append(run)
        st = self.w.station
        self._stamps.append(f"{time.strftime('%H:%M')}, {st.recipe.name}, "
                            + ("calibrated" if st.calibrated else "uncalibrated")
                            + (", far chips" if run.far else ""))
        before = self.runs[-2] if len(self.runs) > 1 else run
        after = run if len(self.runs) > 1 else None
        plots = self.w.errors
        names = plots.title_runs(self._stamps[-1], self._stamps[-2] if after is not None else None)
        w, h = self.w.devices.camera.sensor_size
        pt = st.ctx.point
        plots.set_runs(before.uv_px + pt, before.errors_um,
                       None if after is None else after.uv_px + pt,
                       None if after is None else after.errors_um,
                       field_px=float(w), budget_um=st.systematic_error_um, field_size=(w, h),
                       budget_measured=st.budget_measured, names=names)
        self.w.show_error_plots()
        self.w.report(f"{'Run of the chips far from the localization point' if run.far else 'S-order run'}: max error {run.max_error_um:.2f} µm, RMS {run.rms_error_um:.2f} µm "
                      f"over {len(run.results)} chips after the coarse move; "
                      f"{run.centring_line(self.w.station.settings.tolerance_um, self.w.station.shortfall())}.")
        self.w.update_station_status()
