"""Result types of chip detection. Arrays, one row per chip, so the station and the live
overlay can use them without a Python loop; ``chips()`` gives plain dicts for JSON."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# quality flags (bits of DetectionResult.flags)
PARTIAL = 1          # touches the frame (or the region of interest): never used for positioning
CHIPPED = 2          # part of an edge is missing (a notch) or hidden by something dark on it (dust);
                     # something bright on an edge takes no chip material away and is no flag
MISSHAPEN = 4        # sides not parallel or square, or size off the recipe
LOW_CONTRAST = 8     # edge contrast too low for a trustworthy sub-pixel fit
TOUCHING = 16        # one blob holding more than one chip: not split, not positioned

FLAG_NAMES = {PARTIAL: "partial", CHIPPED: "chipped", MISSHAPEN: "misshapen",
              LOW_CONTRAST: "low_contrast", TOUCHING: "touching"}


def flag_names(bits: int) -> list[str]:
    return [name for bit, name in FLAG_NAMES.items() if bits & bit]


_FIELDS = ("x", "y", "angle_deg", "width", "height", "residual", "sigma_x", "sigma_y", "contrast")


@dataclass
class DetectionResult:
    """All chips found in one frame. Pixel coordinates: the centre of the top-left pixel is (0, 0).

    ``angle_deg`` is the image angle of the chip's width axis (x toward y), in (-90, 90].
    Partial and touching chips carry their coarse (blob) geometry and NaN quality figures.
    """

    x: np.ndarray
    y: np.ndarray
    angle_deg: np.ndarray
    width: np.ndarray
    height: np.ndarray
    residual: np.ndarray        # RMS distance of the accepted edge points from the fitted sides, px
    sigma_x: np.ndarray         # standard error of the centre from the edge fits, px
    sigma_y: np.ndarray
    contrast: np.ndarray        # chip level minus background, grey levels
    flags: np.ndarray           # int bit mask (PARTIAL, CHIPPED, ...)
    image_shape: tuple[int, int] = (0, 0)
    chip_size_px: tuple[float, float] | None = None   # the size used (given or measured)
    noise_sigma: float = float("nan")                 # grey-level noise measured at the edges
    blur_px: float = float("nan")                     # edge blur σ measured (PSF only)
    gradient: np.ndarray | None = None                # lighting gradient of log level, 1/px
    warnings: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.x)

    @property
    def centres(self) -> np.ndarray:
        return np.column_stack([self.x, self.y])

    @property
    def usable(self) -> np.ndarray:
        """Chips fit for positioning: whole, single, the right shape, enough contrast. A chipped
        chip stays usable: the robust side fits leave the damaged stretch out."""
        return (self.flags & (PARTIAL | TOUCHING | MISSHAPEN | LOW_CONTRAST)) == 0

    @property
    def whole(self) -> np.ndarray:
        return (self.flags & (PARTIAL | TOUCHING)) == 0

    def chips(self) -> list[dict]:
        out = []
        for k in range(len(self)):
            d = {f: _num(getattr(self, f)[k]) for f in _FIELDS}
            d["partial"] = bool(self.flags[k] & PARTIAL)
            d["flags"] = flag_names(int(self.flags[k]))
            out.append(d)
        return out

    def nearest(self, point, usable_only: bool = True) -> int | None:
        """Index of the chip nearest to a pixel point (the localization point), or None."""
        ok = self.usable if usable_only else self.whole
        idx = np.flatnonzero(ok)
        if not len(idx):
            return None
        d = np.hypot(self.x[idx] - point[0], self.y[idx] - point[1])
        return int(idx[np.argmin(d)])

    def select(self, keep: np.ndarray) -> "DetectionResult":
        kw = {f: getattr(self, f)[keep] for f in _FIELDS}
        return DetectionResult(flags=self.flags[keep], image_shape=self.image_shape,
                               chip_size_px=self.chip_size_px, noise_sigma=self.noise_sigma,
                               blur_px=self.blur_px, gradient=self.gradient, warnings=list(self.warnings), **kw)

    @classmethod
    def empty(cls, image_shape=(0, 0), **kw) -> "DetectionResult":
        z = np.zeros(0)
        return cls(*(z for _ in _FIELDS), flags=np.zeros(0, int), image_shape=image_shape, **kw)


def _num(v) -> float | None:
    v = float(v)
    return None if not np.isfinite(v) else round(v, 5)
