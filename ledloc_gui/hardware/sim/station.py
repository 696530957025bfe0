"""The simulated station: one wafer, one table, one camera, one clock.

The camera renders what it sees at the table's *true* position. The truth (chip
positions, camera parameters, table position) is public for tests and ``--json`` output;
nothing here ever reads a calibration being estimated.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from .clock import Clock, RealClock
from .layout import ChipLayout, chip_layout, dust_layout
from .optics import CameraParams, Projector
from .presets import StationConfig, preset
from .render import FastRenderer, expose, lighting_field, scene_accurate
from .table import SimTable
from .wafer import Wafer, make_wafer

MODES = ("accurate", "fast")


class SimStation:
    def __init__(self, config: StationConfig | str = "default", seed: int = 0, clock: Clock | None = None,
                 preset_name: str | None = None):
        if isinstance(config, str):
            preset_name = config
            config = preset(config)
        self.preset_name = preset_name or "custom"
        self.config = config
        self.seed = int(seed)
        self.clock = clock or RealClock()
        ss = np.random.SeedSequence(self.seed)
        wafer_ss, table_ss, frame_ss, swap_ss = ss.spawn(4)
        self.wafer: Wafer = make_wafer(config.wafer, int(wafer_ss.generate_state(1)[0]))
        self.table = SimTable(config.table, self.clock, seed=int(table_ss.generate_state(1)[0]),
                              start_um=tuple(config.wafer.centre_um))
        self._frame_rng = np.random.default_rng(frame_ss)
        self._swap_rng = np.random.default_rng(swap_ss)
        self._lock = threading.RLock()
        self.swaps = 0
        self.frames = 0
        self._set_camera(config.camera)

    # ---- camera parameters ------------------------------------------------------------
    @property
    def camera(self) -> CameraParams:
        return self._camera

    def _set_camera(self, params: CameraParams) -> None:
        with self._lock:
            self._camera = params
            self.projector = Projector(params)
            self._light = lighting_field(params)
            self._fast = None

    def set_camera(self, **changes) -> None:
        with self._lock:   # read-modify-write: two settings changed at once must both stick
            self._set_camera(self._camera.with_(**changes))

    # ---- views ----------------------------------------------------------------------------
    def view_centre(self, t: float | None = None, vibrate: bool = True) -> np.ndarray:
        """The wafer point (table coordinates) that the localization point sees right now."""
        c = self.table.true_position(t)
        v = self._camera.vibration_um
        if vibrate and v > 0:
            c = c + self._frame_rng.normal(0.0, v, 2)
        return c

    def layout(self, view_centre: np.ndarray) -> ChipLayout:
        return chip_layout(self.wafer, self.projector, view_centre)

    def frame(self, mode: str = "accurate", roi: tuple[int, int, int, int] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Render one frame at the table's true position now; returns (image, truth).

        roi (x, y, width, height) renders only that region of the sensor, as a camera's
        region of interest does; the truth stays in full-sensor pixel coordinates."""
        if mode not in MODES:
            raise ValueError(f"unknown render mode {mode!r}; choose one of: {', '.join(MODES)}")
        with self._lock:
            t = self.clock.now()
            centre = self.view_centre(t)
            lay = self.layout(centre)
            dust = dust_layout(self.wafer, self.projector, centre)
            p = self._camera
            x0, y0, w, h = self.clip_roi(roi)
            if mode == "accurate":
                light = self._light[y0:y0 + h, x0:x0 + w]
                sub, sub_dust = (lay, dust) if roi is None else (lay.shifted(-x0, -y0), _shift_dust(dust, -x0, -y0))
                img = expose(scene_accurate(sub, sub_dust, p, self.wafer.spec.pads, (h, w)), p, self._frame_rng, light)
            else:
                if self._fast is None:
                    self._fast = FastRenderer(p, seed=int(self._frame_rng.integers(1 << 31)))
                img = self._fast.render(lay, dust, self.wafer.spec.pads)
                if roi is not None:
                    img = np.ascontiguousarray(img[y0:y0 + h, x0:x0 + w])
            self.frames += 1
            truth = self.truth(lay, centre, t, mode)
            truth["roi"] = [x0, y0, w, h]
            return img, truth

    def clip_roi(self, roi) -> tuple[int, int, int, int]:
        """A region (x, y, width, height) clipped to the sensor; the whole sensor for None."""
        p = self._camera
        if roi is None:
            return 0, 0, p.width, p.height
        x, y, w, h = (int(round(v)) for v in roi)
        x0, y0 = max(0, x), max(0, y)
        x1, y1 = min(p.width, x + w), min(p.height, y + h)
        if x1 - x0 < 1 or y1 - y0 < 1:
            raise ValueError(f"the region {tuple(roi)} lies outside the {p.width} x {p.height} sensor")
        return x0, y0, x1 - x0, y1 - y0

    def truth(self, lay: ChipLayout, centre: np.ndarray, t: float, mode: str = "accurate") -> dict[str, Any]:
        w = self.wafer
        chips, partial = [], []
        for k, i in enumerate(lay.index):
            c = {"id": int(i), "row": int(w.row[i]), "col": int(w.col[i]),
                 "x": float(lay.centre[k, 0]), "y": float(lay.centre[k, 1]),
                 "angle_deg": float(np.rad2deg(lay.phi[k])),
                 "width": float(2 * lay.half_w[k]), "height": float(2 * lay.half_h[k]),
                 "notched": bool(w.notch[i, 0] >= 0),
                 "wafer_x_um": float(w.pos[i, 0]), "wafer_y_um": float(w.pos[i, 1])}
            (chips if lay.whole[k] else partial).append(c)
        return {
            "preset": self.preset_name, "seed": self.seed, "time_s": float(t), "render_mode": mode,
            "table": {"encoder_um": [float(v) for v in self.table.encoder(t)],
                      "true_um": [float(v) for v in self.table.true_position(t)]},
            "view_centre_um": [float(centre[0]), float(centre[1])],
            "localization_point_px": [float(v) for v in self._camera.centre],
            "camera": self._camera.to_dict(),
            "wafer": {"seed": w.seed, "chip": w.spec.chip.name, "rotation_deg": w.spec.rotation_deg,
                      "swaps": self.swaps},
            "chips": chips, "partial_chips": partial,
        }

    def centring_error_um(self) -> float:
        """Truth, for benchmarks and tests: how far the chip on the localization point really is
        from it now (µm)."""
        t = self.table.true_position()
        d = self.wafer.pos[self.wafer.chips_near(t, 400.0)] - t
        return float(np.hypot(*d.T).min(initial=np.inf))

    def truth_params(self) -> dict[str, float]:
        """The calibration a perfect estimator would find (for tests and --json output)."""
        p = self._camera
        return {"alpha_deg": p.alpha_deg, "beta_deg": p.beta_deg, "gamma_deg": p.gamma_deg,
                "scale_um_per_px": p.scale_um_per_px}

    # ---- wafer swap ---------------------------------------------------------------------
    def wafer_swap(self, chip: str | None = None, max_alpha_change_deg: float = 3.0) -> dict[str, float]:
        """Load a new wafer and re-zoom the lens: alpha moves by up to a few degrees, beta and gamma
        a little, the scale by up to 2 %. Returns the changes."""
        from .wafer import CHIP_TYPES

        with self._lock:
            r = self._swap_rng
            self.swaps += 1
            spec = self.wafer.spec
            if chip is not None:
                if chip not in CHIP_TYPES:
                    raise ValueError(f"unknown chip type {chip!r}; choose one of: {', '.join(CHIP_TYPES)}")
                spec = spec.with_(chip=CHIP_TYPES[chip])
            spec = spec.with_(rotation_deg=float(r.uniform(-1.0, 1.0)))
            self.wafer = make_wafer(spec, int(r.integers(1 << 31)))
            da = float(r.uniform(0.3, 1.0) * max_alpha_change_deg * r.choice([-1, 1]))
            db, dg = (float(v) for v in r.uniform(-0.05, 0.05, 2))
            ds = float(r.uniform(-0.02, 0.02))
            p = self._camera
            self._set_camera(p.with_(alpha_deg=p.alpha_deg + da, beta_deg=p.beta_deg + db,
                                     gamma_deg=p.gamma_deg + dg, scale_um_per_px=p.scale_um_per_px * (1 + ds)))
            return {"alpha_change_deg": da, "beta_change_deg": db, "gamma_change_deg": dg,
                    "scale_change": ds}


def _shift_dust(dust: np.ndarray, dx: float, dy: float) -> np.ndarray:
    out = dust.copy()
    out[:, 0] += dx
    out[:, 1] += dy
    return out


# ---- one station per process for the plugins ---------------------------------------------
_shared: dict[str, SimStation] = {}
_shared_lock = threading.Lock()


def shared_station(preset_name: str = "default", seed: int = 0, clock: Clock | None = None,
                   key: str = "default") -> SimStation:
    """The station that the simulated camera and stage plugins share (created on first use)."""
    with _shared_lock:
        st = _shared.get(key)
        if st is None:
            st = _shared[key] = SimStation(preset_name, seed, clock)
        return st


def set_shared_station(station: SimStation | None, key: str = "default") -> SimStation | None:
    """Make station the shared one (None: none); returns the one it replaces."""
    with _shared_lock:
        before = _shared.get(key)
        if station is None:
            _shared.pop(key, None)
        else:
            _shared[key] = station
        return before
