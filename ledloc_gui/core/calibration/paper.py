"""The paper's improved calibration (its section 4.2), kept faithful for comparison.

Step 1, alpha from the second-order term (eqs. 8-11): with p = s·(u, v) and the
positioning error e = p - w, X = |p|², Y = p·e, k_alpha = ΣXY / ΣX², cos alpha = 1 - k_alpha.
That term has no sign, so the sign is taken from the first-order term Σ(p_y e_x - p_x e_y)
(DESIGN.md section 3). Step 2: compensate alpha, compare the largest remaining error with
the systematic error, and only if it exceeds it solve beta and gamma from eqs. (12)-(14)
on the compensated data: k_beta = Σp_x e_x / Σp_x², cos beta = 1 / (1 - k_beta), and the
same in y with eq. (5) read as w_y = p_y / cos gamma.

The resulting map is w = diag(1/cos beta, 1/cos gamma) · R(alpha) · s·(u, v): no offset, no
fitted scale. It cannot see the sign of beta or gamma, and any error of the nominal scale
lands in alpha, beta and gamma alike; `extra` reports what it saw.
"""

from __future__ import annotations

import numpy as np

from .geometry import rot2
from .models import CalibrationError, Model, _mirrored

DEFAULT_SYSTEMATIC_ERROR_UM = 6.0     # the paper's figure, only until the station measures it


def _k_alpha(p, e):
    X = np.einsum("ij,ij->i", p, p)
    Y = np.einsum("ij,ij->i", p, e)
    return float(np.sum(X * Y) / np.sum(X * X))


def _alpha_from(p, e):
    k = _k_alpha(p, e)
    first = float(np.sum(p[:, 1] * e[:, 0] - p[:, 0] * e[:, 1]))
    cos_a = np.clip(1.0 - k, -1.0, 1.0)     # |cos| > 1 has no angle: clip, and say so in extra
    a = float(np.arccos(cos_a))
    return (a if first >= 0 else -a), k


def _tilt_from(px, ex):
    """k = Σp e / Σp², cos = 1/(1-k). A k > 0 (table moved less than nominal) has no tilt."""
    k = float(np.sum(px * ex) / np.sum(px * px))
    if k >= 0:
        return 0.0, k
    return float(np.arccos(1.0 / (1.0 - k))), k


class Paper(Model):
    name = "paper"
    param_names = ("alpha", "beta", "gamma")
    min_points = 3                # two points are always collinear
    closed_form = True
    robust_ok = False
    fixed_keys = ("scale_um_per_px", "systematic_error_um")

    def __init__(self, scale_um_per_px: float, systematic_error_um: float | None = None,
                 mirrored=None):
        super().__init__(False)
        if not (scale_um_per_px and np.isfinite(scale_um_per_px) and scale_um_per_px > 0):
            raise CalibrationError("the paper's method needs a positive nominal scale (µm/px)")
        self.s = float(scale_um_per_px)
        self.E = float(DEFAULT_SYSTEMATIC_ERROR_UM if systematic_error_um is None else systematic_error_um)

    def settings(self):
        return {"scale_um_per_px": self.s, "systematic_error_um": self.E}

    def prepare(self, uv, w):
        self.mirrored = False            # the paper has no notion of mirrored axes

    def _steps(self, uv, w):
        p = self.s * uv
        alpha, k_a = _alpha_from(p, p - w)
        pc = p @ rot2(alpha).T           # alpha-compensated nominal move
        ec = pc - w
        worst = float(np.max(np.abs(ec)))
        solve_tilts = worst > self.E
        beta = gamma = 0.0
        k_b = k_g = None
        if solve_tilts:
            beta, k_b = _tilt_from(pc[:, 0], ec[:, 0])
            gamma, k_g = _tilt_from(pc[:, 1], ec[:, 1])
        return {"alpha": alpha, "beta": beta, "gamma": gamma, "k_alpha": k_a, "k_beta": k_b,
                "k_gamma": k_g, "worst": worst, "solved": solve_tilts,
                "first": float(np.arcsin(np.clip(np.sum(p[:, 1] * (p - w)[:, 0] - p[:, 0] * (p - w)[:, 1])
                                                 / np.sum(p * p), -1, 1)))}

    def initial(self, uv, w):
        st = self._steps(uv, w)
        return np.array([st["alpha"], st["beta"], st["gamma"]])

    def _matrix(self, th):
        return np.diag([1 / np.cos(th[1]), 1 / np.cos(th[2])]) @ rot2(th[0]) * self.s

    def predict(self, th, uv):
        return uv @ self._matrix(th).T

    def inverse(self, th, w):
        return np.linalg.solve(self._matrix(th), w.T).T

    def typical(self, th):
        return np.array([1e-2, 1e-2, 1e-2])

    def readable(self, th):
        return {"alpha_deg": float(np.degrees(th[0])), "beta_deg": float(np.degrees(th[1])),
                "gamma_deg": float(np.degrees(th[2])), "scale_um_per_px": self.s,
                "systematic_error_um": self.E}

    def extra(self, uv, w, th):
        st = self._steps(uv, w)
        return {"k_alpha": st["k_alpha"], "k_beta": st["k_beta"], "k_gamma": st["k_gamma"],
                "cos_alpha_out_of_range": not (0.0 <= st["k_alpha"] <= 2.0),
                "error_after_alpha_um": st["worst"], "tilts_solved": st["solved"],
                "alpha_first_order_deg": float(np.degrees(st["first"])),
                "axes_look_mirrored": _mirrored(uv, w)}
