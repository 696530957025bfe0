"""Recipes (a chip type and its settings) and the calibration profiles kept for each.

Profiles live in the user's data folder, one file per calibration, with a pointer to the
active one; every write is atomic, so the previous good profile survives any failure.
"""

from __future__ import annotations

import json
import os
import re
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from .calibration import CalibrationMap, load_profile, profile_dict
from .detection import MIN_CHIP_PX
from .files import write_atomic, write_json_atomic
from .settings import data_dir

DEFAULT_SYSTEMATIC_ERROR_UM = 6.0   # the paper's figure, used until the station has measured its own
MAX_TOLERANCE_UM = 1000.0           # a positioning tolerance beyond this is a typing slip (mm for µm)


# what a recipe's numbers may be: (lowest, highest, required); beyond them a number is a typing
# slip (mm for µm), and NaN or a negative figure would spoil the budget or the camera silently
RANGES = {"chip_width_um": (0, 50_000, True), "chip_height_um": (0, 50_000, True),
           "pitch_x_um": (0, 50_000, True), "pitch_y_um": (0, 50_000, True),
           "nominal_scale_um_per_px": (0, 1000, True), "systematic_error_um": (0, 1000, False),
           "table_accuracy_um": (0, 1000, True), "positioning_tolerance_um": (0, MAX_TOLERANCE_UM, True),
           "exposure_ms": (0, 10_000, False), "gain": (0, 1000, False)}
_ZERO_ALLOWED = {"table_accuracy_um", "gain"}      # an ideal table; no amplification
_LABELS = {"chip_width_um": "chip width", "chip_height_um": "chip height", "pitch_x_um": "pitch in x",
           "pitch_y_um": "pitch in y", "nominal_scale_um_per_px": "lens scale",
           "systematic_error_um": "systematic error", "table_accuracy_um": "table accuracy",
           "positioning_tolerance_um": "positioning tolerance", "exposure_ms": "exposure", "gain": "gain"}
_UNITS = {"nominal_scale_um_per_px": "µm/px", "exposure_ms": "ms", "gain": "×"}


@dataclass(frozen=True)
class Recipe:
    name: str
    chip_width_um: float
    chip_height_um: float
    pitch_x_um: float
    pitch_y_um: float
    nominal_scale_um_per_px: float = 10.0
    systematic_error_um: float | None = None      # measured error budget; None until measured
    table_accuracy_um: float = 1.0                # from the table's data sheet
    positioning_tolerance_um: float = 1.0         # fine positioning ends when the chip is this close
    exposure_ms: float | None = None              # lighting: camera settings for this chip type
    gain: float | None = None

    def __post_init__(self):
        problems = []
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9 _.+-]{0,63}", self.name or ""):
            problems.append("a name: letters, digits, spaces, '.', '_', '+' or '-', at most 64, "
                            "starting with a letter or digit")
        for k, (lo, hi, required) in RANGES.items():
            v = getattr(self, k)
            if v is None and not required:
                continue
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v == v and
                    (v > lo if k not in _ZERO_ALLOWED else v >= lo) and v <= hi):
                low = f"{lo:g} or more" if k in _ZERO_ALLOWED else f"above {lo:g}"
                problems.append(f"a {_LABELS[k]} {low} and at most {hi:g} {_UNITS.get(k, 'µm')} (not {v!r})")
        if not problems and (self.pitch_x_um <= self.chip_width_um or self.pitch_y_um <= self.chip_height_um):
            problems.append("a pitch larger than the chip (chips cannot overlap)")
        if not problems:
            w, h = self.chip_size_px()
            if min(w, h) < MIN_CHIP_PX:     # the detector cannot measure it: a size in mm for µm?
                problems.append(f"a chip of at least {MIN_CHIP_PX} px at the lens scale (this one is "
                                f"{w:.3g} x {h:.3g} px at {self.nominal_scale_um_per_px:g} µm/px)")
        if problems:
            raise ValueError(f"recipe {self.name!r} needs " + "; ".join(problems))

    @property
    def budget_um(self) -> float:
        return self.systematic_error_um if self.systematic_error_um else DEFAULT_SYSTEMATIC_ERROR_UM

    def chip_size_px(self, scale: float | None = None) -> tuple[float, float]:
        s = scale or self.nominal_scale_um_per_px
        return self.chip_width_um / s, self.chip_height_um / s

    def pitch_px(self, scale: float | None = None) -> tuple[float, float]:
        s = scale or self.nominal_scale_um_per_px
        return self.pitch_x_um / s, self.pitch_y_um / s

    def with_(self, **kw) -> "Recipe":
        return replace(self, **kw)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Any) -> "Recipe":
        """A recipe from its dict; raises ValueError saying what is wrong or missing."""
        if not isinstance(d, dict):
            raise ValueError("a recipe must be an object of named values")
        known = {f for f in cls.__dataclass_fields__}
        missing = [k for k in ("name", "chip_width_um", "chip_height_um", "pitch_x_um", "pitch_y_um") if k not in d]
        if missing:
            raise ValueError(f"the recipe lacks {', '.join(missing)}")
        kw = {}
        for k, v in d.items():
            if k not in known:
                continue
            if k == "name":
                if not isinstance(v, str):
                    raise ValueError("the recipe name must be text")
            elif v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise ValueError(f"{k} must be a number, not {v!r}")
            kw[k] = float(v) if isinstance(v, int) and k != "name" else v
        return cls(**kw)


