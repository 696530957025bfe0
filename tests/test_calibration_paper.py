"""The paper's method, faithfully, and its own Table 1 as test data.

Table 1 gives e = s·(u, v) - w for a 5 × 5 grid but no chip pitch. We assume a square
pitch of PITCH_UM = 500 µm: the round value at which the first-order estimate of alpha
reproduces the 2.78° the paper reports (it gives 2.81°). What does not depend on that
choice is tested as such: the affine residual floor, and that no physically possible
pitch reconciles the paper's estimator with the first-order one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from ledloc_gui.core.calibration import fit
from ledloc_gui.core.calibration.geometry import rot2

TABLE1 = Path(__file__).parent / "data" / "paper_table1.csv"
PITCH_UM = 500.0
SCALE = 6.0
CHIP_25MIL_UM = 635.0

GRID = np.linspace(-0.4, 0.4, 5)
UV25 = np.array([(x * 1280, y * 1024) for y in GRID for x in GRID])
FIVE = np.array([(0, 0), (-512, -409.6), (512, -409.6), (-512, 409.6), (512, 409.6)])


def table1(pitch=PITCH_UM):
    lines = [ln for ln in TABLE1.read_text().splitlines() if not ln.startswith("#")]
    assert lines[0] == "row,col,ex_um,ey_um"
    row, col, ex, ey = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]]).T
    uv = np.c_[(col - 3) * pitch / SCALE, (row - 3) * pitch / SCALE]
    e = np.c_[ex, ey]
    return uv, SCALE * uv - e, e


def rotated(uv, alpha_deg, s=SCALE):
    return s * uv @ rot2(np.radians(alpha_deg)).T


# -- the estimator on data with a known answer ------------------------------------------

@pytest.mark.parametrize("alpha", [2.78, -2.78, 0.5, -60.0, 150.0])
def test_paper_recovers_alpha_and_its_sign_without_noise(alpha):
    r = fit(FIVE, rotated(FIVE, alpha), "paper", scale_um_per_px=SCALE)
    assert r.params["alpha_deg"] == pytest.approx(alpha, abs=1e-7)
    assert r.params["k_alpha"] == pytest.approx(1 - np.cos(np.radians(alpha)), abs=1e-12)
    assert r.params["tilts_solved"] is False
    assert r.params["beta_deg"] == 0.0 and r.params["gamma_deg"] == 0.0


def test_paper_says_when_the_axes_are_mirrored():
    w = rotated(UV25, 2.78) * np.array([1.0, -1.0])
    r = fit(UV25, w, "paper", scale_um_per_px=SCALE)
    assert r.params["axes_look_mirrored"] is True
    assert any("mirrored" in x for x in r.warnings)
    assert fit(UV25, rotated(UV25, 2.78), "paper", scale_um_per_px=SCALE).params["axes_look_mirrored"] is False


def test_a_nominal_scale_error_lands_in_the_papers_alpha():
    w = rotated(UV25, 2.78)                       # true scale 6.00, nominal 6.03 (+0.5 %)
    r = fit(UV25, w, "paper", scale_um_per_px=6.03)
    expect = np.degrees(np.arccos(np.cos(np.radians(2.78)) / 1.005))
    assert r.params["alpha_deg"] == pytest.approx(expect, abs=1e-6)      # 6.36°, not 2.78°
    assert r.params["alpha_first_order_deg"] == pytest.approx(2.766, abs=1e-3)
    assert fit(UV25, w, "similarity").params["alpha_deg"] == pytest.approx(2.78, abs=1e-10)
    # the other sign of the scale error: cos alpha > 1, clipped to 0
    r = fit(UV25, w, "paper", scale_um_per_px=5.97)
    assert r.params["alpha_deg"] == 0.0
    assert any("clipped" in x for x in r.warnings)


def test_threshold_decides_whether_tilts_are_solved():
    # a 3 µm offset: alpha is untouched (symmetric grid), the residual is 3 µm everywhere
    w = rotated(UV25, 2.78) + np.array([3.0, 0.0])
    small = fit(UV25, w, "paper", scale_um_per_px=SCALE, systematic_error_um=6.0)
    assert small.params["alpha_deg"] == pytest.approx(2.78, abs=1e-9)
    assert small.params["error_after_alpha_um"] == pytest.approx(3.0, abs=1e-9)
    assert small.params["tilts_solved"] is False and small.params["gamma_deg"] == 0.0
    big = fit(UV25, w, "paper", scale_um_per_px=SCALE, systematic_error_um=1.0)
    assert big.params["tilts_solved"] is True
    # eqs. (12)-(14) on the alpha-compensated data, by hand
    a = np.radians(big.params["alpha_deg"])
    pc = SCALE * UV25 @ rot2(a).T
    ec = pc - w
    k_b = np.sum(pc[:, 0] * ec[:, 0]) / np.sum(pc[:, 0] ** 2)
    assert big.params["k_beta"] == pytest.approx(k_b, rel=1e-9)
    if k_b < 0:
        assert big.params["beta_deg"] == pytest.approx(np.degrees(np.arccos(1 / (1 - k_b))), rel=1e-9)
    else:
        assert big.params["beta_deg"] == 0.0


def test_the_papers_method_misreads_its_own_tilt_model():
    # w = diag(1, 1/cos gamma)·R(alpha)·p with gamma = 3.6° (a 0.2 % longer y axis):
    # the y stretch leaks into 1 - cos alpha, so alpha comes out 1.72°, not 2.78°
    g = np.arccos(1 / 1.002)
    w = rotated(UV25, 2.78) * np.array([1.0, 1 / np.cos(g)])
    r = fit(UV25, w, "paper", scale_um_per_px=SCALE, systematic_error_um=1.0)
    assert r.params["alpha_deg"] == pytest.approx(1.720, abs=1e-3)
    assert r.params["tilts_solved"] is True
    assert r.params["gamma_deg"] == pytest.approx(3.746, abs=1e-3)
    assert r.params["alpha_first_order_deg"] == pytest.approx(2.783, abs=1e-3)
    assert any("second order" in x for x in r.warnings)
    # the affine model reads the same data exactly
    a = fit(UV25, w, "affine").params
    assert a["alpha_deg"] == pytest.approx(2.78, abs=1e-9)
    assert a["y_scale_ratio"] == pytest.approx(1 / 1.002, rel=1e-9)   # the table y moves 0.998 per unit


def test_paper_alpha_is_far_noisier_than_the_first_order_estimate():
    rng = np.random.default_rng(11)
    pa, fo = [], []
    for _ in range(150):
        w = rotated(FIVE, 2.78) + rng.normal(0, 1.0, FIVE.shape)
        kw = dict(loo=False, robust=False, stderr=False)
        pa.append(fit(FIVE, w, "paper", scale_um_per_px=SCALE, **kw).params["alpha_deg"])
        fo.append(fit(FIVE, w, "similarity", **kw).params["alpha_deg"])
    rms = lambda a: np.sqrt(np.mean((np.array(a) - 2.78) ** 2))  # noqa: E731
    assert rms(pa) > 10 * rms(fo)


# -- Table 1 ------------------------------------------------------------------------------

def test_table1_alpha_by_each_estimator_at_the_assumed_pitch():
    uv, w, e = table1()
    paper = fit(uv, w, "paper", scale_um_per_px=SCALE)
    first = paper.params["alpha_first_order_deg"]
    assert first == pytest.approx(2.810, abs=1e-3)          # the paper reports 2.78°
    assert paper.params["alpha_deg"] == pytest.approx(5.655, abs=1e-3)
    assert paper.params["alpha_deg"] / first == pytest.approx(2.01, abs=0.01)
    # its alpha is so far off that compensating it makes the errors larger than before
    assert paper.residual_rms_um > np.sqrt(np.mean(np.sum(e ** 2, 1)))
    sim = fit(uv, w, "similarity")
    assert sim.params["alpha_deg"] == pytest.approx(2.821, abs=1e-3)
    assert sim.stderr["alpha_deg"] == pytest.approx(0.052, abs=0.002)


def test_table1_no_physical_pitch_reconciles_the_two_estimators():
    def both(pitch):
        uv, w, _ = table1(pitch)
        p = fit(uv, w, "paper", scale_um_per_px=SCALE, loo=False, stderr=False).params
        return p["alpha_deg"], p["alpha_first_order_deg"]

    # the first-order sin alpha goes as 1/pitch, the paper's 1 - cos alpha too, so the
    # angles part as 1/pitch against 1/sqrt(pitch): they meet once, at a tiny pitch
    pitches = np.geomspace(50, 3000, 40)
    gap = np.array([np.subtract(*both(p)) for p in pitches])
    meet = pitches[np.argmin(np.abs(gap))]
    assert 100 < meet < 200 < CHIP_25MIL_UM
    for p in (CHIP_25MIL_UM, 889.0, 1500.0):
        pa, fo = both(p)
        assert pa / fo > 2.2


def test_table1_affine_leaves_the_least_squares_floor():
    res = {m: fit(*table1()[:2], m) for m in ("similarity", "affine", "homography")}
    rss = {m: np.sum(r.residuals ** 2) for m, r in res.items()}
    n = 50
    # floor: 3.94 µm RMS, about 3 µm per axis, the paper's own image error budget
    assert res["affine"].residual_rms_um == pytest.approx(3.942, abs=1e-3)
    assert res["affine"].sigma_um == pytest.approx(2.97, abs=0.01)
    # the same at any pitch: the floor is a property of the data
    assert fit(*table1(900.0)[:2], "affine").residual_rms_um == pytest.approx(3.942, abs=1e-3)
    # similarity -> affine is a real improvement; affine -> homography is not
    f1 = ((rss["similarity"] - rss["affine"]) / 2) / (rss["affine"] / (n - 6))
    f2 = ((rss["affine"] - rss["homography"]) / 2) / (rss["homography"] / (n - 8))
    assert stats.f.sf(f1, 2, n - 6) < 1e-6
    assert stats.f.sf(f2, 2, n - 8) > 0.05
    assert res["affine"].loo_rms_um < res["homography"].loo_rms_um
    assert fit(*table1()[:2], "auto").model == "affine"
    # what the affine sees: about 0.35° of non-orthogonality and a 0.7 % y/x scale ratio
    assert res["affine"].params["nonorthogonality_deg"] == pytest.approx(-0.346, abs=1e-3)
    assert res["affine"].params["y_scale_ratio"] == pytest.approx(0.9926, abs=1e-4)
