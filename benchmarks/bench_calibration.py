"""Monte Carlo benchmark of the calibration models, the paper's estimator included.

    /work/venv/bin/python benchmarks/bench_calibration.py [--trials N] [--quick] [--jobs J]

The simulated camera (the simulator's Projector: 1280 × 1024 px, 6 µm/px, alpha 2.78°,
beta 0.18°, gamma 0.60°, as in the paper) gives the true table move of every chip; the
table adds Gaussian noise σ to each component. Rows: 5 well-spread chips (the paper's
choice) or 25 in S order; σ = 1 or 2 µm; the nominal scale right or 0.5 % off (a
re-zoomed lens); a telecentric lens (no keystone) or a pinhole at 50 mm (keystone).
Each row prints, per model, the RMS error of alpha and of the scale, and the held-out
prediction error over the whole field, beside the Cramér–Rao bound of alpha and the
prediction floor of the simplest model that contains the truth.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from multiprocessing import Pool

import numpy as np

from ledloc_gui.core.calibration import (alpha_bound_rigid_deg, fit,
                                          parameter_bounds, prediction_floor_um)
from ledloc_gui.core.calibration.select import choose
from ledloc_gui.hardware.sim.optics import CameraParams, Projector

W, H, S_TRUE, ALPHA, BETA, GAMMA, D = 1280, 1024, 6.0, 2.78, 0.18, 0.60, 50_000.0
SCALE_ERROR = 0.005
MODELS = ("common", "paper", "similarity", "affine", "homography", "physical", "auto")
AUTO_FROM = ("common", "similarity", "affine", "homography")


def design(n_chips: int) -> np.ndarray:
    if n_chips == 5:     # the centre and four chips near the corners
        return np.array([(0, 0), (-0.4 * W, -0.4 * H), (0.4 * W, -0.4 * H),
                         (0.4 * W, 0.4 * H), (-0.4 * W, 0.4 * H)])
    g = np.linspace(-0.4, 0.4, 5)
    rows = [[(x * W, y * H) for x in (g if i % 2 == 0 else g[::-1])] for i, y in enumerate(g)]
    return np.array([p for r in rows for p in r])          # S order: serpentine by rows


def field_grid() -> np.ndarray:
    u, v = np.meshgrid(np.linspace(-(W - 1) / 2, (W - 1) / 2, 17), np.linspace(-(H - 1) / 2, (H - 1) / 2, 13))
    return np.c_[u.ravel(), v.ravel()]


def truth(keystone: bool):
    cp = CameraParams(width=W, height=H, scale_um_per_px=S_TRUE, alpha_deg=ALPHA, beta_deg=BETA,
                      gamma_deg=GAMMA, telecentric=not keystone, working_distance_um=D, k1=0.0)
    P = Projector(cp)
    return lambda uv: P.unproject(np.asarray(uv) + cp.centre)


def bounds(uv, field, w_true, sigma, keystone):
    """CRB of alpha (rigid nuisance s, t) and the prediction floor of the true model class."""
    crb = alpha_bound_rigid_deg(uv, S_TRUE, sigma)
    if keystone:
        name, kw = "physical", {"working_distance_um": D}
    else:
        name, kw = "similarity", {}
    ref = fit(uv, w_true, name, loo=False, robust=False, **kw)
    m = ref.map.model
    floor = prediction_floor_um(m, ref.map.theta, uv, field, sigma)
    crb_true = parameter_bounds(m, ref.map.theta, uv, sigma)["alpha_deg"]
    return crb, crb_true, floor


def run_row(job):
    n_chips, sigma, scale_err, keystone, trials, seed = job
    rng = np.random.default_rng(seed)
    uv, field = design(n_chips), field_grid()
    to_w = truth(keystone)
    w_true, w_field = to_w(uv), to_w(field)
    s_nom = S_TRUE * (1 + scale_err)
    crb, crb_true, floor = bounds(uv, field, w_true, sigma, keystone)
    da = {m: [] for m in MODELS}
    ds = {m: [] for m in MODELS}
    pe = {m: [] for m in MODELS}
    for _ in range(trials):
        w = w_true + rng.normal(0, sigma, w_true.shape)
        res = {}
        for m in MODELS[:-1]:
            kw = {"working_distance_um": D} if keystone and m in ("physical", "homography") else {}
            res[m] = fit(uv, w, m, scale_um_per_px=s_nom, robust=False, loo=False, stderr=False, **kw)
        res["auto"], _ = choose([res[m] for m in AUTO_FROM], None)
        for m, r in res.items():
            da[m].append(r.params["alpha_deg"] - ALPHA)
            ds[m].append(r.params["scale_um_per_px"] / S_TRUE - 1)
            err = r.map.pixel_to_table(field) - w_field
            pe[m].append(np.mean(np.sum(err ** 2, 1)))
    out = {m: {"alpha_rms": float(np.sqrt(np.mean(np.square(da[m])))), "alpha_bias": float(np.mean(da[m])),
               "scale_rms_ppm": float(np.sqrt(np.mean(np.square(ds[m]))) * 1e6),
               "heldout_rms": float(np.sqrt(np.mean(pe[m])))} for m in MODELS}
    return {"job": job[:4], "crb": crb, "crb_true": crb_true, "floor": floor, "models": out}


def print_table(rows, trials, seconds):
    print(f"Calibration models, Monte Carlo: {trials} trials per row, {seconds:.0f} s")
    print("alpha_true 2.78°, beta 0.18°, gamma 0.60°, s 6 µm/px, 1280 × 1024 px; "
          "CRB = Cramér–Rao bound of alpha with s and t unknown (rigid), CRB* with the true model's"
          " nuisance; floor = prediction RMS an efficient unbiased fit of the true model reaches")
    hdr = (f"{'chips':>5} {'σ µm':>4} {'s err':>5} {'keyst':>5} | {'model':<10} | {'α RMS °':>8} "
           f"{'α bias °':>9} {'CRB °':>7} {'/CRB':>6} {'CRB* °':>7} | {'s RMS ppm':>9} | "
           f"{'held-out µm':>11} {'floor µm':>8} {'/floor':>6}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        n, sig, se, ks = r["job"]
        best = min(r["models"], key=lambda m: r["models"][m]["heldout_rms"])
        for m, v in r["models"].items():
            mark = " <- best held-out" if m == best else ""
            print(f"{n:>5} {sig:>4.0f} {se * 100:>4.1f}% {'yes' if ks else 'no':>5} | {m:<10} | "
                  f"{v['alpha_rms']:>8.4f} {v['alpha_bias']:>+9.4f} {r['crb']:>7.4f} "
                  f"{v['alpha_rms'] / r['crb']:>6.2f} {r['crb_true']:>7.4f} | {v['scale_rms_ppm']:>9.0f} | "
                  f"{v['heldout_rms']:>11.3f} {r['floor']:>8.3f} {v['heldout_rms'] / r['floor']:>6.2f}{mark}")
        print()


def check_targets(rows) -> list[str]:
    fails, lines = [], []
    for r in rows:
        n, sig, se, ks = r["job"]
        tag = f"{n} chips, σ {sig:.0f} µm, s err {se * 100:.1f} %, keystone {'yes' if ks else 'no'}"
        ms = r["models"]
        best = min(ms, key=lambda m: ms[m]["heldout_rms"])
        ratio = ms[best]["heldout_rms"] / r["floor"]
        ok = ratio <= 1.1
        lines.append(f"  held-out, best model ({best}) {ratio:.2f} × floor  <= 1.1  {'ok' if ok else 'MISSED'}  [{tag}]")
        fails += [] if ok else [tag]
        if n == 5 and not ks:
            a = ms["similarity"]["alpha_rms"] / r["crb"]
            ok = a <= 1.2
            lines.append(f"  alpha, 5 chips, first-order (similarity) {a:.2f} × CRB <= 1.2  "
                         f"{'ok' if ok else 'MISSED'}  [{tag}]")
            fails += [] if ok else [tag]
    return lines, fails


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--quick", action="store_true", help="200 trials per row")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--seed", type=int, default=2026)
    a = ap.parse_args(argv)
    trials = 200 if a.quick else a.trials
    jobs = [(n, sig, se, ks, trials, a.seed + i) for i, (n, sig, se, ks) in enumerate(
        (n, sig, se, ks) for n in (5, 25) for sig in (1.0, 2.0) for se in (0.0, SCALE_ERROR)
        for ks in (False, True))]
    t0 = time.perf_counter()
    if a.jobs > 1:
        with Pool(a.jobs) as pool:
            rows = pool.map(run_row, jobs)
    else:
        rows = [run_row(j) for j in jobs]
    print_table(rows, trials, time.perf_counter() - t0)
    lines, fails = check_targets(rows)
    print("Targets:")
    print("\n".join(lines))
    crb5 = [r["crb"] for r in rows if r["job"][0] == 5 and r["job"][1] == 1.0][0]
    print(f"  CRB of alpha, 5 chips, σ 1 µm: {crb5:.4f}°")
    print("all targets met" if not fails else f"{len(fails)} target(s) missed")
    return 0 if not fails else 1


if __name__ == "__main__":
    sys.exit(main())
