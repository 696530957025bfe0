"""Fitting a calibration to correspondences (u, v) px -> w µm, and what every fit reports.

Flow: check the data, a linear start, least squares in table space; with a robust loss
(soft L1) to find outliers, then plain least squares on the inliers so the estimate keeps
its full efficiency; covariance from the Jacobian; leave-one-out; readable warnings.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .family import CalibrationMap, make_model
from .models import CalibrationError, Model
from .paper import DEFAULT_SYSTEMATIC_ERROR_UM

RAYLEIGH_MEDIAN = np.sqrt(2 * np.log(2))   # median of |r| for 2-D noise of unit σ per axis
OUTLIER_SIGMAS = 4.0            # candidates, on the median-based scale
CONFIRM_SIGMAS = 4.5            # kept, on the scale of the other points' plain fit


@dataclass
class CalibrationResult:
    map: CalibrationMap
    params: dict
    stderr: dict
    residuals: np.ndarray            # (N, 2) µm, measured w minus model, every point
    residual_rms_um: float           # sqrt(mean |r_i|²) over the inliers
    residual_max_um: float
    loo_rms_um: float | None
    sigma_um: float | None           # noise per axis estimated from the residuals
    outliers: list[int]
    warnings: list[str]
    n_points: int
    dof: int
    cov: np.ndarray | None = None
    selection: dict | None = None
    extra: dict = field(default_factory=dict)

    @property
    def model(self) -> str:
        return self.map.name


COLLINEAR_RATIO = 1e-3    # spread across the points' line over the spread along it, below which
                          # the direction across is not measured (a thousandth of the field)


def check_pairs(uv, w, min_points: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Clear messages for data no calibration can use: wrong shape, NaN, too few points,
    repeated or collinear points (a map of the plane needs points spread in 2-D)."""
    uv = np.asarray(uv, float)
    w = np.asarray(w, float)
    if uv.ndim != 2 or uv.shape[1] != 2 or w.shape != uv.shape:
        raise CalibrationError("give pixel offsets and table moves as two (N, 2) arrays of equal length")
    bad = ~(np.isfinite(uv).all(1) & np.isfinite(w).all(1))
    if bad.any():
        raise CalibrationError(f"point {int(np.argmax(bad)) + 1} has a value that is not a finite number")
    if len(uv) < min_points:
        raise CalibrationError(f"{what_needs(min_points)}; got {len(uv)}")
    _, first, counts = np.unique(uv, axis=0, return_index=True, return_counts=True)
    if (counts > 1).any():
        i = int(first[np.argmax(counts > 1)])
        raise CalibrationError(f"point {i + 1} is repeated: each chip's pixel offset must appear once")
    for arr, what, unit in ((uv, "pixel offsets", "px"), (w, "table moves", "µm")):
        span = float(np.max(np.ptp(arr, 0))) if len(arr) else 0.0
        if 0 < span < 1e-3:
            # a thousandth of a px or µm across the whole field: the wrong unit, or no data
            raise CalibrationError(f"the {what} span only {span:.3g} {unit}: give them in {unit}")
        if len(arr) >= 2:
            sv = np.linalg.svd(arr - arr.mean(0), compute_uv=False)
            if sv[-1] <= 1e-9 * max(sv[0], 1e-300):
                raise CalibrationError(f"the {what} are collinear: a calibration needs points spread "
                                       "in both directions")
            if sv[-1] <= COLLINEAR_RATIO * sv[0]:
                # a line with a trace of spread across it: the fit would divide by that trace
                n = np.sqrt(len(arr))
                raise CalibrationError(f"the {what} are nearly collinear: they spread {sv[0] / n:.4g} {unit} "
                                       f"(RMS) along one direction but only {sv[-1] / n:.3g} {unit} across it; "
                                       "a calibration needs points spread in both directions")
    return uv, w


def what_needs(n: int, name: str | None = None) -> str:
    return f"the {name} model needs at least {n} points" if name else f"a calibration needs at least {n} points"


def _jacobian(model: Model, th, uv) -> np.ndarray:
    """d(model(uv))/d(theta), analytic where the model has it, else central differences."""
    if hasattr(model, "jacobian"):
        return model.jacobian(th, uv)
    h = 1e-6 * model.typical(th)
    J = np.empty((2 * len(uv), len(th)))
    for j in range(len(th)):
        tp, tm = th.copy(), th.copy()
        tp[j] += h[j]
        tm[j] -= h[j]
        J[:, j] = (model.predict(tp, uv) - model.predict(tm, uv)).ravel() / (2 * h[j])
    return J


