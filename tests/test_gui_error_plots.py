"""Error plots: arrow geometry, one item for all arrows, shared scale, numbers in the summary."""

import numpy as np
import pytest

from ledloc_gui.gui.error_plots import ErrorComparison, auto_scale, quiver_segments


def test_quiver_segments_draw_shaft_and_head_per_arrow():
    pos = np.array([[100.0, 200.0], [0.0, 0.0]])
    err = np.array([[3.0, -4.0], [0.0, 2.0]])
    x, y = quiver_segments(pos, err, scale=10.0)
    assert len(x) == len(y) == 2 * 6
    pts = np.stack([x, y], 1).reshape(2, 6, 2)
    # shaft from the chip to the tip, error times scale
    assert np.allclose(pts[0, 0], [100, 200]) and np.allclose(pts[0, 1], [130, 160])
    # both head strokes start at the tip and point back toward the tail
    for k in (2, 4):
        assert np.allclose(pts[0, k], [130, 160])
        back = pts[0, k + 1] - pts[0, k]
        assert np.dot(back, [-30, 40]) > 0
        assert np.hypot(*back) == pytest.approx(0.28 * 50)


def test_auto_scale_makes_the_largest_arrow_a_fifth_of_the_field():
    s = auto_scale([np.array([[1.0, 0.0]]), np.array([[0.0, 8.0]])], field_px=1280)
    assert s * 8.0 == pytest.approx(1280 / 5)
    assert auto_scale([np.zeros((3, 2))], 1000) == 1.0


def test_comparison_uses_one_item_for_all_arrows_and_one_scale(qtbot):
    w = ErrorComparison()
    qtbot.addWidget(w)
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 1280, (25, 2))
    before = rng.normal(0, 10, (25, 2))
    after = rng.normal(0, 1, (25, 2))
    w.set_runs(pos, before, pos, after, field_px=1280, budget_um=6.0)
    assert w.before.scale == w.after.scale
    arrow_items = [i for i in w.before.getPlotItem().items if i is w.before.arrows]
    assert len(arrow_items) == 1 and len(w.before.arrows.getData()[0]) == 25 * 6
    m = np.hypot(*before.T)
    assert f"max {m.max():.2f} µm" in w.summary.text()
    assert "6.00 µm" in w.summary.text()


def test_separate_scales_show_the_pattern_of_small_errors(qtbot):
    w = ErrorComparison()
    qtbot.addWidget(w)
    pos = np.array([[100.0, 100.0], [500.0, 400.0]])
    w.set_runs(pos, np.array([[20.0, 0], [0, 10.0]]), pos, np.array([[0.5, 0], [0, 0.2]]))
    assert w.before.scale == w.after.scale
    w.same_scale.setChecked(False)
    assert w.after.scale == pytest.approx(40 * w.before.scale)
    assert "arrow scales" in w.summary.text()
    w.set_runs(pos, np.array([[20.0, 0], [0, 10.0]]), names=("latest", ""))    # one run: one scale
    assert "arrow scale: 1 µm" in w.summary.text() and "arrow scales" not in w.summary.text()


@pytest.mark.parametrize("grid", [False, True])
def test_the_whole_field_stays_in_view_whatever_the_plots_shape(qtbot, grid):
    w = ErrorComparison(grid=grid)
    qtbot.addWidget(w)
    w.set_field((1280, 1024))          # set while the widget is still unshown and small
    w.show()
    for size in ((700, 700), (1400, 400), (500, 900)):
        w.resize(*size)
        qtbot.wait(50)
        for m in (w.before, w.after):
            (x0, x1), (y0, y1) = m.getPlotItem().viewRange()
            assert x0 <= 0 and x1 >= 1280 and y0 <= 0 and y1 >= 1024, (size, m.getPlotItem().viewRange())
