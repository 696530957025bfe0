"""Choosing chips from one image: k x k spread over the field, visited in S order (the paper's Fig. 16)."""

from __future__ import annotations

import numpy as np


def s_order(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Indices ordering grid cells row by row, every other row reversed (boustrophedon)."""
    rows, cols = np.asarray(rows), np.asarray(cols)
    key_col = np.where(rows % 2 == 0, cols, -cols)
    return np.lexsort((key_col, rows))


def _available(centres, k: int, exclude: set[int] | None) -> tuple[np.ndarray, np.ndarray]:
    """The centres as (N, 2), and the indices of those not excluded; ValueError unless they
    hold k x k chips."""
    if k < 1:
        raise ValueError("the chip grid needs k >= 1")
    centres = np.asarray(centres, float).reshape(-1, 2)
    avail = np.array([i for i in range(len(centres)) if i not in (exclude or set())], int)
    if len(avail) < k * k:
        raise ValueError(f"the image shows {len(avail)} usable chips; {k} x {k} = {k * k} are needed")
    return centres, avail


def grid_chips(centres: np.ndarray, k: int, image_size: tuple[int, int], margin_px: float = 0.0,
               exclude: set[int] | None = None, field_fraction: float = 1.0) -> np.ndarray:
    """Pick k x k chips nearest to the nodes of a k x k lattice over the field, in S order.

    centres: (N, 2) pixel centres of usable chips; image_size: (width, height).
    field_fraction < 1 shrinks the lattice toward the image centre. Raises ValueError if
    the image does not hold k x k distinct chips."""
    centres, avail = _available(centres, k, exclude)
    W, H = image_size
    c = np.array([(W - 1) / 2, (H - 1) / 2])
    half = (np.array([W, H]) / 2 - margin_px) * field_fraction
    g = np.linspace(-1, 1, k) if k > 1 else np.zeros(1)
    gy, gx = np.meshgrid(g, g, indexing="ij")
    nodes = c + np.stack([gx.ravel(), gy.ravel()], 1) * half
    rows, cols = np.divmod(np.arange(k * k), k)
    chosen = np.full(k * k, -1)
    taken: set[int] = set()
    # greedy by node, nearest free chip; nodes far from any chip go last so they do not steal
    d = np.linalg.norm(centres[avail][None, :, :] - nodes[:, None, :], axis=2)
    for n in np.argsort(d.min(1)):
        for j in np.argsort(d[n]):
            if int(avail[j]) not in taken:
                chosen[n] = avail[j]
                taken.add(int(avail[j]))
                break
    return chosen[s_order(rows, cols)]


def spread_chips(centres: np.ndarray, n: int, image_size: tuple[int, int], margin_px: float = 0.0,
                 exclude: set[int] | None = None) -> np.ndarray:
    """n well-spread chips for a calibration: the field's corners and edges first, then the
    centre (rotation and scale are measured best far from the localization point)."""
    centres = np.asarray(centres, float).reshape(-1, 2)
    W, H = image_size
    c = np.array([(W - 1) / 2, (H - 1) / 2])
    half = np.array([W, H]) / 2 - margin_px
    anchors = [(-1, -1), (1, -1), (1, 1), (-1, 1), (0, 0), (0, -1), (1, 0), (0, 1), (-1, 0)]
    rng_pts = [c + np.array(a) * half for a in anchors]
    exclude = set(exclude or ())
    if len(centres) - len(exclude) < n:
        raise ValueError(f"the image shows {len(centres) - len(exclude)} usable chips; {n} are needed")
    out: list[int] = []
    k = 0
    while len(out) < n:
        target = rng_pts[k] if k < len(rng_pts) else c + (np.random.default_rng(k).uniform(-1, 1, 2) * half)
        d = np.linalg.norm(centres - target, axis=1)
        for j in np.argsort(d):
            if int(j) not in exclude and int(j) not in out:
                out.append(int(j))
                break
        k += 1
    # visit in S order by rows of the image
    pts = centres[out]
    rows = np.digitize(pts[:, 1], np.linspace(0, H, 4)[1:-1])
    order = s_order(rows, np.argsort(np.argsort(pts[:, 0])))
    return np.array(out)[order]


def far_chips(centres: np.ndarray, point, k: int, exclude: set[int] | None = None) -> np.ndarray:
    """The k x k chips farthest from the localization point (the paper's Fig. 21: a map's
    errors grow with the distance from the point, so these show the most of them), visited
    round the point, clockwise on screen from the top left: they lie on a ring, which rows
    in S order would cross from side to side. Raises ValueError if the image does not hold
    k x k chips."""
    centres, avail = _available(centres, k, exclude)
    n = k * k
    d = np.hypot(*(centres[avail] - np.asarray(point, float)).T)
    far = avail[np.argsort(-d, kind="stable")[:n]]
    dx, dy = (centres[far] - np.asarray(point, float)).T
    # image y points down: the angle grows clockwise on screen; 0 at the top-left diagonal
    turn = np.mod(np.arctan2(dy, dx) + 0.75 * np.pi, 2 * np.pi)
    return far[np.argsort(turn, kind="stable")]