SHIPPED = {
    "25mil": Recipe("25mil", 635.0, 550.0, 760.0, 680.0),
    "35mil": Recipe("35mil", 889.0, 760.0, 1020.0, 890.0),
}


class ProfileStore:
    """Calibration profiles of one recipe: profiles/<recipe>/<stamp>.json and active.json."""

    def __init__(self, recipe: str, root: Path | None = None):
        self.dir = (root or data_dir() / "profiles") / recipe

    @property
    def active_path(self) -> Path:
        return self.dir / "active.json"

    def save(self, result_or_map, note: str = "", verification: dict | None = None) -> Path:
        self.dir.mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        path = self.dir / f"{stamp}.json"
        n = 1
        while path.exists():
            path = self.dir / f"{stamp}-{n}.json"
            n += 1
        d = profile_dict(result_or_map, note)
        if verification is not None:
            d["verification"] = verification
        write_json_atomic(path, d)
        if self.active_problem():                   # damaged as load_active sees it: kept aside
            _set_aside(self.active_path)
        write_json_atomic(self.active_path, {"active": path.name, "saved": time.time()})
        return path

    def active_file(self) -> Path | None:
        try:
            name = json.loads(self.active_path.read_text())["active"]
        except (OSError, ValueError, KeyError, TypeError):
            return None
        p = self.dir / name
        return p if p.exists() else None

    def load_active(self) -> CalibrationMap | None:
        """The active profile; None when there is none yet. Raises ValueError when active.json is
        there but damaged, or names a profile that is gone: the caller says so."""
        damaged = self.active_problem()
        if damaged:
            raise ValueError(damaged)
        p = self.active_file()
        return load_profile(p) if p else None

    def active_problem(self) -> str | None:
        """What is wrong with an active.json that is there but names no profile (None: no file,
        or a good one)."""
        if self.active_path.exists() and self.active_file() is None:
            return (f"{self.active_path} is damaged or names a profile that is not there; it and the profiles "
                    "beside it are left as they are")
        return None

    @property
    def budget_path(self) -> Path:
        return self.dir / "budget.json"

    def save_budget(self, budget: dict) -> None:
        """The error budget measured on this station for this recipe (the systematic error)."""
        self.dir.mkdir(parents=True, exist_ok=True)
        if self.budget_problem():                   # damaged as load_budget sees it: kept aside
            _set_aside(self.budget_path)
        write_json_atomic(self.budget_path, {**budget, "saved": time.time()})

    def load_budget(self) -> float | None:
        return self.budget_figure("systematic_error_um")

    def budget_figure(self, key: str) -> float | None:
        """One positive figure of the measured budget (None when not measured, or damaged)."""
        try:
            v = float(json.loads(self.budget_path.read_text())[key])
        except (OSError, ValueError, KeyError, TypeError):
            return None
        return v if v > 0 and v == v and v != float("inf") else None

    def budget_problem(self) -> str | None:
        """What is wrong with a budget file that is there but gives no budget (None: no file,
        or a good one)."""
        if self.budget_path.exists() and self.load_budget() is None:
            return f"{self.budget_path} is damaged (no positive systematic_error_um in it); it is left as it is"
        return None

    def follow(self, src: "ProfileStore") -> list[str]:
        """Take src's active profile and budget, unless this store has its own (calibrated or
        measured here since): a swapped wafer starts from the calibration the station had before
        the swap. What could not be done, in words."""
        problems = []
        self.dir.mkdir(parents=True, exist_ok=True)
        if _copied(self.active_path):
            active = src.active_file()
            try:
                if active is not None:
                    write_atomic(self.dir / active.name, active.read_bytes())
                    write_json_atomic(self.active_path, {"active": active.name, "inherited_from": str(src.dir)})
                elif self.active_path.exists():
                    self.active_path.unlink()    # src has none any more: nor has this store
            except OSError as exc:
                now = "the profile already there" if self.active_file() is not None else "the nominal scale"
                problems.append(f"The profile from before the wafer swap could not be copied to {self.dir} "
                                f"({exc.strerror or exc}); the swapped station positions with {now}.")
        if _copied(self.budget_path):
            try:
                if src.budget_path.exists():
                    budget = json.loads(src.budget_path.read_text())
                    write_json_atomic(self.budget_path, {**budget, "inherited_from": str(src.dir)})
                elif self.budget_path.exists():
                    self.budget_path.unlink()
            except (OSError, ValueError, TypeError) as exc:
                problems.append(f"The error budget from before the wafer swap could not be copied to {self.dir} "
                                f"({getattr(exc, 'strerror', None) or exc}).")
        return problems

    def history(self) -> list[Path]:
        return sorted(p for p in self.dir.glob("*.json")
                      if p.name not in ("active.json", "budget.json")) if self.dir.exists() else []


def _set_aside(path: Path) -> None:
    os.replace(path, path.with_name(f"{path.name}.damaged-{time.strftime('%Y%m%d-%H%M%S')}"))


def _copied(path: Path) -> bool:
    """Whether path is missing or a copy ProfileStore.follow made (not saved by this store since)."""
    try:
        return "inherited_from" in json.loads(path.read_text())
    except (OSError, ValueError, TypeError):
        return True
