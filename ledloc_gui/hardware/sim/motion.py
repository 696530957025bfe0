"""Trapezoidal straight-line motion segments for the simulated table.

A segment starts at ``p0`` moving along the unit vector ``u`` at speed ``v0``,
accelerates at ``accel`` to at most ``vmax``, cruises, and decelerates to rest after
``length`` µm. Stopping mid-move is a new segment from the current state whose length is
the braking distance, so a halt is as physical as a move.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..stage import move_time  # noqa: F401  (the simulator's moves follow the same profile)


@dataclass
class Segment:
    p0: np.ndarray
    u: np.ndarray
    length: float
    t0: float
    v0: float
    vmax: float
    accel: float

    def __post_init__(self):
        a, v0, L = self.accel, self.v0, self.length
        vmax = max(self.vmax, v0)
        if L <= 0:
            self.vp, self.decel, self.ta, self.tc, self.td, self.dc = 0.0, a, 0.0, 0.0, 0.0, 0.0
            return
        if v0 * v0 / (2 * a) > L:
            # too short to brake at the nominal rate: brake harder, never overshoot
            self.vp, self.decel = v0, v0 * v0 / (2 * L)
        elif (vmax ** 2 - v0 ** 2) / (2 * a) + vmax ** 2 / (2 * a) <= L:
            self.vp, self.decel = vmax, a
        else:
            self.vp, self.decel = math.sqrt((2 * a * L + v0 * v0) / 2), a
        self.ta = (self.vp - v0) / a
        d_acc = (self.vp ** 2 - v0 ** 2) / (2 * a)
        d_dec = self.vp ** 2 / (2 * self.decel)
        self.dc = max(0.0, L - d_acc - d_dec)
        self.tc = self.dc / self.vp if self.vp > 0 else 0.0
        self.td = self.vp / self.decel if self.decel > 0 else 0.0

    @property
    def duration(self) -> float:
        return self.ta + self.tc + self.td

    @property
    def t_end(self) -> float:
        return self.t0 + self.duration

    @property
    def end(self) -> np.ndarray:
        return self.p0 + self.u * self.length

    def s_v(self, t: float) -> tuple[float, float]:
        """Distance travelled and speed at absolute time t."""
        tau = t - self.t0
        if tau <= 0:
            return 0.0, self.v0
        a, v0, vp = self.accel, self.v0, self.vp
        if tau < self.ta:
            return v0 * tau + 0.5 * a * tau * tau, v0 + a * tau
        s_a = (vp * vp - v0 * v0) / (2 * a)
        tau -= self.ta
        if tau < self.tc:
            return s_a + vp * tau, vp
        tau -= self.tc
        if tau < self.td:
            return s_a + self.dc + vp * tau - 0.5 * self.decel * tau * tau, vp - self.decel * tau
        return self.length, 0.0

    def position(self, t: float) -> np.ndarray:
        s, _ = self.s_v(t)
        return self.p0 + self.u * s

    def progress(self, t: float) -> float:
        if self.length <= 0:
            return 1.0
        return self.s_v(t)[0] / self.length
