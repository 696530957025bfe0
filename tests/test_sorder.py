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


def test_far_chips_are_visited_round_the_point_not_across_it():
    """On a ring of chips (what the farthest ones are) each step goes to a neighbour on the
    ring: the path is once round, where rows in S order crossed the field from side to side."""
    g = np.arange(-4, 5) * 100.0
    pts = np.array([(x, y) for y in g for x in g])
    idx = far_chips(pts, (0, 0), 4)                     # the four corners, four chips each
    ring = pts[idx]
    turn = np.mod(np.arctan2(ring[:, 1], ring[:, 0]) + 0.75 * np.pi, 2 * np.pi)
    assert np.all(np.diff(turn) >= 0), "clockwise on screen (y down) from the top left"
    steps = np.hypot(*np.diff(ring, axis=0).T)
    assert steps.max() < 800, "from corner to the next corner at most, never across the field"
    assert steps.sum() < 4 * 800, "once round the square of corners"


def test_far_chips_refuse_an_image_with_too_few():
    with pytest.raises(ValueError, match="3 x 3 = 9 are needed"):
        far_chips(np.zeros((8, 2)), (0, 0), 3)
    with pytest.raises(ValueError, match="shows 8 usable chips"):
        far_chips(np.arange(20.0).reshape(10, 2), (0, 0), 3, exclude={0, 1})
