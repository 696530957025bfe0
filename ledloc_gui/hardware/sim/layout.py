"""Where each chip of the wafer lands on the sensor for a given view: the geometric truth.

Both render modes draw from this layout, and the truth written beside every simulated
frame is this layout, so the renderer and the truth cannot disagree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .optics import Projector
from .wafer import Wafer

# electrode pads in chip units (x along the width, y along the height): the P pad is a disc,
# the N pad a square; both sit off the chip centre, so a centroid is pulled and an edge fit is not
P_PAD = (-0.24, 0.02, 0.13)      # centre x, centre y, radius (fractions of width, height, min side)
N_PAD = (0.27, -0.12, 0.09)      # centre x, centre y, half side

WHOLE_MARGIN_PX = 2.0


@dataclass
class ChipLayout:
    index: np.ndarray       # (N,) index into the wafer arrays
    centre: np.ndarray      # (N, 2) pixel coordinates of the projected chip centre
    phi: np.ndarray         # (N,) image angle of the chip's width axis, radians (u toward v)
    half_w: np.ndarray      # (N,) px
    half_h: np.ndarray      # (N,) px
    corners: np.ndarray     # (N, 4, 2) px
    px_per_um: np.ndarray   # (N,) local scale
    whole: np.ndarray       # (N,) bool: the outline lies inside the frame
    notch: np.ndarray       # (N, 4): side, offset (fraction of the side), depth px, width px
    p_pad: np.ndarray       # (N, 3): centre x, y px, radius px
    n_pad: np.ndarray       # (N, 4, 2): corners px

    def __len__(self) -> int:
        return len(self.index)

    def shifted(self, dx: float, dy: float) -> "ChipLayout":
        """The same chips with pixel coordinates moved by (dx, dy): a sensor region's view."""
        d = np.array([dx, dy])
        p_pad = self.p_pad.copy()
        p_pad[:, :2] += d
        return ChipLayout(self.index, self.centre + d, self.phi, self.half_w, self.half_h, self.corners + d,
                          self.px_per_um, self.whole, self.notch, p_pad, self.n_pad + d)


def chip_layout(wafer: Wafer, proj: Projector, view_centre_um: np.ndarray) -> ChipLayout:
    """Lay out every present chip near the view centre (the wafer point on the localization point)."""
    p = proj.p
    idx = wafer.chips_near(view_centre_um, proj.field_radius_um())
    d = wafer.pos[idx] - np.asarray(view_centre_um, float)
    centre = proj.project(d) if len(idx) else np.zeros((0, 2))
    J = proj.jacobian(d) if len(idx) else np.zeros((0, 2, 2))
    th = wafer.angle_rad[idx]
    e1 = np.einsum("nij,nj->ni", J, np.stack([np.cos(th), np.sin(th)], 1))
    e2 = np.einsum("nij,nj->ni", J, np.stack([-np.sin(th), np.cos(th)], 1))
    phi = np.arctan2(e1[:, 1], e1[:, 0])
    n = np.stack([-np.sin(phi), np.cos(phi)], 1)
    W, H = wafer.size
    k1 = np.hypot(e1[:, 0], e1[:, 1])
    half_w = k1 * W / 2
    half_h = np.einsum("ni,ni->n", e2, n) * H / 2
    ax = np.stack([np.cos(phi), np.sin(phi)], 1)
    corners = np.stack([centre + sx * half_w[:, None] * ax + sy * half_h[:, None] * n
                        for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))], 1)
    lo = -0.5 + WHOLE_MARGIN_PX
    whole = ((corners[..., 0] >= lo) & (corners[..., 0] <= p.width - 0.5 - WHOLE_MARGIN_PX)
             & (corners[..., 1] >= lo) & (corners[..., 1] <= p.height - 0.5 - WHOLE_MARGIN_PX)).all(1)
    keep = ((corners[..., 0].max(1) > -5) & (corners[..., 0].min(1) < p.width + 5)
            & (corners[..., 1].max(1) > -5) & (corners[..., 1].min(1) < p.height + 5))

    notch = wafer.notch[idx].copy()
    notch[:, 2:] *= k1[:, None]
    pc = centre + (P_PAD[0] * 2 * half_w)[:, None] * ax + (P_PAD[1] * 2 * half_h)[:, None] * n
    p_pad = np.column_stack([pc, P_PAD[2] * 2 * np.minimum(half_w, half_h)])
    nc = centre + (N_PAD[0] * 2 * half_w)[:, None] * ax + (N_PAD[1] * 2 * half_h)[:, None] * n
    s = (N_PAD[2] * 2 * np.minimum(half_w, half_h))[:, None]
    n_pad = np.stack([nc + sx * s * ax + sy * s * n for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))], 1)
    sel = np.flatnonzero(keep)
    return ChipLayout(idx[sel], centre[sel], phi[sel], half_w[sel], half_h[sel], corners[sel], k1[sel],
                      whole[sel], notch[sel], p_pad[sel], n_pad[sel])


def dust_layout(wafer: Wafer, proj: Projector, view_centre_um: np.ndarray) -> np.ndarray:
    """(M, 4) dust specks in view: x px, y px, radius px, strength."""
    j = wafer.dust_near(view_centre_um, proj.field_radius_um())
    if not len(j):
        return np.zeros((0, 4))
    xy = proj.project(wafer.dust[j, :2] - np.asarray(view_centre_um, float))
    r = wafer.dust[j, 2] / proj.p.scale_um_per_px
    return np.column_stack([xy, r, wafer.dust[j, 3]])
