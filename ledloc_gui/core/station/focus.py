"""The focus and lighting check: what the camera's picture is worth for localization.

Read from a live detection of the full frame: the edge blur (focus; smaller is sharper),
the chips' contrast over the background, the image noise, the share of saturated pixels,
and what these give as the best repeatability the detector can reach (the Cramér–Rao
bound of DESIGN.md section 4) in px and µm. The operator tunes focus and lighting against it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..detection import DetectionResult, crb_centre

SHARP_BLUR_PX = 1.2        # edge blur σ up to which the picture is in focus
SOFT_BLUR_PX = 2.0         # beyond this the lens is clearly out of focus
MIN_CNR = 20.0             # contrast over noise below which the lighting is too dim or too flat
MAX_SATURATED = 0.001      # share of pixels at full scale above which the lighting is too bright


@dataclass
class FocusReading:
    chips: int
    blur_px: float
    contrast: float            # grey levels, chip minus background (median over chips)
    noise: float               # grey levels
    saturated: float           # share of pixels at the top of the scale
    limit_px: float            # best centre repeatability these give, px per axis
    limit_um: float | None
    advice: list[str] = field(default_factory=list)

    @property
    def cnr(self) -> float:
        return self.contrast / self.noise if self.noise > 0 else float("nan")

    @property
    def good(self) -> bool:
        return not self.advice

    def lines(self) -> list[str]:
        if not self.chips:           # no edges to read: blur, contrast and the limit are unknown
            return [f"Saturated pixels: {100 * self.saturated:.2f} %", "Chips seen: 0"]
        um = f" = {self.limit_um:.3f} µm" if self.limit_um is not None else ""
        return [f"Focus (edge blur): {self.blur_px:.2f} px — smaller is sharper",
                f"Contrast: {self.contrast:.0f} grey levels over noise {self.noise:.2f} (ratio {self.cnr:.0f})",
                f"Saturated pixels: {100 * self.saturated:.2f} %",
                f"Best repeatability these allow: {self.limit_px:.4f} px{um} per axis",
                f"Chips seen: {self.chips}"]


def focus_reading(det: DetectionResult, image: np.ndarray, scale_um_per_px: float | None = None) -> FocusReading:
    full = 65535 if image.dtype == np.uint16 else 255
    saturated = float(np.count_nonzero(image >= full)) / max(image.size, 1)
    ok = np.flatnonzero(det.whole)
    contrast = float(np.nanmedian(det.contrast[ok])) if len(ok) else float("nan")
    blur, noise = float(det.blur_px), float(det.noise_sigma)
    advice = []
    too_bright = saturated > MAX_SATURATED
    if too_bright:
        advice.append(f"Less light or exposure: {100 * saturated:.1f} % of the pixels are saturated, "
                      "which flattens the chip tops and biases their edges.")
    # chips of another size than the recipe's are misshapen to the detector and never used:
    # no focus or light mends that, the recipe does
    for warning in det.warnings:
        if "chip size" in warning:
            advice.append(f"The chips do not match the recipe: {warning}. Go Back and choose the recipe of "
                          "this wafer, or correct its chip size.")
    if not len(ok):
        advice.append("No whole chip is in view: move the table over the wafer, or check the lighting.")
        return FocusReading(0, blur, contrast, noise, saturated, float("nan"), None, advice)
    w = float(np.nanmedian(det.width[ok]))
    h = float(np.nanmedian(det.height[ok]))
    bits = 8 if image.dtype == np.uint8 else None
    limit = float(np.mean(crb_centre(w, h, contrast, noise, blur if np.isfinite(blur) else 1.0, bits=bits)))
    if np.isfinite(blur) and blur > SHARP_BLUR_PX:
        advice.append(f"Refocus: the edges are {blur:.1f} px wide (sharp is {SHARP_BLUR_PX:g} px or less)."
                      + (" The picture is clearly out of focus." if blur > SOFT_BLUR_PX else ""))
    if not too_bright and noise > 0 and contrast / noise < MIN_CNR:
        advice.append(f"More light or exposure: contrast over noise is {contrast / noise:.0f} "
                      f"(at least {MIN_CNR:g} wanted).")
    return FocusReading(len(ok), blur, contrast, noise, saturated, limit,
                        limit * scale_um_per_px if scale_um_per_px else None, advice)
