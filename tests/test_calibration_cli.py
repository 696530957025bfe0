"""`ledloc calibrate`: the JSON contract, predictions, profiles, and bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from ledloc_gui.cli import main
from ledloc_gui.core.calibration import load_profile
from ledloc_gui.core.calibration.geometry import rot2

GRID = np.linspace(-0.4, 0.4, 5)
UV25 = np.array([(x * 1280, y * 1024) for y in GRID for x in GRID])


def write_pairs(path, uv, w, header="u_px,v_px,x_um,y_um"):
    rows = [header] + [",".join(repr(float(x)) for x in (*a, *b)) for a, b in zip(uv, w)]
    path.write_text("\n".join(rows) + "\n")
    return str(path)


@pytest.fixture
def pairs(tmp_path):
    rng = np.random.default_rng(0)
    w = 6.0 * UV25 @ rot2(np.radians(-2.5)).T + rng.normal(0, 0.5, UV25.shape)
    return write_pairs(tmp_path / "pairs.csv", UV25, w)


def run(capsys, *argv):
    try:
        code = main(["calibrate", *argv])
    except SystemExit as exc:          # argparse's own errors exit from parse_args
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def test_json_contract_and_predictions(capsys, tmp_path, pairs):
    q = tmp_path / "q.csv"
    q.write_text("u_px,v_px\n0,0\n100,-50\n")
    code, out, err = run(capsys, pairs, "--model", "similarity", "--predict", str(q), "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["model"] == "similarity"
    for k in ("alpha_deg", "beta_deg", "gamma_deg", "scale_um_per_px"):
        assert k in d["params"]
    assert d["params"]["alpha_deg"] == pytest.approx(-2.5, abs=0.01)
    assert set(d["stderr"]) >= {"alpha_deg", "scale_um_per_px"}
    for k in ("residual_rms_um", "residual_max_um", "loo_rms_um", "warnings"):
        assert k in d
    assert len(d["residuals"]) == 25 and len(d["residuals"][0]) == 2
    assert len(d["predictions"]) == 2
    expect = 6.0 * np.array([100, -50]) @ rot2(np.radians(-2.5)).T
    assert d["predictions"][1] == pytest.approx(list(expect), abs=2.0)
    # RMS is over points of |r_i|
    r = np.array(d["residuals"])
    assert d["residual_rms_um"] == pytest.approx(np.sqrt(np.mean(np.sum(r ** 2, 1))), abs=1e-5)


@pytest.mark.parametrize("model", ["common", "paper", "affine", "homography", "physical", "auto"])
def test_every_model_from_the_command_line(capsys, pairs, model):
    code, out, err = run(capsys, pairs, "--model", model, "--scale-um-per-px", "6",
                         "--systematic-error-um", "6", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["model"] in ("common", "paper", "similarity", "affine", "homography", "physical")
    assert d["params"]["alpha_deg"] == pytest.approx(-2.5, abs=0.2)
    if model == "auto":
        assert d["selection"]["method"] == "loo-budget"


def test_options_the_model_does_not_use_are_told_as_ignored(capsys, pairs):
    code, out, err = run(capsys, pairs, "--model", "affine", "--radial", "--working-distance-um", "50000", "--json")
    assert code == 0 and json.loads(out)["model"] == "affine"
    assert "--radial is for the physical and auto models; the affine model does not use it (ignored)" in err
    assert "--working-distance-um is for the homography, physical and auto models" in err
    assert err.count("\n") == 2
    code, out, err = run(capsys, pairs, "--model", "physical", "--radial", "--json")
    assert code == 0 and err == ""


def test_text_output_and_profile(capsys, tmp_path, pairs):
    prof = tmp_path / "cal.json"
    code, out, err = run(capsys, pairs, "--model", "physical", "--working-distance-um", "50000",
                         "--save-profile", str(prof))
    assert code == 0, err
    assert "alpha_deg" in out and "leave-one-out" in out
    m = load_profile(prof)
    assert m.name == "physical"
    assert m.params()["alpha_deg"] == pytest.approx(-2.5, abs=0.01)


def one_line_error(capsys, *argv):
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


@pytest.mark.parametrize("content, msg", [
    ("u,v,x,y\n1,2,3,4\n", "lacks the column(s) u_px, v_px, x_um, y_um"),
    ("u_px,v_px,x_um\n1,2,3\n", "lacks the column(s) y_um"),
    ("u_px,v_px,x_um,y_um\n", "no data rows"),
    ("", "is empty"),
    ("u_px,v_px,x_um,y_um\n0,0,0,0\n1,0,6,0\n0,1,0,nan\n", "y_um is 'nan', not a finite number"),
    ("u_px,v_px,x_um,y_um\n0,0,0,0\n1,0,6,x\n", "y_um is 'x', not a number"),
    # the line number counts the comments and blank lines too: it is the line in the file
    ("# pairs\n\nu_px,v_px,x_um,y_um\n# first\n0,0,0,0\n1,0,6,x\n", "line 6: y_um is 'x'"),
    ("u_px,v_px,x_um,y_um\n0,0,0,0\n1,0,6,0\n", "needs at least 3 points; got 2"),
    ("u_px,v_px,x_um,y_um\n0,0,0,0\n1,1,6,6\n2,2,12,12\n", "collinear"),
    # a trace of spread across a line (a thousandth of a px) would be divided by in the fit
    ("u_px,v_px,x_um,y_um\n0,0,0,0\n100,100.001,600,600\n200,200,1200,1200\n300,299.999,1800,1800\n",
     "nearly collinear: they spread"),
    ("u_px,v_px,x_um,y_um\n0,0,0,0\n1,0,6,0\n0,1,0,6\n1,0,6,0\n", "repeated"),
    ("u_px,v_px,x_um,u_px,y_um\n0,0,0,0,0\n1,0,6,1,0\n0,1,0,0,6\n", "column u_px more than once"),
    ("u_px,v_px,x_um,y_um\n0,0,0,0\n\"1,0,6,0\n0,1,0,6\n5,5,30,30\n", "line 3: a quote"),
    ("u_px,v_px,x_um,y_um\n0,0,0,0\n1e301,0,6,0\n0,1,0,6\n", "beyond any camera or table"),
    ("u_px,v_px,x_um,y_um\n0,0,0,0\n1,0,6e-300,0\n0,1,0,6e-300\n1,1,6e-300,6e-300\n", "table moves span only"),
])
def test_bad_pairs_file(capsys, tmp_path, content, msg):
    p = tmp_path / "bad.csv"
    p.write_text(content)
    err = one_line_error(capsys, str(p), "--model", "similarity")
    assert msg in err


def test_a_pairs_file_in_another_encoding_is_told_to_be_saved_as_utf8(capsys, tmp_path):
    p = tmp_path / "latin1.csv"
    p.write_bytes("# mesuré à l'atelier\nu_px,v_px,x_um,y_um\n0,0,0,0\n".encode("latin-1"))
    assert "is not UTF-8 text" in one_line_error(capsys, str(p))


def test_a_query_on_the_homographys_horizon_is_told_not_printed_as_a_number(capsys, tmp_path):
    uv = UV25 * 0.5
    w = 6.0 * uv / (1.0 + uv[:, :1] / 1000.0)          # a perspective whose horizon is u = −1000 px
    p = write_pairs(tmp_path / "persp.csv", uv, w)
    q = tmp_path / "q.csv"
    q.write_text("u_px,v_px\n-1000,0\n0,0\n")
    code, out, err = run(capsys, p, "--model", "homography", "--predict", str(q), "--json")
    assert code == 0 and "Traceback" not in err and "RuntimeWarning" not in err
    assert "QUERY.csv point(s) 1 lie on or beyond the homography map's horizon" in err
    pred = json.loads(out)["predictions"]
    assert pred[0] == [None, None] and pred[1] == pytest.approx([0, 0], abs=1e-6)


def test_bad_arguments(capsys, tmp_path, pairs):
    assert "invalid choice" in one_line_error(capsys, pairs, "--model", "spline")
    assert "--scale-um-per-px" in one_line_error(capsys, pairs, "--model", "paper")
    assert "cannot read" in one_line_error(capsys, str(tmp_path / "missing.csv"))
    assert "a device or a pipe" in one_line_error(capsys, "/dev/zero")
    assert "the path is empty" in one_line_error(capsys, pairs, "--save-profile", "")
    assert "positive" in one_line_error(capsys, pairs, "--scale-um-per-px", "-6")
    q = tmp_path / "q.csv"
    q.write_text("x,y\n1,2\n")
    assert "QUERY.csv" in one_line_error(capsys, pairs, "--predict", str(q))
    few = tmp_path / "few.csv"
    write_pairs(few, UV25[[0, 1, 5]], 6 * UV25[[0, 1, 5]])
    assert "homography model needs at least 4 points" in one_line_error(capsys, str(few), "--model",
                                                                        "homography")


def test_with_the_image_size_an_offset_outside_the_field_is_refused_by_its_number(capsys, tmp_path):
    uv = UV25.copy()
    uv[6] *= 1000                                    # a decimal slip: far outside any 1280 x 1024 field
    p = write_pairs(tmp_path / "slip.csv", uv, 6.0 * UV25)
    err = one_line_error(capsys, p, "--image-size", "1280x1024")
    assert "point 7 lies at (-256000, -204800) px" in err and "outside a 1280 x 1024 px image" in err
    code, _, _ = run(capsys, write_pairs(tmp_path / "ok.csv", UV25, 6.0 * UV25), "--image-size", "1280x1024")
    assert code == 0
    assert "beyond any camera sensor" in one_line_error(capsys, p, "--image-size", "99999999999x9")


def test_as_a_separate_process(pairs):
    out = subprocess.run([sys.executable, "-m", "ledloc_gui.cli", "calibrate", pairs, "--model",
                          "affine", "--json"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["model"] == "affine"


@pytest.mark.parametrize("scale", ["1e300", "1e-300", "1e-12", "20000"])
def test_a_scale_no_lens_gives_is_refused_and_no_profile_written(capsys, tmp_path, pairs, scale):
    prof = tmp_path / "p.json"
    code, out, err = run(capsys, pairs, "--model", "paper", "--scale-um-per-px", scale, "--save-profile", str(prof))
    assert code == 2 and not out and not prof.exists()
    assert "no pixel scale of a camera" in err and len(err.strip().splitlines()) == 1


def test_a_fit_without_a_finite_solution_is_an_error_not_nan():
    import warnings

    from ledloc_gui.core.calibration import CalibrationError, fit

    w = 6.0 * UV25 @ rot2(np.radians(-2.5)).T
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # no numpy warning on the way either
        with pytest.raises(CalibrationError, match="no finite solution .* 1e\\+300 µm/px"):
            fit(UV25, w, "paper", scale_um_per_px=1e300)
