"""Calibration profiles: versioned JSON that loads back to the same map, written atomically."""

from __future__ import annotations

import datetime as _dt
import json
import os

import numpy as np

from ..files import plain_json, write_json_atomic
from .family import CalibrationMap, model_from_settings
from .models import CalibrationError

FORMAT = "ledloc-calibration-profile"
VERSION = 1


def profile_dict(result_or_map, note: str = "") -> dict:
    """The profile of a fit (CalibrationResult) or of a bare CalibrationMap."""
    cmap = getattr(result_or_map, "map", result_or_map)
    d = {"format": FORMAT, "version": VERSION, "model": cmap.name,
         "settings": plain_json(cmap.model.settings()),
         "theta": [float(x) for x in cmap.theta],     # repr-exact floats: the same map on load
         "param_names": list(cmap.model.param_names),
         "params": plain_json(cmap.params()),
         "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
    if cmap is not result_or_map:
        r = result_or_map
        d["stderr"] = plain_json(r.stderr)
        d["fit"] = plain_json({"n_points": r.n_points, "residual_rms_um": r.residual_rms_um,
                           "residual_max_um": r.residual_max_um, "loo_rms_um": r.loo_rms_um,
                           "outliers": r.outliers, "warnings": r.warnings})
    if note:
        d["note"] = note
    return d


def save_profile(path: str | os.PathLike, result_or_map, note: str = "") -> dict:
    d = profile_dict(result_or_map, note)
    write_json_atomic(path, d)
    return d


def map_from_profile(d: dict) -> CalibrationMap:
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise CalibrationError("not a ledloc calibration profile")
    if d.get("version") != VERSION:
        raise CalibrationError(f"calibration profile version {d.get('version')!r} is not supported "
                               f"(this ledloc reads version {VERSION})")
    try:
        model = model_from_settings(d["model"], d["settings"])
        theta = np.array(d["theta"], float)
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"calibration profile is incomplete or damaged: {exc}") from None
    if theta.shape != (model.n_params,):
        raise CalibrationError(f"calibration profile is damaged: {theta.size} parameters where the "
                               f"{model.name} model has {model.n_params}")
    if not np.isfinite(theta).all():
        raise CalibrationError("calibration profile is damaged: a parameter is not a finite number")
    return CalibrationMap(model, theta)


def load_profile(path: str | os.PathLike) -> CalibrationMap:
    try:
        with open(path, encoding="utf-8") as f:
            d = json.load(f)
    except OSError as exc:
        raise CalibrationError(f"cannot read the calibration profile {str(path)!r}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"calibration profile {str(path)!r} is not valid JSON: {exc}") from None
    try:
        return map_from_profile(d)
    except CalibrationError as exc:          # which file, for whoever has several
        raise CalibrationError(f"{path}: {exc}") from None
