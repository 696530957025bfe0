"""Calibration: the map from a chip's pixel offset (u, v) to the table displacement (x, y) µm
that brings it onto the localization point (DESIGN.md sections 2 and 3).

    res = fit(uv, w, "physical", working_distance_um=50_000)
    res.map.pixel_to_table(uv) / res.map.table_to_pixel(w)
    save_profile(path, res); load_profile(path) -> CalibrationMap

The names load on first use, so a command that only needs MODEL_NAMES does not pay for scipy.
"""

from importlib import import_module

MODEL_NAMES = ("common", "paper", "similarity", "affine", "homography", "physical", "auto")

_WHERE = {
    "CalibrationMap": ".family", "make_model": ".family",
    "CalibrationResult": ".fit", "check_pairs": ".fit", "fit": ".fit",
    "CalibrationError": ".models",
    "DEFAULT_SYSTEMATIC_ERROR_UM": ".paper",
    "load_profile": ".profile", "profile_dict": ".profile", "save_profile": ".profile",
    "result_dict": ".report",
    "alpha_bound_rigid_deg": ".bounds", "parameter_bounds": ".bounds", "prediction_floor_um": ".bounds",
}

__all__ = ["MODEL_NAMES", *_WHERE]


def __getattr__(name: str):
    try:
        mod = _WHERE[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    value = getattr(import_module(mod, __name__), name)
    globals()[name] = value
    return value
