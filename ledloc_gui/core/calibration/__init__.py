"""Calibration: the map from a chip's pixel offset (u, v) to the table displacement (x, y) µm
that brings it onto the localization point (DESIGN.md sections 2 and 3).

    res = fit(uv, w, "physical", working_distance_um=50_000)
    res.map.pixel_to_table(uv) / res.map.table_to_pixel(w)
    save_profile(path, res); load_profile(path) -> CalibrationMap
"""

from .family import MODEL_NAMES, CalibrationMap, make_model
from .fit import CalibrationResult, check_pairs, fit
from .models import CalibrationError
from .paper import DEFAULT_SYSTEMATIC_ERROR_UM
from .profile import load_profile, profile_dict, save_profile
from .report import result_dict
from .bounds import alpha_bound_rigid_deg, parameter_bounds, prediction_floor_um

__all__ = ["fit", "CalibrationResult", "CalibrationMap", "CalibrationError", "MODEL_NAMES",
           "make_model", "check_pairs", "save_profile", "load_profile", "profile_dict",
           "result_dict", "DEFAULT_SYSTEMATIC_ERROR_UM", "parameter_bounds", "prediction_floor_um",
           "alpha_bound_rigid_deg"]