def _estimator_jacobian(model: Model, uv, w) -> np.ndarray:
    """d(theta)/d(w) for an estimator that is not a least-squares fit (the paper's)."""
    th0 = model.estimate(uv, w)
    G = np.empty((len(th0), w.size))
    h = 1e-4 * max(1.0, float(np.max(np.abs(w))) * 1e-4)
    flat = w.ravel()
    for k in range(w.size):
        wp, wm = flat.copy(), flat.copy()
        wp[k] += h
        wm[k] -= h
        G[:, k] = (model.estimate(uv, wp.reshape(w.shape)) - model.estimate(uv, wm.reshape(w.shape))) / (2 * h)
    return G


def _covariance(model, th, uv, w, r, dof):
    """cov(theta) = σ̂² (JᵀJ)⁻¹; None when there is no redundancy to estimate σ."""
    if model.name == "paper":
        sigma2 = float(np.sum(r ** 2) / dof) if dof > 0 else None
        if sigma2 is None:
            return None, None
        G = _estimator_jacobian(model, uv, w)
        return sigma2 * G @ G.T, np.sqrt(sigma2)
    J = _jacobian(model, th, uv)
    scale = np.linalg.norm(J, axis=0)
    if np.any(scale == 0):
        raise CalibrationError(f"these points do not determine the {model.name} model")
    Jn = J / scale
    sv = np.linalg.svd(Jn, compute_uv=False)
    if sv[-1] < 1e-10 * sv[0]:
        raise CalibrationError(f"these points do not determine the {model.name} model "
                               "(degenerate layout: too many on a line?)")
    if dof <= 0:
        return None, None
    sigma2 = float(np.sum(r ** 2) / dof)
    cov = np.linalg.inv(Jn.T @ Jn) / np.outer(scale, scale) * sigma2
    return cov, np.sqrt(sigma2)


def _readable_stderr(model, th, cov) -> dict:
    vals = model.readable(th)
    keys = [k for k, v in vals.items() if isinstance(v, float) and k not in model.fixed_keys]
    if cov is None:
        return {k: None for k in keys}
    h = 1e-6 * model.typical(th)
    Jr = np.empty((len(keys), len(th)))
    for j in range(len(th)):
        tp, tm = th.copy(), th.copy()
        tp[j] += h[j]
        tm[j] -= h[j]
        a, b = model.readable(tp), model.readable(tm)
        Jr[:, j] = [(a[k] - b[k]) / (2 * h[j]) for k in keys]
    var = np.einsum("ij,jk,ik->i", Jr, cov, Jr)
    return {k: float(np.sqrt(max(v, 0.0))) for k, v in zip(keys, var)}


SUBSET_TRIALS = 60      # minimal subsets tried for a start a gross outlier cannot drag
SUBSET_GAIN = 0.25      # ... taken only when its median residual is this much below the plain fit's


def _subset_start(model, uv, w, th) -> np.ndarray:
    """A start for the robust fit: the plain fit th, or the fit of a few points whose median
    residual over all points is far smaller. One gross outlier (a row typed in mm) drags a
    plain fit off everywhere, and a robust loss started there stays caught in it; a fit of
    points that miss it is not dragged at all. On ordinary data th stands."""
    n, k = len(uv), model.min_points + 1            # one spare point steadies the linear start
    if n <= 2 * k:          # a subset would be half the table: it fits itself, and proves nothing
        return th
    r_plain = np.linalg.norm(w - model.predict(th, uv), axis=1)
    best, best_gain = th, SUBSET_GAIN
    rng = np.random.default_rng(0)                  # the same table gives the same fit
    for _ in range(SUBSET_TRIALS):
        idx = rng.choice(n, k, replace=False)
        rest = np.ones(n, bool)
        rest[idx] = False
        try:
            t = model.initial(uv[idx], w[idx])
            r = np.linalg.norm(w[rest] - model.predict(t, uv[rest]), axis=1)
        except (np.linalg.LinAlgError, CalibrationError, ValueError, FloatingPointError):
            continue
        # judged on the points it was not fitted to, against the plain fit on the same points
        gain = float(np.median(r)) / max(float(np.median(r_plain[rest])), 1e-300)
        if np.isfinite(gain) and gain < best_gain:
            best, best_gain = t, gain
    return best


