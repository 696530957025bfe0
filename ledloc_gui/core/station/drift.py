"""Drift watch: every fine positioning is a fresh correspondence, so the station keeps
checking its calibration during production and says when to recalibrate, before chips
are misplaced.

Each production move leaves the displacement the profile predicted and the positioning
error seen after the coarse move. Against a calibration that still holds, those errors are noise;
after the camera has turned or the zoom has moved they grow with the distance from the
localization point. A small rotation-and-scale fit of the recent errors tells which.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

MIN_POINTS = 8
MIN_SPREAD_FRACTION = 0.25    # points must reach this fraction of the half-diagonal


@dataclass
class DriftStatus:
    points: int
    alpha_drift_deg: float | None = None
    scale_drift: float | None = None        # relative
    edge_error_um: float | None = None      # what the drift does at the field corner
    edge_error_sigma_um: float | None = None
    recalibrate: bool = False
    message: str = "Not enough production moves yet to judge the calibration."


class DriftWatch:
    def __init__(self, budget_um: float, image_size: tuple[int, int], scale_um_per_px: float, window: int = 40):
        self.budget_um = float(budget_um)
        self.half_diag_px = float(np.hypot(*image_size) / 2)
        self.scale = float(scale_um_per_px)
        self._p: deque = deque(maxlen=window)
        self._e: deque = deque(maxlen=window)

    def reset(self) -> None:
        """After a recalibration the old errors say nothing about the new profile."""
        self._p.clear()
        self._e.clear()

    def add(self, predicted_um, error_um) -> DriftStatus:
        """predicted_um: the displacement the profile gave for the chip; error_um: the
        positioning error of that coarse move (predicted minus needed, the paper's sign). (The fit runs in the profile's own frame, so the
        profile's rotation does not count as drift.)"""
        self._p.append(np.asarray(predicted_um, float).reshape(2))
        self._e.append(np.asarray(error_um, float).reshape(2))
        return self.status()

    def status(self, calibrated: bool = True) -> DriftStatus:
        """calibrated False: the moves were made with the nominal scale, so the same figures say
        how far that is off (there is no calibration to drift)."""
        n = len(self._p)
        if n < MIN_POINTS:
            return DriftStatus(n)
        p = np.array(self._p)
        e = -np.array(self._e)          # what was still needed: the true map minus the profile
        edge = self.half_diag_px * self.scale
        if np.hypot(*p.T).max() < MIN_SPREAD_FRACTION * edge:
            return DriftStatus(n, message="Recent chips are all near the localization point; "
                                          "the calibration cannot be judged from them.")
        # e = [[a, -b], [b, a]] p + t: the true map is the profile turned by b and scaled by 1 + a
        A = np.zeros((2 * n, 4))
        A[0::2] = np.column_stack([p[:, 0], -p[:, 1], np.ones(n), np.zeros(n)])
        A[1::2] = np.column_stack([p[:, 1], p[:, 0], np.zeros(n), np.ones(n)])
        y = e.reshape(-1)
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        r = y - A @ coef
        dof = max(2 * n - 4, 1)
        s2 = float(r @ r / dof)
        cov = s2 * np.linalg.pinv(A.T @ A)
        a, b = coef[0], coef[1]
        edge_err = float(np.hypot(a, b) * edge)
        edge_sig = float(np.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)) * edge)
        # warn when the drift alone spends half the budget at the corner, and is surely real
        drifting = edge_err > 0.5 * self.budget_um and edge_err > 3 * edge_sig
        st = DriftStatus(n, float(np.rad2deg(np.arctan2(b, 1 + a))), float(a), edge_err, edge_sig, drifting)
        off = (f"rotation {st.alpha_drift_deg:+.3f}°, scale {st.scale_drift * 1e6:+.0f} ppm, about "
               f"{edge_err:.1f} µm at the field corner (budget {self.budget_um:.1f} µm)")
        held = f"{edge_err:.2f} ± {edge_sig:.2f} µm at the field corner over the last {n} chips"
        if not calibrated:
            st.message = (f"Not calibrated: the nominal scale is off by {off}. Calibrate the station." if drifting
                          else f"Not calibrated, but the nominal scale holds: {held}.")
        elif drifting:
            st.message = f"The calibration has drifted: {off}. Recalibrate before chips are misplaced."
        else:
            st.message = f"Calibration holds: drift {held} (budget {self.budget_um:.1f} µm)."
        return st


def where_to_recalibrate(st: DriftStatus, budget_um: float | None = None) -> tuple[str, str]:
    """The wizard step a drift calls for, and why in plain words: a changed scale means the
    zoom or focus moved (refocus and measure again); a turn alone leaves the budget valid.

    With the budget known, the scale counts as changed when its part of the drift alone moves
    the field corner by more than half the budget, however much the camera turned as well (a
    re-zoomed lens after a wafer swap usually comes with a turn); without it, whichever of the
    two moves the corner more decides."""
    rot = abs(np.deg2rad(st.alpha_drift_deg or 0.0))
    scale = abs(st.scale_drift or 0.0)
    if budget_um is not None and st.edge_error_um is not None and (rot or scale):
        # the corner moves by r·√(s² + θ²): the scale's share of it
        zoomed = st.edge_error_um * scale / np.hypot(scale, rot) > 0.5 * budget_um
    else:
        zoomed = scale > rot
    if zoomed:
        return "focus", (f"The scale has changed by {(st.scale_drift or 0) * 1e6:+.0f} ppm since the last calibration: "
                         "the zoom or the focus has moved. Check the focus first, then measure and calibrate again.")
    return "collect", (f"The camera has turned by {st.alpha_drift_deg or 0:+.3f}° since the last calibration. "
                       "The error budget measured before still holds, so the wizard starts by collecting chips.")
