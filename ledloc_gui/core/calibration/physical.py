"""The physical model: the homography's space in parameters a person can read.

It mirrors the camera geometry of the station (the same one the simulator renders):
camera rotation R = Rz(alpha)·Ry(beta)·Rx(gamma) relative to the table, a telecentric
lens (u = X_c / s) or an entocentric one (pinhole at working distance D, optical axis
through the localization point), optional radial distortion k1 with r normalised to the
half-diagonal, and a table whose y axis leans by psi and has the scale ky relative to x.

Pixel -> table: mirror, undistort, back-project to the wafer plane, table axes, offset.
"""

from __future__ import annotations

import numpy as np

from .geometry import camera_axes, distort, table_matrix, table_matrix_inv, undistort, wrap_angle
from .models import Model, _base_readable, affine_start


class Physical(Model):
    name = "physical"
    fixed_keys = ("working_distance_um",)

    def __init__(self, mirrored=None, working_distance_um: float | None = None,
                 radial: bool = False, image_size: tuple[int, int] = (1280, 1024)):
        super().__init__(mirrored)
        self.D = float(working_distance_um) if working_distance_um else None
        self.radial = bool(radial)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        W, H = self.image_size
        self.rnorm2 = (W / 2) ** 2 + (H / 2) ** 2
        names = ["alpha", "scale"]
        if self.D:
            names += ["beta", "gamma"]          # first order only through perspective
        names += ["psi", "ky", "tx", "ty"]
        if self.radial:
            names.append("k1")
        self.param_names = tuple(names)
        self.min_points = (len(names) + 1) // 2

    @property
    def telecentric(self) -> bool:
        return self.D is None

    def settings(self):
        return {"mirrored": self.mirrored, "working_distance_um": self.D,
                "radial": self.radial, "image_size": list(self.image_size)}

    def unpack(self, th) -> dict:
        d = dict(zip(self.param_names, th))
        d.setdefault("beta", 0.0)
        d.setdefault("gamma", 0.0)
        d.setdefault("k1", 0.0)
        return d

    def _camera(self, p):
        return camera_axes(p["alpha"], p["beta"], p["gamma"])   # A (2 × 2) and m3

    def predict(self, th, uv):
        p = self.unpack(th)
        q = undistort(self._m(uv), p["k1"], self.rnorm2)
        A, m3 = self._camera(p)
        s = p["scale"]
        Ai = np.array([[A[1, 1], -A[0, 1]], [-A[1, 0], A[0, 0]]]) / (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0])
        d = s * q @ Ai.T
        if self.D:
            d = d / (1 - (d @ m3) / self.D)[:, None]   # = s A⁻¹q / (1 - (s/D) m3ᵀA⁻¹q)
        return d @ table_matrix_inv(p["psi"], p["ky"]).T + np.array([p["tx"], p["ty"]])

    def inverse(self, th, w):
        p = self.unpack(th)
        d = (w - np.array([p["tx"], p["ty"]])) @ table_matrix(p["psi"], p["ky"]).T
        A, m3 = self._camera(p)
        q = d @ A.T / p["scale"]
        if self.D:
            q = q * (self.D / (self.D + d @ m3))[:, None]
        return self._m(distort(q, p["k1"], self.rnorm2))

    def initial(self, uv, w):
        # linear start: the affine fit read as (alpha, s, psi, ky, t), no tilt, no distortion
        a, s, psi, ky, t = affine_start(uv, w, self.mirrored)
        start = {"alpha": a, "scale": s, "beta": 0.0, "gamma": 0.0, "psi": psi, "ky": ky,
                 "tx": t[0], "ty": t[1], "k1": 0.0}
        return np.array([start[n] for n in self.param_names])

    def typical(self, th):
        typ = {"alpha": 1e-2, "scale": abs(th[1]), "beta": 1e-2, "gamma": 1e-2, "psi": 1e-2,
               "ky": 1.0, "tx": 100.0, "ty": 100.0, "k1": 1e-3}
        return np.array([typ[n] for n in self.param_names])

    def readable(self, th):
        p = self.unpack(th)
        more = {"nonorthogonality_deg": float(np.degrees(p["psi"])), "y_scale_ratio": float(p["ky"])}
        if self.radial:
            more["k1"] = float(p["k1"])
        d = _base_readable(wrap_angle(p["alpha"]), p["scale"], p["tx"], p["ty"], self.mirrored, **more)
        if self.D:
            d["beta_deg"] = float(np.degrees(p["beta"]))
            d["gamma_deg"] = float(np.degrees(p["gamma"]))
        d["telecentric"] = self.telecentric
        if self.D:
            d["working_distance_um"] = self.D
        return d
