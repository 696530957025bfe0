"""The calibration models: each maps a pixel offset (u, v) from the localization point to
the table displacement w = (x, y) µm that centres the chip, and back.

A model holds its fixed settings (nominal scale, lens, mirrored axes); the fitted vector
theta is kept apart so that a profile is just (name, settings, theta). Angles are radians
inside theta and degrees in `readable`.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from .geometry import MIRROR, decompose_linear, rot2, table_matrix_inv, wrap_angle


class CalibrationError(ValueError):
    """The correspondences cannot give this calibration (too few, degenerate, bad values)."""


class Model:
    name = "model"
    param_names: tuple[str, ...] = ()
    min_points = 3                # two points are always collinear
    closed_form = False          # True: `estimate` with the plain loss is the exact optimum
    robust_ok = True             # the paper's method is kept faithful: no robust step
    fixed_keys: tuple[str, ...] = ()   # readable values that are settings, not estimates

    def __init__(self, mirrored: bool | None = None):
        self.mirrored = mirrored

    # -- settings -------------------------------------------------------------------
    def settings(self) -> dict:
        return {"mirrored": self.mirrored}

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    def prepare(self, uv: np.ndarray, w: np.ndarray) -> None:
        """Fix the discrete settings from the data (mirrored axes)."""
        if self.mirrored is None:
            self.mirrored = _mirrored(uv, w)

    def _m(self, uv: np.ndarray) -> np.ndarray:
        return uv @ MIRROR if self.mirrored else uv

    # -- the map ----------------------------------------------------------------------
    def predict(self, theta: np.ndarray, uv: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def inverse(self, theta: np.ndarray, w: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def readable(self, theta: np.ndarray) -> dict:
        raise NotImplementedError

    def typical(self, theta: np.ndarray) -> np.ndarray:
        """Magnitudes for finite-difference steps."""
        return np.maximum(np.abs(theta), 1e-3)

    def extra(self, uv, w, theta) -> dict:
        """Diagnostics a model reports beyond its parameters."""
        return {}

    # -- fitting ----------------------------------------------------------------------
    def initial(self, uv: np.ndarray, w: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def estimate(self, uv, w, theta0=None, loss="linear", f_scale=1.0) -> np.ndarray:
        if self.closed_form and loss == "linear":
            return self.initial(uv, w)
        th0 = self.initial(uv, w) if theta0 is None else np.asarray(theta0, float)
        return refine(self, uv, w, th0, loss=loss, f_scale=f_scale)


def refine(model: Model, uv, w, theta0, loss="linear", f_scale=1.0) -> np.ndarray:
    """Least squares in table space (the noise is the table's), robust loss on request."""
    def fun(th):
        return (w - model.predict(th, uv)).ravel()

    def analytic(th):
        return -model.jacobian(th, uv)

    jac = analytic if hasattr(model, "jacobian") else "2-point"

    method = "lm" if loss == "linear" and 2 * len(uv) >= len(theta0) else "trf"
    res = least_squares(fun, theta0, jac=jac, method=method, loss=loss, f_scale=f_scale,
                        x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
    return res.x


def affine_start(uv: np.ndarray, w: np.ndarray, mirrored: bool):
    """Linear least-squares affine fit read as (alpha, s, psi, ky, t): a start for the richer models."""
    X = np.c_[uv, np.ones(len(uv))]
    sol, *_ = np.linalg.lstsq(X, w, rcond=None)
    A, t = sol[:2].T, sol[2]
    a, s, psi, ky = decompose_linear(A @ MIRROR if mirrored else A)
    return a, s, psi, ky, t


FAR_FROM_THE_REST = 10.0   # a point this many times the median distance from the median is no part of the field


def _mirrored(uv: np.ndarray, w: np.ndarray) -> bool:
    """Mirrored axes show as a negative determinant of the cross-covariance. Points far outside
    the field the others span (a row typed in mm: a metre off) are left out of it, since one
    of them alone would set the sign; on an ordinary table none is, and all count."""
    keep = np.ones(len(uv), bool)
    for a in (uv, w):
        d = np.linalg.norm(a - np.median(a, 0), axis=1)
        keep &= d <= FAR_FROM_THE_REST * max(float(np.median(d)), 1e-300)
    if keep.sum() < 3:
        keep[:] = True
    u, v = uv[keep], w[keep]
    C = (v - v.mean(0)).T @ (u - u.mean(0))
    return bool(np.linalg.det(C) < 0)


def _procrustes_angle(p: np.ndarray, w: np.ndarray) -> float:
    """Rotation that best takes the centred p onto the centred w."""
    pc, wc = p - p.mean(0), w - w.mean(0)
    cross = np.sum(pc[:, 0] * wc[:, 1] - pc[:, 1] * wc[:, 0])
    dot = np.sum(pc * wc)
    return float(np.arctan2(cross, dot))


def _base_readable(alpha, scale, tx, ty, mirrored, **more) -> dict:
    d = {"alpha_deg": float(np.degrees(alpha)), "beta_deg": None, "gamma_deg": None,
         "scale_um_per_px": float(scale)}
    d.update(more)
    d.update({"tx_um": float(tx), "ty_um": float(ty), "mirrored": bool(mirrored)})
    return d


class Common(Model):
    """The paper's section 4.1: a rigid R, t with the nominal scale s."""

    name = "common"
    param_names = ("alpha", "tx", "ty")
    min_points = 3                # two points are always collinear
    closed_form = True
    fixed_keys = ("scale_um_per_px",)

    def __init__(self, scale_um_per_px: float, mirrored: bool | None = None):
        super().__init__(mirrored)
        if not (scale_um_per_px and np.isfinite(scale_um_per_px) and scale_um_per_px > 0):
            raise CalibrationError("the common model needs a positive nominal scale (µm/px)")
        self.s = float(scale_um_per_px)

    def settings(self):
        return {"scale_um_per_px": self.s, "mirrored": self.mirrored}

    def predict(self, th, uv):
        return self.s * self._m(uv) @ rot2(th[0]).T + th[1:3]

    def inverse(self, th, w):
        return self._m((w - th[1:3]) @ rot2(th[0]) / self.s)

    def initial(self, uv, w):
        p = self.s * self._m(uv)
        a = _procrustes_angle(p, w)
        t = w.mean(0) - p.mean(0) @ rot2(a).T
        return np.array([a, t[0], t[1]])

    def typical(self, th):
        return np.array([1e-2, 100.0, 100.0])

    def readable(self, th):
        return _base_readable(wrap_angle(th[0]), self.s, th[1], th[2], self.mirrored)


class Similarity(Model):
    """Rotation alpha and scale s from the first-order terms, plus a translation."""

    name = "similarity"
    param_names = ("alpha", "scale", "tx", "ty")
    min_points = 3                # two points are always collinear
    closed_form = True

    def predict(self, th, uv):
        return th[1] * self._m(uv) @ rot2(th[0]).T + th[2:4]

    def inverse(self, th, w):
        return self._m((w - th[2:4]) @ rot2(th[0]) / th[1])

    def initial(self, uv, w):
        m = self._m(uv)
        mc, wc = m - m.mean(0), w - w.mean(0)
        a = _procrustes_angle(m, w)
        s = np.sum(wc * (mc @ rot2(a).T)) / np.sum(mc ** 2)
        if s < 0:                                   # half-turn: keep s positive
            a, s = a + np.pi, -s
        t = w.mean(0) - s * m.mean(0) @ rot2(a).T
        return np.array([wrap_angle(a), s, t[0], t[1]])

    def typical(self, th):
        return np.array([1e-2, abs(th[1]), 100.0, 100.0])

    def readable(self, th):
        return _base_readable(wrap_angle(th[0]), th[1], th[2], th[3], self.mirrored)


class Affine(Model):
    """Adds table-axis non-orthogonality psi and the y-axis scale ratio ky:
    w = N⁻¹(psi, ky) · s · R(alpha) · (u, v) + t."""

    name = "affine"
    param_names = ("alpha", "scale", "psi", "ky", "tx", "ty")
    min_points = 3
    closed_form = True

    def matrix(self, th) -> np.ndarray:
        B = table_matrix_inv(th[2], th[3]) @ (th[1] * rot2(th[0]))
        return B @ MIRROR if self.mirrored else B

    def predict(self, th, uv):
        return uv @ self.matrix(th).T + th[4:6]

    def inverse(self, th, w):
        return np.linalg.solve(self.matrix(th), (w - th[4:6]).T).T

    def initial(self, uv, w):
        a, s, psi, ky, t = affine_start(uv, w, self.mirrored)
        return np.array([a, s, psi, ky, t[0], t[1]])

    def typical(self, th):
        return np.array([1e-2, abs(th[1]), 1e-2, 1.0, 100.0, 100.0])

    def readable(self, th):
        return _base_readable(wrap_angle(th[0]), th[1], th[4], th[5], self.mirrored,
                              nonorthogonality_deg=float(np.degrees(th[2])),
                              y_scale_ratio=float(th[3]))


def _normalise(x: np.ndarray) -> np.ndarray:
    """Hartley normalisation: centroid to 0, mean distance √2."""
    c = x.mean(0)
    d = np.mean(np.linalg.norm(x - c, axis=1)) or 1.0
    k = np.sqrt(2) / d
    return np.array([[k, 0, -k * c[0]], [0, k, -k * c[1]], [0, 0, 1]])


class Homography(Model):
    """Plane to plane under a pinhole camera: w = H(u, v), 8 parameters (h33 = 1)."""

    name = "homography"
    param_names = tuple(f"h{i}{j}" for i in range(1, 4) for j in range(1, 4))[:8]
    min_points = 4

    def __init__(self, mirrored=None, working_distance_um: float | None = None):
        super().__init__(mirrored)
        self.D = float(working_distance_um) if working_distance_um else None

    def settings(self):
        return {"mirrored": self.mirrored, "working_distance_um": self.D}

    @staticmethod
    def H(th) -> np.ndarray:
        return np.append(th, 1.0).reshape(3, 3)

    @staticmethod
    def _apply(H, x):
        q = x @ H[:, :2].T + H[:, 2]
        return q[:, :2] / q[:, 2:3]

    def predict(self, th, uv):
        return self._apply(self.H(th), uv)

    def jacobian(self, th, uv):
        """Analytic d(w)/d(h), (2N, 8), rows interleaved x, y as in predict(...).ravel()."""
        H = self.H(th)
        x = np.column_stack([uv, np.ones(len(uv))])
        q = x @ H.T
        d = q[:, 2:3]
        w = q[:, :2] / d
        J = np.zeros((len(uv), 2, 8))
        J[:, 0, 0:3] = x / d
        J[:, 1, 3:6] = x / d
        J[:, 0, 6:8] = -w[:, 0:1] * uv / d
        J[:, 1, 6:8] = -w[:, 1:2] * uv / d
        return J.reshape(2 * len(uv), 8)

    def inverse(self, th, w):
        return self._apply(np.linalg.inv(self.H(th)), w)

    def initial(self, uv, w):
        Tu, Tw = _normalise(uv), _normalise(w)
        a = np.c_[uv, np.ones(len(uv))] @ Tu.T
        b = np.c_[w, np.ones(len(w))] @ Tw.T
        z = np.zeros((len(a), 3))
        rows_x = np.c_[a, z, -b[:, 0:1] * a]
        rows_y = np.c_[z, a, -b[:, 1:2] * a]
        _, _, Vt = np.linalg.svd(np.r_[rows_x, rows_y], full_matrices=False)   # U of 2N x 2N is not needed
        Hn = Vt[-1].reshape(3, 3)
        H = np.linalg.inv(Tw) @ Hn @ Tu
        if abs(H[2, 2]) < 1e-300:
            raise CalibrationError("the points do not determine a homography")
        return (H / H[2, 2]).ravel()[:8]

    def typical(self, th):
        t = np.abs(th).copy()
        t[[0, 1, 3, 4]] = np.maximum(t[[0, 1, 3, 4]], 1e-3)
        t[[2, 5]] = np.maximum(t[[2, 5]], 100.0)
        t[[6, 7]] = 1e-6
        return t

    def linear_part(self, th):
        """Local map at the localization point: w ≈ t + L (u, v) and the perspective row g."""
        H = self.H(th)
        t, g = H[:2, 2], H[2, :2]
        return t, H[:2, :2] - np.outer(t, g), g

    def readable(self, th):
        t, L, g = self.linear_part(th)
        B = L @ MIRROR if self.mirrored else L
        a, s, psi, ky = decompose_linear(B)
        gm = MIRROR @ g if self.mirrored else g
        # relative change of scale per mm of image offset along u and v
        more = {"nonorthogonality_deg": float(np.degrees(psi)), "y_scale_ratio": float(ky),
                "keystone_u_ppm_per_mm": float(-gm[0] / s * 1e9),
                "keystone_v_ppm_per_mm": float(-gm[1] / s * 1e9)}
        d = _base_readable(wrap_angle(a), s, t[0], t[1], self.mirrored, **more)
        if self.D:
            b, c = tilts_from_perspective(a, s, gm, self.D)
            d["beta_deg"], d["gamma_deg"] = float(np.degrees(b)), float(np.degrees(c))
        return d


def tilts_from_perspective(alpha, s, g, D):
    """beta, gamma from the perspective row g (per px, unmirrored) of a pixel -> table map.

    For the physical camera, g = -(s/D) m3ᵀ A⁻¹ with A ≈ R(-alpha) and
    m3 = Rz(alpha) (sin beta cos gamma, -sin gamma): so m3 = -(D/s) Aᵀ g."""
    A = rot2(-alpha)
    m3 = -(D / s) * (A.T @ g)
    v = rot2(-alpha) @ m3
    gamma = np.arcsin(np.clip(-v[1], -1, 1))
    beta = np.arcsin(np.clip(v[0] / np.cos(gamma), -1, 1))
    return beta, gamma
