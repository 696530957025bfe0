"""Choosing the chips of a positioning run from one image."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ledloc_gui.core.station.sorder import far_chips


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 5), st.integers(0, 40))
def test_far_chips_are_the_farthest_from_the_point_each_once(seed, k, extra):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-600, 600, (k * k + extra, 2))
    point = rng.uniform(-50, 50, 2)
    idx = far_chips(pts, point, k)
    assert len(idx) == k * k == len(set(idx.tolist()))
    d = np.hypot(*(pts - point).T)
    rest = np.setdiff1d(np.arange(len(pts)), idx)
    if len(rest):
        assert d[idx].min() >= d[rest].max()


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 5))
def test_far_chips_are_visited_in_s_order_by_bands_of_rows(seed, k):
    pts = np.random.default_rng(seed).uniform(-600, 600, (60, 2))
    idx = far_chips(pts, (0, 0), k)
    bands = pts[idx].reshape(k, k, 2)          # k bands of k chips, top down
    assert np.all(bands[:-1, :, 1].max(1) <= bands[1:, :, 1].min(1))
    dx = np.diff(bands[:, :, 0], axis=1)
    assert np.all(dx[0::2] > 0) and np.all(dx[1::2] < 0), "left to right, then back"


def test_far_chips_refuse_an_image_with_too_few():
    with pytest.raises(ValueError, match="3 x 3 = 9 are needed"):
        far_chips(np.zeros((8, 2)), (0, 0), 3)
    with pytest.raises(ValueError, match="shows 8 usable chips"):
        far_chips(np.arange(20.0).reshape(10, 2), (0, 0), 3, exclude={0, 1})