def _outliers(model, uv, w, th, dof) -> tuple[list[int], np.ndarray]:
    """Points a robust (soft L1) fit leaves far out, confirmed against a plain fit of the
    rest (the median-based scale alone is too noisy with few points), and a start for the
    fit without them."""
    n = len(uv)
    if not model.robust_ok or dof < 4:
        return [], th
    start = _subset_start(model, uv, w, th)
    r = np.linalg.norm(w - model.predict(start, uv), axis=1)
    # exact data has no spread to scale by (a point far off is still far off): rounding, a
    # billionth of the table's extent, is the least spread there is
    floor = 1e-9 * (1 + np.max(np.abs(w)))
    sig = max(np.median(r) / RAYLEIGH_MEDIAN * np.sqrt(2 * n / dof), floor)
    # a point far out in the pixel field (an offset typed ×1000) has the leverage to pull even a
    # soft-L1 fit onto itself, away from the start that missed it: what that start left far out
    # stays a candidate for the confirming fit below
    far_from_start = np.flatnonzero(r > OUTLIER_SIGMAS * sig) if start is not th else np.zeros(0, int)
    th_r = model.estimate(uv, w, start, loss="soft_l1", f_scale=1.5 * sig)
    r = np.linalg.norm(w - model.predict(th_r, uv), axis=1)
    sig = max(np.median(r) / RAYLEIGH_MEDIAN * np.sqrt(2 * n / dof), floor)
    cand = np.union1d(np.flatnonzero(r > OUTLIER_SIGMAS * sig), far_from_start)
    spare = n - model.min_points - 2        # keep redundancy for the confirming fit
    cand = cand[np.argsort(-r[cand])][:max(spare, 0)]
    if len(cand) == 0:
        return [], th
    keep = np.setdiff1d(np.arange(n), cand)
    # from the start that missed the far point: a projective fit started where it was dragged
    # to need not find its way back
    th_in = model.estimate(uv[keep], w[keep], start if len(far_from_start) else th_r)
    r_all = np.linalg.norm(w - model.predict(th_in, uv), axis=1)
    sig_in = np.sqrt(np.sum(r_all[keep] ** 2) / (2 * len(keep) - model.n_params))
    out = sorted(int(i) for i in cand if r_all[i] > CONFIRM_SIGMAS * max(sig_in, floor))
    return out, (th_in if out else th)


LOO_MAX_HELD_OUT = 100    # beyond this many points, leave-one-out holds out this many, spread evenly


def _loo(model, uv, w, th) -> float | None:
    """Leave-one-out RMS: each point predicted by the fit of all the others. A large table holds
    out LOO_MAX_HELD_OUT points spread over it (n refits of n points would cost n² work)."""
    n = len(uv)
    if n - 1 < model.min_points:
        return None
    sq = []
    held = range(n) if n <= LOO_MAX_HELD_OUT else np.linspace(0, n - 1, LOO_MAX_HELD_OUT).round().astype(int)
    for i in held:
        m = np.arange(n) != i
        try:
            ti = model.estimate(uv[m], w[m], th)
        except (np.linalg.LinAlgError, CalibrationError, ValueError):
            return None
        sq.append(np.sum((w[i] - model.predict(ti, uv[i:i + 1])[0]) ** 2))
    return float(np.sqrt(np.mean(sq)))


OVERFIT_RATIO = 5.0   # leave-one-out RMS this many times the fit's own: the points cannot carry the model
OVERFIT_FLOOR_UM = 1e-3   # ... and above a nanometre: exact data's rounding is no over-fit


def _field_corners(model, uv, image_size):
    if image_size:
        W, H = image_size
        hx, hy = (W - 1) / 2, (H - 1) / 2
    else:
        hx, hy = np.max(np.abs(uv[:, 0])), np.max(np.abs(uv[:, 1]))
    return np.array([[-hx, -hy], [hx, -hy], [-hx, hy], [hx, hy], [hx, 0], [0, hy], [-hx, 0], [0, -hy]])


