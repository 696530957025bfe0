"""`auto`: the simplest model whose leave-one-out residual fits the error budget (the
systematic error), or, with no budget, the one an information criterion (AICc) prefers."""

from __future__ import annotations

import numpy as np

from .models import CalibrationError

# simplest first; physical with radial distortion only when asked for
CANDIDATES = ("common", "similarity", "affine", "homography")
RSS_FLOOR_UM2 = 1e-18          # so exact fits tie and the simplest wins


def aicc(rss: float, n_obs: int, k: int) -> float | None:
    if n_obs - k - 1 <= 0:
        return None
    return n_obs * np.log(max(rss, RSS_FLOOR_UM2 * n_obs) / n_obs) + 2 * k + 2 * k * (k + 1) / (n_obs - k - 1)


def choose(results: list, budget: float | None) -> tuple[object, dict]:
    """Pick from fitted results (simplest first). Returns the choice and how it was made."""
    table = []
    for r in results:
        rss = float(np.sum(np.delete(r.residuals, r.outliers, axis=0) ** 2))
        k = r.map.model.n_params
        table.append({"model": r.model, "n_params": k, "loo_rms_um": r.loo_rms_um,
                      "residual_rms_um": r.residual_rms_um, "aicc": aicc(rss, 2 * (r.n_points - len(r.outliers)), k)})
    if budget is not None:
        ok = [i for i, t in enumerate(table) if t["loo_rms_um"] is not None and t["loo_rms_um"] <= budget]
        if ok:
            i = ok[0]
            why = "the simplest model whose leave-one-out RMS fits the systematic error"
        else:
            cand = [i for i, t in enumerate(table) if t["loo_rms_um"] is not None]
            i = min(cand, key=lambda j: table[j]["loo_rms_um"]) if cand else 0
            why = "no model fits the systematic error; the lowest leave-one-out RMS"
        method = "loo-budget"
    else:
        cand = [i for i, t in enumerate(table) if t["aicc"] is not None]
        i = min(cand, key=lambda j: table[j]["aicc"]) if cand else 0
        why = "the lowest AICc (no systematic error given)"
        method = "aicc"
    return results[i], {"method": method, "reason": why, "budget_um": budget, "candidates": table}


def fit_auto(uv, w, *, scale_um_per_px, systematic_error_um, working_distance_um, radial,
             image_size, robust):
    from .fit import fit
    names = [n for n in CANDIDATES if n != "common" or scale_um_per_px is not None]
    kw = dict(scale_um_per_px=scale_um_per_px, systematic_error_um=systematic_error_um,
              working_distance_um=working_distance_um, image_size=image_size, robust=robust)
    results = []
    for name in names + (["physical"] if radial else []):
        try:
            results.append(fit(uv, w, name, radial=radial and name == "physical",
                               loo=systematic_error_um is not None, **kw))
        except CalibrationError:
            continue                          # too few points for this one: not a candidate
    if not results:
        raise CalibrationError("no model of the family can be fitted to these points")
    best, how = choose(results, systematic_error_um)
    if best.loo_rms_um is None:
        best.loo_rms_um = _loo_of(best, uv, w)
    best.selection = how
    if how["reason"].startswith("no model"):
        best.warnings.append("auto: " + how["reason"])
    return best


def _loo_of(res, uv, w):
    from .fit import _loo
    keep = np.setdiff1d(np.arange(len(uv)), res.outliers)
    return _loo(res.map.model, uv[keep], w[keep], res.map.theta)
