"""Fine positioning against the image noise: one frame a check, or as many as the measured
noise calls for (PositioningSettings.frames), on the simulated station.

Run:  python benchmarks/bench_fine_positioning.py [--seeds N] [--quick] [--noise-per-tolerance K]

Each seed: a fresh station, its error budget measured (image and table repeatability), a
calibration, then S-order fine positioning of 5 x 5 chips from one image. "centred" is what
the station claims (its last check within the tolerance); "true" is the simulator's truth:
how far the chip really is from the localization point when fine positioning ends. "claims
true" is the share of the centred chips that truly are within the tolerance: the figure an
operator trusts; the true median's range over the seeds shows how much of a difference is
chance. The arms take turns going first. The table's own limit (its random error per move
and its backlash, from the simulator's settings) is printed beside: no check can centre a
chip better than the last move lands. Times are simulated seconds (moves, settling, grabs)
plus this machine's detection time.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_station import make  # noqa: E402

import ledloc_gui.core.station.positioning as positioning  # noqa: E402
from ledloc_gui.core.station.sorder import grid_chips  # noqa: E402


def s_order_run(st, sim, image_sigma_um):
    """(claimed centred, true error µm, seconds) per chip of a 5 x 5 S-order run."""
    st.settings.image_sigma_um = image_sigma_um
    pos = st.positioner()
    origin = np.asarray(st.stage.position(), float)
    _, det = pos.full_frame()
    ok = np.flatnonzero(det.usable)
    uv_all = det.centres[ok] - st.ctx.point
    out = []
    for i in grid_chips(uv_all + st.ctx.point, 5, st.camera.sensor_size, 60.0):
        t0 = st.clock.now()
        r = pos.centre(uv_all[i], origin_um=origin)
        out.append((r.success, sim.centring_error_um(), st.clock.now() - t0 + r.timings.detect_s))
    st.stage.move_to(*origin, wait=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--quick", action="store_true", help="2 seeds")
    ap.add_argument("--noise-per-tolerance", type=float, default=positioning.NOISE_PER_TOLERANCE,
                    help="frames are averaged until the image's σ is at most tolerance / this "
                         f"(default {positioning.NOISE_PER_TOLERANCE:g}, the station's)")
    a = ap.parse_args()
    positioning.NOISE_PER_TOLERANCE = a.noise_per_tolerance
    seeds = 2 if a.quick else a.seeds
    print(f"S-order fine positioning, 5 x 5 chips per seed, {seeds} seeds, at most 3 corrections a chip; "
          f"frames averaged to image σ <= tolerance / {a.noise_per_tolerance:g}")
    print(f"{'preset':<8} {'tol':>5} {'checks':<15} {'frames':>7} {'centred':>8} {'true median (seeds)':>24} "
          f"{'true p95':>9} {'claims true':>12} {'s/chip':>7}   table limit (σ per move, backlash)")
    for name, tol in (("default", 1.0), ("paper", 1.0), ("paper", 2.0)):
        rows = {"one frame": [], "by the noise": []}
        frames, sigmas = [], []
        for seed in range(seeds):
            st, sim = make(name, seed)
            st.settings.tolerance_um = tol
            b, img, _ = st.measure_budget(frames=10, returns=5)
            st.calibrate()          # saved in a scratch folder, so positioning uses it
            sigmas.append(img.sigma_um)
            # the arms take turns going first: the second runs on a table the first has moved
            arms = [("one frame", None), ("by the noise", img.sigma_um)]
            for label, sigma in arms[::(-1) ** seed]:
                rows[label].append(s_order_run(st, sim, sigma))
                if sigma is not None:
                    frames.append(st.settings.frames())
        tp = sim.config.table
        limit = f"{tp.repeatability_um / 2:.2f} µm, {tp.backlash_um:.2f} µm"
        for label, per_seed in rows.items():
            r = [chip for run in per_seed for chip in run]
            spread = [np.median([t for _, t, _ in run]) for run in per_seed]
            ok = np.array([c for c, _, _ in r], bool)
            e = np.array([t for _, t, _ in r])
            secs = np.array([s for _, _, s in r])
            fr = "1" if label == "one frame" else f"{min(frames)}-{max(frames)}"
            trust = f"{100 * np.mean(e[ok] <= tol):.0f} %" if ok.any() else "-"
            print(f"{name:<8} {tol:4.1f}  {label:<15} {fr:>7} {100 * ok.mean():6.0f} % {np.median(e):9.2f} µm "
                  f"({min(spread):.2f}-{max(spread):.2f}) {np.percentile(e, 95):6.2f} µm {trust:>12} "
                  f"{secs.mean():7.3f}   {limit}")
        print(f"{'':<8} image noise measured: σ {min(sigmas):.2f}-{max(sigmas):.2f} µm per frame and axis")


if __name__ == "__main__":
    main()
