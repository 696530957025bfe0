"""What a fit says, as the JSON of `ledloc calibrate --json` and as text for a person."""

from __future__ import annotations

import numpy as np

from ..files import plain_json


def result_dict(res, predictions=None) -> dict:
    d = {"model": res.model, "params": res.params, "stderr": res.stderr,
         "residual_rms_um": res.residual_rms_um, "residual_max_um": res.residual_max_um,
         "loo_rms_um": res.loo_rms_um, "sigma_um": res.sigma_um, "n_points": res.n_points,
         "residuals": np.round(res.residuals, 6), "outliers": list(res.outliers),
         "warnings": list(res.warnings), "diagnostics": res.extra}
    if res.selection is not None:
        d["selection"] = res.selection
    if predictions is not None:
        d["predictions"] = np.asarray(predictions, float)
    return plain_json(d)           # one pass makes it all plain, nested parts too


def _fmt(v, e=None) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        txt = f"{v:.6g}"
        return txt + (f" ± {e:.2g}" if e is not None else "")
    return str(v)


def result_text(res, predictions=None) -> str:
    lines = [f"model: {res.model}  ({res.n_points} points, {len(res.outliers)} outliers)"]
    if res.selection:
        lines.append(f"  chosen by auto: {res.selection['reason']}")
    for k, v in res.params.items():
        lines.append(f"  {k:28s} {_fmt(v, res.stderr.get(k))}")
    loo = "—" if res.loo_rms_um is None else f"{res.loo_rms_um:.3f}"
    lines.append(f"residual RMS {res.residual_rms_um:.3f} µm, max {res.residual_max_um:.3f} µm, "
                 f"leave-one-out RMS {loo} µm")
    lines.append("residuals (x, y) µm:")
    for i, (rx, ry) in enumerate(res.residuals):
        mark = "  outlier" if i in res.outliers else ""
        lines.append(f"  {i + 1:4d} {rx:9.3f} {ry:9.3f}{mark}")
    for w in res.warnings:
        lines.append(f"warning: {w}")
    if predictions is not None:
        lines.append("predictions (x_um, y_um):")
        lines += [f"  {x:.3f} {y:.3f}" for x, y in np.asarray(predictions)]
    return "\n".join(lines)


def edge_effects(res, image_size: tuple[int, int]) -> dict[str, float]:
    """What each fitted parameter's uncertainty means at the field edge: the largest table
    displacement (µm) a one-sigma change of that parameter alone makes at the corners and
    mid-sides of the image. Empty when the fit has no covariance (no redundancy)."""
    from .fit import _field_corners, _jacobian

    if res.cov is None:
        return {}
    model, th = res.map.model, res.map.theta
    corners = _field_corners(model, None, image_size)
    J = _jacobian(model, th, corners).reshape(len(corners), 2, len(th))
    sig = np.sqrt(np.clip(np.diag(res.cov), 0.0, None))
    out = {}
    for j, name in enumerate(model.param_names):
        if name in ("tx", "ty"):
            continue        # the map is anchored at the localization point: offsets do not reach the edge
        out[name] = float(np.max(np.linalg.norm(J[:, :, j], axis=1)) * sig[j])
    return out