def _warnings(model, th, uv, w, res: CalibrationResult, image_size, budget) -> list[str]:
    out = []
    noise = res.sigma_um if res.sigma_um is not None else budget
    corners = _field_corners(model, uv, image_size)
    base = model.predict(th, corners)
    names = list(model.param_names)
    for pname, label in (("beta", "beta"), ("gamma", "gamma"), ("k1", "radial distortion k1")):
        if pname not in names or (model.name == "paper" and th[names.index(pname)] == 0.0):
            continue                  # the paper's method set it to 0 by its own decision
        t0 = th.copy()
        t0[names.index(pname)] = 0.0
        effect = float(np.max(np.linalg.norm(model.predict(t0, corners) - base, axis=1)))
        res.extra[f"{pname}_effect_at_field_edge_um"] = effect
        key = "k1" if pname == "k1" else f"{pname}_deg"
        val, err = res.params.get(key), res.stderr.get(key)
        if noise is not None and effect < noise:
            out.append(f"{label} is not identifiable from these data: its effect at the field edge "
                       f"({effect:.2g} µm) is below the noise ({noise:.2g} µm); read it as 0")
        elif err is not None and val is not None and abs(val) < 2 * err:
            out.append(f"{label} is not significant: {val:.3g} ± {err:.2g} "
                       f"(effect at the field edge {effect:.2g} µm)")
    for key, label in (("beta_deg", "beta"), ("gamma_deg", "gamma")):
        # tilts read off another model's parameters (the homography's): significance only
        if key[:-4] in names or model.name == "paper":
            continue
        val, err = res.params.get(key), res.stderr.get(key)
        if val is not None and err is not None and np.isfinite(err) and abs(val) < 2 * err:
            out.append(f"{label} is not significant: {val:.3g} ± {err:.2g}° (read it as 0)")
    if model.name == "physical" and model.telecentric:
        out.append("beta and gamma are not fitted: under a telecentric lens a tilt only foreshortens "
                   "(second order), which is indistinguishable from scale_um_per_px and y_scale_ratio")
    if model.name == "homography":
        g = model.H(th)[2, :2]
        rel = float(np.max(np.abs(corners @ g)) * np.max(np.linalg.norm(base - model.H(th)[:2, 2], axis=1)))
        res.extra["perspective_effect_at_field_edge_um"] = rel
        if noise is not None and rel < noise:
            out.append(f"the perspective (keystone) terms are not identifiable: their effect at the "
                       f"field edge ({rel:.2g} µm) is below the noise ({noise:.2g} µm)")
    if model.name == "paper":
        out += _paper_warnings(model, th, res)
    if res.dof == 0:
        out.append(f"no redundancy: {res.n_points} points exactly determine the {model.name} model, "
                   "so its standard errors cannot be estimated; add points")
    if res.outliers:
        rows = ", ".join(str(i + 1) for i in res.outliers)
        # in words every command's output has: the order of the pairs (ledloc station calibrate
        # prints no residual table)
        out.append(f"outliers left out of the fit (robust loss): point(s) {rows} (counted from 1 in the order of "
                   f"the pairs; the outlier lists of JSON and profile files count from 0)")
    if budget is not None and res.residual_rms_um > budget:
        out.append(f"the residual RMS ({res.residual_rms_um:.3g} µm) exceeds the systematic error "
                   f"({budget:.3g} µm): this model does not explain the data")
    return out


def _paper_warnings(model, th, res) -> list[str]:
    ex, out = res.extra, []
    if ex.get("axes_look_mirrored"):
        out.append("the axes look mirrored, which the paper's method cannot represent; "
                   "use another model")
    if ex.get("cos_alpha_out_of_range"):
        out.append(f"k_alpha = {ex['k_alpha']:.3g} gives |cos alpha| > 1: alpha was clipped; the nominal "
                   "scale error outweighs the rotation in the second-order term")
    out.append(f"alpha from the second-order term (1 - cos alpha) says {np.degrees(th[0]):.4g}°; "
               f"the first-order term says {ex['alpha_first_order_deg']:.4g}°")
    if ex["tilts_solved"]:
        for key, name in (("k_beta", "beta"), ("k_gamma", "gamma")):
            if ex[key] is not None and ex[key] >= 0:
                out.append(f"{key} = {ex[key]:.3g} >= 0 means a scale below nominal, which a tilt "
                           f"cannot produce: {name} set to 0")
        out.append("beta and gamma from 1/cos terms are second order and cannot carry a sign; "
                   "they equal a scale error on each axis")
    return out


