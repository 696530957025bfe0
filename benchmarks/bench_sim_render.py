"""Simulated camera: fast-mode frame rate at 1280 x 1024, and the accurate mode's centre bias.

Run:  python benchmarks/bench_sim_render.py [--frames N] [--chips N]

Speed is printed as frames per second and as a ratio against the accurate renderer timed
in the same run; bias is measured against the analytic projection of each chip's outline
and printed beside its bound (0.005 px).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ledloc_gui.hardware.sim.clock import VirtualClock
from ledloc_gui.hardware.sim.render import scene_accurate
from ledloc_gui.hardware.sim.scenes import (intensity_centroid, projected_outline_centre, random_view_offsets,
                                            single_chip_station)
from ledloc_gui.hardware.sim.station import SimStation

BIAS_BOUND_PX = 0.005


def time_frames(st: SimStation, mode: str, n: int) -> float:
    st.frame(mode)  # warm-up (allocations, noise bank)
    ts = []
    for k in range(n):
        st.table.move_to(150_000 + 37.3 * (k % 7), 150_000 + 11.1 * (k % 5))
        st.table.wait_idle()
        t0 = time.perf_counter()
        st.frame(mode)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def bias(preset: str, n_chips: int) -> tuple[np.ndarray, np.ndarray, int]:
    errs = []
    rng = np.random.default_rng(0)
    per_station = 4
    for k in range(0, n_chips, per_station):
        rot = 45.0 if k % 20 == 0 else float(rng.uniform(-5, 5))
        st = single_chip_station(preset, rotation_deg=rot, seed=k)
        for off in random_view_offsets(st, per_station, k):
            view = np.asarray(st.config.wafer.centre_um) - off
            scene = scene_accurate(st.layout(view), np.zeros((0, 4)), st.camera, pads=False)
            errs.append(intensity_centroid(scene, st.camera.background) - projected_outline_centre(st, view))
    e = np.array(errs)
    return e.mean(0), np.abs(e).max(0), len(e)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--chips", type=int, default=200)
    args = ap.parse_args()

    print("Render speed, 1280 x 1024, preset default (median per frame)")
    print(f"{'mode':<10} {'ms/frame':>9} {'frames/s':>9} {'vs accurate':>12}")
    st = SimStation("default", seed=1, clock=VirtualClock())
    t_acc = time_frames(st, "accurate", max(3, args.frames // 10))
    t_fast = time_frames(st, "fast", args.frames)
    for name, t in (("accurate", t_acc), ("fast", t_fast)):
        print(f"{name:<10} {t * 1e3:9.2f} {1 / t:9.1f} {t_acc / t:11.1f}x")
    print(f"fast mode target: >= 30 frames/s -> {'met' if 1 / t_fast >= 30 else 'NOT met'}")
    print()
    print(f"Accurate-mode centre bias against the analytic projection ({args.chips} chips per row,"
          " sub-pixel positions, angles -5..5 deg and 45 deg)")
    print(f"{'preset':<9} {'bias x':>9} {'bias y':>9} {'max |ex|':>9} {'max |ey|':>9} {'bound':>7}  verdict")
    for preset in ("ideal", "default", "paper"):
        m, mx, n = bias(preset, args.chips)
        ok = np.all(np.abs(m) <= BIAS_BOUND_PX) and np.all(mx <= BIAS_BOUND_PX)
        print(f"{preset:<9} {m[0]:9.1e} {m[1]:9.1e} {mx[0]:9.1e} {mx[1]:9.1e} {BIAS_BOUND_PX:7.3f}  "
              f"{'within' if ok else 'OUTSIDE'}")


if __name__ == "__main__":
    main()
