"""The model family by name, and the calibrated map a station uses."""

from __future__ import annotations

import numpy as np

from .models import Affine, CalibrationError, Common, Homography, Model, Similarity
from .paper import Paper
from .physical import Physical

from ..model_names import MODEL_NAMES  # noqa: F401  (one list of names for the package and the commands)


def make_model(name: str, *, scale_um_per_px=None, systematic_error_um=None,
               working_distance_um=None, radial=False, image_size=(1280, 1024),
               mirrored=None) -> Model:
    """A fresh model with its fixed settings (`auto` is a choice among these, see fit)."""
    if name == "common":
        if scale_um_per_px is None:
            raise CalibrationError("the common model needs the nominal scale (scale_um_per_px)")
        return Common(scale_um_per_px, mirrored=mirrored)
    if name == "paper":
        if scale_um_per_px is None:
            raise CalibrationError("the paper's method needs the nominal scale (scale_um_per_px)")
        return Paper(scale_um_per_px, systematic_error_um)
    if name == "similarity":
        return Similarity(mirrored=mirrored)
    if name == "affine":
        return Affine(mirrored=mirrored)
    if name == "homography":
        return Homography(mirrored=mirrored, working_distance_um=working_distance_um)
    if name == "physical":
        return Physical(mirrored=mirrored, working_distance_um=working_distance_um,
                        radial=radial, image_size=image_size)
    raise CalibrationError(f"unknown model {name!r}; choose one of: {', '.join(MODEL_NAMES)}")


def model_from_settings(name: str, settings: dict) -> Model:
    st = dict(settings)
    if name == "physical" and "image_size" in st:
        st["image_size"] = tuple(st["image_size"])
    mirrored = st.pop("mirrored", None)
    m = make_model(name, **st)
    if name != "paper":
        m.mirrored = mirrored
    return m


class CalibrationMap:
    """A fitted calibration: pixel offset from the localization point <-> table move (µm)."""

    def __init__(self, model: Model, theta):
        self.model = model
        self.theta = np.asarray(theta, float).copy()

    @property
    def name(self) -> str:
        return self.model.name

    def pixel_to_table(self, uv) -> np.ndarray:
        """(N, 2) or (2,) pixel offsets -> table displacements that centre those chips."""
        a = np.asarray(uv, float)
        out = self.model.predict(self.theta, np.atleast_2d(a))
        return out[0] if a.ndim == 1 else out

    def table_to_pixel(self, w) -> np.ndarray:
        """Inverse: where a point that needs the table move w appears (pixel offset)."""
        a = np.asarray(w, float)
        out = self.model.inverse(self.theta, np.atleast_2d(a))
        return out[0] if a.ndim == 1 else out

    def params(self) -> dict:
        return self.model.readable(self.theta)
