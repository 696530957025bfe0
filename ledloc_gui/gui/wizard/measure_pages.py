"""The error analysis pages: image repeatability, then table repeatability and the budget."""

from __future__ import annotations

import numpy as np

from ...core.station.analysis import K_SIGMA
from .work_page import WorkPage


class ImagePage(WorkPage):
    stage = "image"
    start_text = "Take the still frames"
    again_text = "Take them again"

    def __init__(self, wizard):
        super().__init__(wizard, "3. Image repeatability",
                         "The table stands still while the camera takes a series of frames. How far each chip's "
                         "measured centre wanders from frame to frame is the image's own noise: no calibration "
                         "can be better than this.")
        self.frames = self.count_option("Still frames:", wizard.session.frames, " frames", "wizard_frames")

    def before_start(self) -> None:
        self.session.frames = self.kept_count("wizard_frames", self.frames.value())

    def work(self, progress, cancel):
        return self.session.measure_image(progress, cancel)

    def show_result(self) -> None:
        img = self.session.image
        if img is None:
            self.result_label.setText("")
            return
        r = img.result
        spread = np.hypot(r.std_x, r.std_y) if len(r.x) else np.zeros(0)
        worst = float(spread.max()) if spread.size else float("nan")
        self.result_label.setText(
            f"<b>Spread of a chip's centre: σ = {img.sigma_px:.4f} px = {img.sigma_um:.3f} µm per axis</b><br>"
            f"over {len(r.x)} chips seen in every frame; the worst chip {worst:.4f} px "
            f"({worst * img.scale_um_per_px:.3f} µm).<br>"
            f"In the error budget it counts ±{K_SIGMA:g}σ, for the frame before a move and the frames after it.")


class TablePage(WorkPage):
    stage = "table"
    start_text = "Measure the table"
    again_text = "Measure again"

    def __init__(self, wizard):
        super().__init__(wizard, "4. Table repeatability and the error budget",
                         "The table centres a chip, then moves out 5 mm and back again and again; the camera "
                         "sees where the chip comes back to. Together with the image noise and the table's stated "
                         "accuracy this gives the error budget (the systematic error): a calibration is good when "
                         "its positioning errors stay inside it.")
        self.returns = self.count_option("Out-and-back moves:", wizard.session.returns, " returns",
                                         "wizard_returns")

    def before_start(self) -> None:
        self.session.returns = self.kept_count("wizard_returns", self.returns.value())

    def work(self, progress, cancel):
        return self.session.measure_table(progress, cancel)

    def show_result(self) -> None:
        s = self.session
        if s.budget is None:
            self.result_label.setText("" if s.image is not None else
                                      "Without an image repeatability measurement the table's figure includes "
                                      "the image noise.")
            return
        t, b = s.table, s.budget
        d = b.as_dict()
        self.result_label.setText(
            f"Table: σ = {t.sigma_um:.3f} µm after the image noise is taken out (seen {t.measured_sigma_um:.3f} µm, "
            f"range {t.range_um:.2f} µm over {len(t.offsets_um)} returns).<br><br>"
            f"<b>Error budget = {d['systematic_error_um']:.2f} µm</b><br>"
            f"&nbsp;&nbsp;image ±{K_SIGMA:g}σ {d['image_um']:.2f} µm (seen once before the move and over "
            f"{d['frames_after']} frames after it)<br>"
            f"&nbsp;&nbsp;+ table ±{K_SIGMA:g}σ {d['table_um']:.2f} µm (its random error at both ends of a move)<br>"
            f"&nbsp;&nbsp;+ table accuracy (data sheet) {d['table_accuracy_um']:.2f} µm")