def fit(uv, w, model: str = "similarity", *, scale_um_per_px: float | None = None,
        systematic_error_um: float | None = None, working_distance_um: float | None = None,
        radial: bool = False, image_size: tuple[int, int] | None = None,
        robust: bool = True, loo: bool = True, stderr: bool = True) -> CalibrationResult:
    """Fit one model (or `auto`) to correspondences: uv (N, 2) px from the localization
    point, w (N, 2) µm of table displacement that centres each chip.

    robust: look for outliers with a robust loss; loo: leave-one-out RMS; stderr: the
    covariance (turn off only where speed matters more, as in Monte Carlo runs)."""
    if model == "auto":
        uv, w = check_pairs(uv, w)
        from .select import fit_auto
        return fit_auto(uv, w, scale_um_per_px=scale_um_per_px, systematic_error_um=systematic_error_um,
                        working_distance_um=working_distance_um, radial=radial,
                        image_size=image_size, robust=robust)
    m = make_model(model, scale_um_per_px=scale_um_per_px, systematic_error_um=systematic_error_um,
                   working_distance_um=working_distance_um, radial=radial,
                   image_size=image_size or (1280, 1024))
    if len(np.asarray(uv)) < m.min_points:
        raise CalibrationError(f"{what_needs(m.min_points, m.name)}; got {len(np.asarray(uv))}")
    uv, w = check_pairs(uv, w, m.min_points)
    n = len(uv)
    m.prepare(uv, w)
    with np.errstate(all="ignore"):      # a nominal scale far off the data overflows: told below
        th = m.estimate(uv, w)
    if not np.all(np.isfinite(th)) or not np.all(np.isfinite(m.predict(th, uv))):
        raise CalibrationError(f"the {m.name} model gives no finite solution for these points"
                               + (f" with a nominal scale of {scale_um_per_px:g} µm/px (check the scale)"
                                  if scale_um_per_px is not None else ""))
    dof = 2 * n - m.n_params
    outliers, th = _outliers(m, uv, w, th, dof) if robust else ([], th)
    keep = np.setdiff1d(np.arange(n), outliers)
    if outliers:
        th = m.estimate(uv[keep], w[keep], th)
        dof = 2 * len(keep) - m.n_params
    r = w - m.predict(th, uv)
    rk = r[keep]
    if stderr or m.name != "paper":      # the rank check lives here; only the paper's is costly
        cov, sigma = _covariance(m, th, uv[keep], w[keep], rk, dof)
    else:
        cov, sigma = None, (float(np.sqrt(np.sum(rk ** 2) / dof)) if dof > 0 else None)
    norms = np.linalg.norm(rk, axis=1)
    res = CalibrationResult(
        map=CalibrationMap(m, th), params=m.readable(th),
        stderr=_readable_stderr(m, th, cov) if stderr else {},
        residuals=r, residual_rms_um=float(np.sqrt(np.mean(norms ** 2))),
        residual_max_um=float(np.max(norms)),
        loo_rms_um=_loo(m, uv[keep], w[keep], th) if loo else None,
        sigma_um=sigma, outliers=list(outliers), warnings=[], n_points=n, dof=dof, cov=cov)
    res.extra.update(m.extra(uv[keep], w[keep], th))
    budget = systematic_error_um if m.name != "paper" else m.E
    res.warnings = _warnings(m, th, uv, w, res, image_size, budget)
    if m.name == "paper":
        res.params.update({k: v for k, v in res.extra.items() if k != "cos_alpha_out_of_range"})
        for k in ("beta_deg", "gamma_deg"):
            if res.params[k] == 0.0 and res.stderr:
                res.stderr[k] = None          # set to 0 by the method's decision, not estimated
    if loo and res.loo_rms_um is None:
        res.warnings.append("leave-one-out needs one point more than the model's minimum")
    elif res.loo_rms_um is not None and res.loo_rms_um > max(OVERFIT_RATIO * res.residual_rms_um, budget or 0.0,
                                                              OVERFIT_FLOOR_UM):
        res.warnings.append(f"over-fitted: a point left out is predicted {res.loo_rms_um:.3g} µm RMS off, against "
                            f"{res.residual_rms_um:.3g} µm for the points fitted; {len(keep)} points are too few for the "
                            f"{m.n_params} parameters of the {m.name} model (use a simpler model or more points)")
    return res


__all__ = ["fit", "CalibrationResult", "CalibrationError", "check_pairs", "DEFAULT_SYSTEMATIC_ERROR_UM"]
