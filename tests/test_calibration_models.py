"""Calibration models: exact recovery on data with a known answer, the camera of the
simulator recovered by the physical model, inverse maps, profiles, errors, outliers."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ledloc_gui.core.calibration import (CalibrationError, fit, load_profile, make_model,
                                          save_profile)
from ledloc_gui.core.calibration.geometry import MIRROR, rot2, table_matrix_inv
from ledloc_gui.hardware.sim.optics import CameraParams, Projector

GRID = np.linspace(-0.4, 0.4, 5)
UV25 = np.array([(x * 1280, y * 1024) for y in GRID for x in GRID])
FIVE = np.array([(0, 0), (-512, -409.6), (512, -409.6), (-512, 409.6), (512, 409.6)])
ANGLES = [2.78, -2.78, -37.0, 137.0, -170.0, 180.0]


def linear_truth(uv, alpha_deg, s=6.0, mirrored=False, psi_deg=0.0, ky=1.0, t=(12.0, -7.5)):
    M = MIRROR if mirrored else np.eye(2)
    B = table_matrix_inv(np.radians(psi_deg), ky) @ (s * rot2(np.radians(alpha_deg))) @ M
    return uv @ B.T + np.array(t)


def projector_pairs(uv_px, **cam):
    cp = CameraParams(**cam)
    P = Projector(cp)
    d = P.unproject(uv_px + cp.centre)
    return P.project(d) - cp.centre, d


def close_angle(a, b, tol):
    return abs((a - b + 180) % 360 - 180) < tol


@pytest.mark.parametrize("name", ["common", "similarity", "affine", "homography", "physical"])
@pytest.mark.parametrize("alpha", ANGLES)
@pytest.mark.parametrize("mirrored", [False, True])
def test_exact_recovery_rigid(name, alpha, mirrored):
    w = linear_truth(UV25, alpha, mirrored=mirrored)
    r = fit(UV25, w, name, scale_um_per_px=6.0, loo=False)
    p = r.params
    assert close_angle(p["alpha_deg"], alpha, 1e-9)
    assert p["scale_um_per_px"] == pytest.approx(6.0, rel=1e-10)
    assert p["mirrored"] is mirrored
    assert (p["tx_um"], p["ty_um"]) == pytest.approx((12.0, -7.5), abs=1e-8)
    assert r.residual_max_um < 1e-8
    assert r.outliers == []


@pytest.mark.parametrize("name", ["affine", "homography", "physical"])
@pytest.mark.parametrize("mirrored", [False, True])
def test_exact_recovery_table_axes(name, mirrored):
    w = linear_truth(UV25, -3.5, s=5.5, mirrored=mirrored, psi_deg=0.4, ky=1.003)
    p = fit(UV25, w, name, loo=False).params
    assert p["alpha_deg"] == pytest.approx(-3.5, abs=1e-9)
    assert p["nonorthogonality_deg"] == pytest.approx(0.4, abs=1e-9)
    assert p["y_scale_ratio"] == pytest.approx(1.003, abs=1e-12)
    assert p["scale_um_per_px"] == pytest.approx(5.5, rel=1e-11)


def test_similarity_with_scale_error_exact():
    w = linear_truth(FIVE, 2.78, s=6.03)
    r = fit(FIVE, w, "similarity")
    assert r.params["scale_um_per_px"] == pytest.approx(6.03, rel=1e-12)
    assert r.params["alpha_deg"] == pytest.approx(2.78, abs=1e-10)
    # the common model with the wrong nominal scale cannot fit these points
    assert fit(FIVE, w, "common", scale_um_per_px=6.0).residual_max_um > 10


@pytest.mark.parametrize("alpha", [2.78, -11.0, 95.0])
@pytest.mark.parametrize("k1", [0.0, -5e-4])
def test_physical_recovers_the_simulated_camera(alpha, k1):
    cam = dict(scale_um_per_px=6.0, alpha_deg=alpha, beta_deg=0.18, gamma_deg=0.60,
               telecentric=False, working_distance_um=50_000.0, k1=k1)
    uv, d = projector_pairs(UV25, **cam)
    r = fit(uv, d, "physical", working_distance_um=50_000.0, radial=bool(k1), loo=False)
    p = r.params
    assert p["alpha_deg"] == pytest.approx(alpha, abs=1e-9)
    assert p["beta_deg"] == pytest.approx(0.18, abs=1e-8)
    assert p["gamma_deg"] == pytest.approx(0.60, abs=1e-8)
    assert p["scale_um_per_px"] == pytest.approx(6.0, rel=1e-11)
    if k1:
        assert p["k1"] == pytest.approx(k1, rel=1e-7)
    assert r.residual_max_um < 1e-7


def test_physical_negative_tilts_and_telecentric():
    uv, d = projector_pairs(UV25, scale_um_per_px=4.0, alpha_deg=-1.5, beta_deg=-0.7,
                            gamma_deg=-0.3, telecentric=False, working_distance_um=80_000.0)
    p = fit(uv, d, "physical", working_distance_um=80_000.0, loo=False).params
    assert (p["beta_deg"], p["gamma_deg"]) == pytest.approx((-0.7, -0.3), abs=1e-8)
    uv, d = projector_pairs(UV25, scale_um_per_px=10.0, alpha_deg=0.8, beta_deg=0.0,
                            gamma_deg=0.0, telecentric=True, k1=2e-4)
    r = fit(uv, d, "physical", radial=True, loo=False)
    assert r.params["alpha_deg"] == pytest.approx(0.8, abs=1e-9)
    assert r.params["k1"] == pytest.approx(2e-4, rel=1e-7)
    assert r.params["beta_deg"] is None
    assert any("telecentric" in w for w in r.warnings)


def test_homography_fits_the_pinhole_camera_and_reads_its_tilts():
    uv, d = projector_pairs(UV25, scale_um_per_px=6.0, alpha_deg=2.78, beta_deg=0.18,
                            gamma_deg=0.60, telecentric=False, working_distance_um=50_000.0)
    r = fit(uv, d, "homography", working_distance_um=50_000.0, loo=False)
    assert r.residual_max_um < 1e-8
    # tilts from the perspective row; foreshortening (second order) is left in the rest
    assert r.params["beta_deg"] == pytest.approx(0.18, abs=1e-3)
    assert r.params["gamma_deg"] == pytest.approx(0.60, abs=1e-3)
    # a similarity cannot: keystone leaves micrometres at the field edge
    assert fit(uv, d, "similarity", loo=False).residual_max_um > 1.0


def test_stderr_matches_the_scatter_and_the_cramer_rao_bound():
    rng = np.random.default_rng(3)
    sigma = 1.0
    alphas, errs = [], []
    for _ in range(300):
        w = linear_truth(FIVE, 2.78) + rng.normal(0, sigma, FIVE.shape)
        r = fit(FIVE, w, "similarity", robust=False, loo=False)
        alphas.append(r.params["alpha_deg"])
        errs.append(r.stderr["alpha_deg"])
    p = 6.0 * FIVE
    crb = np.degrees(sigma / np.sqrt(np.sum((p - p.mean(0)) ** 2)))
    assert np.std(alphas) == pytest.approx(crb, rel=0.15)
    assert np.sqrt(np.mean(np.square(errs))) == pytest.approx(crb, rel=0.15)
    assert abs(np.mean(alphas) - 2.78) < 3 * crb / np.sqrt(300)


def test_outlier_found_and_left_out():
    rng = np.random.default_rng(5)
    w = linear_truth(UV25, 2.78) + rng.normal(0, 1.0, UV25.shape)
    clean = fit(UV25, w, "affine")
    w[7] += (8.0, -6.0)                 # 10 σ
    r = fit(UV25, w, "affine")
    assert r.outliers == [7]
    assert r.params["alpha_deg"] == pytest.approx(clean.params["alpha_deg"], abs=0.01)
    assert np.linalg.norm(r.residuals[7]) > 8
    assert any("outlier" in x for x in r.warnings)
    assert fit(UV25, w, "affine", robust=False).outliers == []


@pytest.mark.parametrize("model", ["physical", "homography"])
def test_tilt_below_the_noise_is_flagged(model):
    """A fitted tilt comes with its standard error; one within the noise is flagged, whether the
    model fits it (physical) or it is read off the perspective terms (homography)."""
    uv, d = projector_pairs(UV25, scale_um_per_px=6.0, alpha_deg=2.78, beta_deg=0.01,
                            gamma_deg=0.6, telecentric=False, working_distance_um=50_000.0)
    rng = np.random.default_rng(2)
    r = fit(uv, d + rng.normal(0, 2.0, d.shape), model, working_distance_um=50_000.0,
            image_size=(1280, 1024))
    assert any(w.startswith("beta is not") for w in r.warnings)
    assert r.stderr["beta_deg"] > 0.05 and abs(r.params["beta_deg"]) < 2 * r.stderr["beta_deg"]
    exact = fit(uv, d, model, working_distance_um=50_000.0, image_size=(1280, 1024))
    assert not any(w.startswith(("beta is not", "gamma is not")) for w in exact.warnings)
    if model == "physical":
        assert exact.extra["gamma_effect_at_field_edge_um"] > 2.0


def test_a_model_too_rich_for_its_points_is_called_over_fitted():
    """Eight parameters on five pairs fit them to a fraction of a micrometre and predict a
    sixth tens of micrometres off: the leave-one-out RMS says so."""
    rng = np.random.default_rng(0)
    w = linear_truth(FIVE, 2.78) + rng.normal(0, 1.0, FIVE.shape)
    rich = fit(FIVE, w, "homography", image_size=(1280, 1024))
    assert rich.loo_rms_um > 10 * rich.residual_rms_um
    assert any(x.startswith("over-fitted") for x in rich.warnings)
    plain = fit(FIVE, w, "similarity", image_size=(1280, 1024))
    assert not any(x.startswith("over-fitted") for x in plain.warnings)
    # exact data: residual and leave-one-out are rounding, no over-fit
    for seed in range(30):
        uv = np.random.default_rng(seed).uniform(-500, 500, (5, 2))
        for model in ("similarity", "affine", "homography"):
            exact = fit(uv, linear_truth(uv, 2.78), model, image_size=(1280, 1024))
            assert not any(x.startswith("over-fitted") for x in exact.warnings), (seed, model, exact.warnings)


def test_leave_one_out_is_larger_than_the_fit_residual():
    rng = np.random.default_rng(8)
    w = linear_truth(UV25, 1.0) + rng.normal(0, 1.0, UV25.shape)
    r = fit(UV25, w, "affine")
    assert r.loo_rms_um > r.residual_rms_um
    assert r.loo_rms_um < 2 * r.residual_rms_um


def test_auto_by_budget_and_by_aicc():
    rng = np.random.default_rng(4)
    uv, d = projector_pairs(UV25, scale_um_per_px=6.0, alpha_deg=2.78, beta_deg=0.18,
                            gamma_deg=0.60, telecentric=False, working_distance_um=50_000.0)
    w = d + rng.normal(0, 0.05, d.shape)
    assert fit(uv, w, "auto", systematic_error_um=0.2).model == "homography"
    assert fit(uv, w, "auto").model == "homography"
    loose = fit(uv, w, "auto", scale_um_per_px=6.0, systematic_error_um=6.0)
    assert loose.model == "common"
    assert loose.selection["method"] == "loo-budget"
    sim = linear_truth(UV25, 2.78, s=6.1) + rng.normal(0, 0.05, UV25.shape)
    assert fit(UV25, sim, "auto", scale_um_per_px=6.0).model == "similarity"


@pytest.mark.parametrize("bad, msg", [
    (lambda uv, w: (uv[:1], w[:1]), "at least"),
    (lambda uv, w: (np.c_[np.arange(25) * 20.0, np.arange(25) * 40.0 + 3], w), "collinear"),
    (lambda uv, w: (np.r_[uv, uv[:1]], np.r_[w, w[:1]]), "repeated"),
    (lambda uv, w: (uv, np.where(np.arange(25)[:, None] == 3, np.nan, w)), "finite"),
])
def test_bad_correspondences(bad, msg):
    w = linear_truth(UV25, 2.78)
    uv2, w2 = bad(UV25.copy(), w)
    with pytest.raises(CalibrationError, match=msg):
        fit(uv2, w2, "similarity")


def test_too_few_points_per_model_and_unknown_model():
    w = linear_truth(FIVE, 1.0)
    with pytest.raises(CalibrationError, match="homography model needs at least 4"):
        fit(FIVE[:3], w[:3], "homography")
    with pytest.raises(CalibrationError, match="physical model needs at least 4"):
        fit(FIVE[:3], w[:3], "physical", working_distance_um=5e4)
    with pytest.raises(CalibrationError, match="unknown model"):
        fit(FIVE, w, "spline")
    with pytest.raises(CalibrationError, match="nominal scale"):
        fit(FIVE, w, "common")


def test_three_of_four_on_a_line_does_not_determine_a_homography():
    uv = np.array([[0, 0], [100, 0], [200, 0], [0, 150.0]])
    with pytest.raises(CalibrationError, match="do not determine"):
        fit(uv, linear_truth(uv, 1.0), "homography")


# -- forward then inverse, and profiles --------------------------------------------------

def fitted_map(name, alpha, mirrored, seed):
    rng = np.random.default_rng(seed)
    if name in ("physical", "homography"):
        uv, d = projector_pairs(UV25, scale_um_per_px=6.0, alpha_deg=alpha, beta_deg=0.4,
                                gamma_deg=-0.6, telecentric=False, working_distance_um=50_000.0,
                                k1=-3e-4)
        if mirrored:
            uv = uv @ MIRROR
        w = d + rng.normal(0, 0.5, d.shape)
        return fit(uv, w, name, working_distance_um=5e4, radial=True, loo=False).map
    w = linear_truth(UV25, alpha, mirrored=mirrored, psi_deg=0.2, ky=0.998)
    w = w + rng.normal(0, 0.5, w.shape)
    return fit(UV25, w, name, scale_um_per_px=6.0, loo=False, robust=False).map


MAP_CASES = [(n, a, m) for n in ("common", "paper", "similarity", "affine", "homography", "physical")
             for a, m in ((2.78, False), (-120.0, True))]


@pytest.fixture(scope="module")
def maps():
    return {c: fitted_map(*c, seed=i) for i, c in enumerate(MAP_CASES) if not (c[0] == "paper" and c[2])}


@settings(max_examples=40, deadline=None)
@given(u=st.floats(-640, 640), v=st.floats(-512, 512), case=st.sampled_from(MAP_CASES))
def test_forward_then_inverse_returns_the_input(maps, u, v, case):
    if case not in maps:
        return
    m = maps[case]
    uv = np.array([u, v])
    np.testing.assert_allclose(m.table_to_pixel(m.pixel_to_table(uv)), uv, atol=1e-7)
    w = m.pixel_to_table(uv)
    np.testing.assert_allclose(m.pixel_to_table(m.table_to_pixel(w)), w, atol=1e-6)


@pytest.mark.parametrize("case", [c for c in MAP_CASES if not (c[0] == "paper" and c[2])])
def test_profile_round_trip(tmp_path, maps, case):
    m = maps[case]
    path = tmp_path / "cal.json"
    save_profile(path, m)
    d = json.loads(path.read_text())
    assert d["version"] == 1 and d["model"] == case[0]
    back = load_profile(path)
    q = np.random.default_rng(1).uniform(-640, 640, (50, 2))
    np.testing.assert_array_equal(back.pixel_to_table(q), m.pixel_to_table(q))
    np.testing.assert_array_equal(back.table_to_pixel(q * 6), m.table_to_pixel(q * 6))
    assert back.params() == m.params()


def test_profile_of_a_fit_keeps_its_report_and_rejects_other_versions(tmp_path):
    r = fit(UV25, linear_truth(UV25, 2.0), "affine")
    path = tmp_path / "p.json"
    save_profile(path, r)
    d = json.loads(path.read_text())
    assert d["fit"]["n_points"] == 25 and "alpha_deg" in d["stderr"]
    d["version"] = 99
    path.write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match="version 99"):
        load_profile(path)
    path.write_text("{not json")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        load_profile(path)
    d["version"] = 1
    d["theta"][0] = None                            # JSON's NaN, as a damaged file may hold
    path.write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match=r"p\.json: .*a parameter is not a finite number"):
        load_profile(path)
    d["theta"] = d["theta"][1:]
    path.write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match="parameters where the affine model has"):
        load_profile(path)


def test_make_model_settings_round_trip():
    m = make_model("physical", working_distance_um=5e4, radial=True, image_size=(640, 480))
    assert m.settings() == {"mirrored": None, "working_distance_um": 5e4, "radial": True,
                            "image_size": [640, 480]}
    assert m.param_names[-1] == "k1" and m.min_points == 5


def test_mirrored_camera_recovered_by_the_physical_model():
    uv, d = projector_pairs(UV25, scale_um_per_px=6.0, alpha_deg=-25.0, beta_deg=0.3,
                            gamma_deg=-0.5, telecentric=False, working_distance_um=60_000.0,
                            k1=1e-3)
    r = fit(uv @ MIRROR, d, "physical", working_distance_um=60_000.0, radial=True, loo=False)
    p = r.params
    assert p["mirrored"] is True
    assert (p["alpha_deg"], p["beta_deg"], p["gamma_deg"]) == pytest.approx((-25.0, 0.3, -0.5), abs=1e-8)
    h = fit(uv @ MIRROR, d, "homography", working_distance_um=60_000.0, loo=False).params
    assert (h["beta_deg"], h["gamma_deg"]) == pytest.approx((0.3, -0.5), abs=5e-3)


def test_sign_convention_of_the_design_notes():
    # positive alpha: e = s·(u, v) - w grows top to bottom in x, falls left to right in y
    uv, d = projector_pairs(UV25, scale_um_per_px=6.0, alpha_deg=2.78, beta_deg=0.0,
                            gamma_deg=0.0, telecentric=True)
    e = 6.0 * uv - d
    assert np.polyfit(uv[:, 1], e[:, 0], 1)[0] > 0
    assert np.polyfit(uv[:, 0], e[:, 1], 1)[0] < 0
    assert fit(uv, d, "similarity").params["alpha_deg"] == pytest.approx(2.78, abs=1e-9)


def test_cramer_rao_bounds():
    from ledloc_gui.core.calibration import (alpha_bound_rigid_deg, parameter_bounds,
                                              prediction_floor_um)
    w = linear_truth(FIVE, 2.78, t=(0, 0))
    ref = fit(FIVE, w, "similarity")
    crb = parameter_bounds(ref.map.model, ref.map.theta, FIVE, 1.0)["alpha_deg"]
    assert crb == pytest.approx(alpha_bound_rigid_deg(FIVE, 6.0, 1.0), rel=1e-6)
    assert crb == pytest.approx(0.0073, abs=1e-4)      # about 0.007° for 5 chips at 1 µm
    # at the design points themselves, an efficient fit of p parameters leaves σ²·p/N
    floor = prediction_floor_um(ref.map.model, ref.map.theta, FIVE, FIVE, 1.0)
    assert floor == pytest.approx(np.sqrt(4 / 5), rel=1e-6)


def test_core_calibration_imports_neither_qt_nor_hardware():
    import subprocess
    import sys
    code = ("import sys, ledloc_gui.core.calibration, ledloc_gui.commands.calibrate; "
            "bad = [m for m in sys.modules if m.startswith(('PySide6', 'pyqtgraph', "
            "'ledloc_gui.hardware', 'ledloc_gui.gui'))]; print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def test_camera_axes_are_the_rotation_written_out():
    from ledloc_gui.core.calibration.geometry import camera_axes, camera_rotation
    for a, b, g in [(0.3, -0.2, 0.1), (-2.0, 0.05, -0.6), (3.1, 0.0, 0.0)]:
        Rt = camera_rotation(a, b, g).T
        A, m3 = camera_axes(a, b, g)
        np.testing.assert_allclose(A, Rt[:2, :2], atol=1e-15)
        np.testing.assert_allclose(m3, Rt[2, :2], atol=1e-15)
        np.testing.assert_allclose(Rt @ Rt.T, np.eye(3), atol=1e-15)


def test_a_large_table_costs_work_in_proportion_not_its_square(monkeypatch):
    import importlib
    import tracemalloc

    fit_module = importlib.import_module("ledloc_gui.core.calibration.fit")     # the package's fit is the function

    rng = np.random.default_rng(3)
    uv = rng.uniform(-600, 600, (5000, 2))
    w = 10.0 * uv @ rot2(np.deg2rad(0.8)).T + rng.normal(0, 0.3, uv.shape)
    model = make_model("homography")
    calls = []
    real = type(model).estimate

    def counted(self, *a, **k):
        calls.append(1)
        return real(self, *a, **k)

    monkeypatch.setattr(type(model), "estimate", counted)
    tracemalloc.start()
    res = fit(uv, w, "homography")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 100e6, f"{peak / 1e6:.0f} MB: a 2N x 2N matrix is 800 MB here"
    assert len(calls) <= fit_module.LOO_MAX_HELD_OUT + 5, "leave-one-out holds out a sample, not every point"
    assert res.loo_rms_um == pytest.approx(res.residual_rms_um, rel=0.2)     # 100 held out: within ~10 %


@pytest.mark.parametrize("model", ["similarity", "affine", "physical"])
def test_one_row_off_by_a_metre_among_exact_pairs_is_found_not_followed(model):
    rng = np.random.default_rng(7)
    uv = rng.uniform(-500, 500, (12, 2))
    w = 6.0 * uv @ rot2(np.deg2rad(2.78)).T
    w[3, 0] += 1e6                                  # a row typed in the wrong unit
    res = fit(uv, w, model)
    assert res.outliers == [3]
    assert res.params["alpha_deg"] == pytest.approx(2.78, abs=1e-6)
    assert res.params["scale_um_per_px"] == pytest.approx(6.0, rel=1e-9) and not res.params["mirrored"]


@pytest.mark.parametrize("model", ["similarity", "affine", "physical", "homography"])
def test_a_pixel_offset_typed_a_thousand_times_too_large_is_found_not_followed(model):
    """A point far out in the pixel field has the leverage to pull even a soft-L1 fit onto
    itself: the fit of the points that miss it is where the outlier is told."""
    rng = np.random.default_rng(3)
    uv = rng.uniform(-600, 600, (40, 2))
    w = 6.0 * uv @ rot2(np.deg2rad(2.78)).T + rng.normal(0, 1.0, uv.shape)
    uv[4] *= 1000                                   # a decimal slip in u_px, v_px
    res = fit(uv, w, model)
    assert res.outliers == [4]
    assert res.params["alpha_deg"] == pytest.approx(2.78, abs=0.02)
    assert res.residual_rms_um < 1e3 < np.linalg.norm(res.residuals[4])


def test_ordinary_tables_keep_their_fit_small_or_thin_or_exact():
    rng = np.random.default_rng(11)
    for _ in range(200):                             # five chips, four nearly in a row, any turn
        uv = rng.uniform(-500, 500, (5, 2))
        uv[:4, 1] = rng.normal(0, 20, 4)
        a = rng.uniform(-180, 180)
        w = 6.0 * uv @ rot2(np.deg2rad(a)).T + rng.normal(0, 0.3, (5, 2))
        assert not fit(uv, w, "similarity").params["mirrored"]
    flagged = 0
    for _ in range(100):                             # a small clean table: a point is rarely called out
        uv = rng.uniform(-500, 500, (6, 2))
        flagged += bool(fit(uv, 6.0 * uv + rng.normal(0, 0.3, (6, 2)), "affine").outliers)
    assert flagged <= 8
    uv = rng.uniform(-500, 500, (25, 2))             # exact pairs far from the table's origin
    assert fit(uv, 6.0 * uv + 1e5, "homography").outliers == []
