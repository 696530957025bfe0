"""Accuracy of the sub-pixel chip detector against the accurate-mode simulator.

    /work/venv/bin/python benchmarks/bench_detection_accuracy.py [--quick] [--frames N]

Each condition renders frames at random table offsets (so every chip has its own sub-pixel
phase) of 25 mil chips at 10.58 µm/px (60 x 52 px), contrast 100 over a background of 50,
white noise, and compares each whole chip found with the simulator's truth. Every row
prints bias and RMS per axis beside the Cramér–Rao bound of DESIGN.md section 4, the
radial RMS and maximum error, and the angle error beside its own bound (for the whole
blurred chip, corners included: limits.crb_angle_exact_deg). The last row is
the plain OpenCV baseline (blur, Otsu, findContours, minAreaRect centre) on the nominal
condition, for scale. "notch" is the chipped flag against the truth: notched chips flagged of
notched chips found, and after "+" the chips flagged chipped without a notch (dust on an edge).

Targets (issue 4): recall 100 %, no false chips; |bias| ≤ 0.005 px; RMS ≤ 1.5 x CRB per
axis; radial RMS ≤ 0.015 px and max ≤ 0.05 px at contrast-to-noise ≥ 40; angle RMS ≤ 0.01°
(chips ≥ 50 px, contrast-to-noise ≥ 40). Where the angle's own bound is above 0.01° (CNR 40,
blur 1.2 and 1.5 for these chips) no detector can meet it; the row says so, and passes when
the angle is within 10 % of its bound.
"""

from __future__ import annotations

import argparse
import sys
import time

import cv2
import numpy as np

from ledloc_gui.core.detection import CHIPPED, crb_angle_exact_deg, crb_centre, detect
from ledloc_gui.hardware.sim.scenes import DETECTION_SCALE_UM_PER_PX, detection_station
from ledloc_gui.hardware.sim.station import SimStation


# ---- simulated scenes (shared with bench_detection_speed.py) ------------------------------
SCALE = DETECTION_SCALE_UM_PER_PX


def station(seed=0, width=1280, height=1024, wafer=None, **camera) -> SimStation:
    """A still, untilted station; camera keywords override CameraParams."""
    return detection_station(seed, width, height, wafer, **camera)


def sim_frames(st: SimStation, n: int, rng: np.random.Generator, step_um: float = 3000.0):
    """n accurate frames at random table offsets (new chips and random sub-pixel phases)."""
    c0 = np.array(st.config.wafer.centre_um, float)
    for _ in range(n):
        d = rng.uniform(-step_um, step_um, 2)
        st.table.move_to(*(c0 + d))
        st.table.wait_idle()
        yield st.frame("accurate")


def match(result, truth, tol_px: float = 3.0):
    """Pair detected whole chips with true whole chips. Returns (truth index, detection index)
    arrays of the pairs, plus the counts of missed true chips and of false detections."""
    tc = np.array([[c["x"], c["y"]] for c in truth["chips"]]).reshape(-1, 2)
    part = np.array([[c["x"], c["y"]] for c in truth["partial_chips"]]).reshape(-1, 2)
    whole = result.whole & ~(result.flags & 1).astype(bool)
    di = np.flatnonzero(whole)
    dc = result.centres[di]
    if not len(tc) or not len(dc):
        return np.zeros(0, int), np.zeros(0, int), len(tc), len(dc)
    d = np.hypot(tc[:, None, 0] - dc[None, :, 0], tc[:, None, 1] - dc[None, :, 1])
    j = np.argmin(d, 1)
    hit = d[np.arange(len(tc)), j] <= tol_px
    ti, dj = np.flatnonzero(hit), di[j[hit]]
    missed = int((~hit).sum())
    used = set(j[hit].tolist())
    false = 0
    for k, c in enumerate(dc):
        if k in used:
            continue
        # a detection on a chip the truth calls partial (cut by the border) is not a false chip
        if len(part) and np.min(np.hypot(*(part - c).T)) <= tol_px:
            continue
        false += 1
    return ti, dj, missed, false


# ---- the benchmark -----------------------------------------------------------------------

W_PX, H_PX = 635 / SCALE, 550 / SCALE
NOTCHES = dict(notched_fraction=0.10, notch_depth_um=(5.0, 3.0 * SCALE))     # up to 3 px deep

# name, camera overrides, wafer overrides
CONDITIONS = [
    ("nominal A100 σ2 blur0.9", {}, {}),
    ("angle 0° (no jitter)", {}, dict(rotation_jitter_deg=0.0)),
    ("angle 2°", {}, dict(rotation_deg=2.0)),
    ("angle 5°", {}, dict(rotation_deg=5.0)),
    ("angle 45°", {}, dict(rotation_deg=45.0)),
    ("CNR 10 (σ 10)", dict(read_noise=10.0), {}),
    ("CNR 20 (σ 5)", dict(read_noise=5.0), {}),
    ("CNR 40 (σ 2.5)", dict(read_noise=2.5), {}),
    ("CNR 100 (σ 1)", dict(read_noise=1.0), {}),
    ("blur 0.7", dict(blur_px=0.7), {}),
    ("blur 1.2", dict(blur_px=1.2), {}),
    ("blur 1.5", dict(blur_px=1.5), {}),
    ("lighting gradient 5 %", dict(lighting_gradient=(0.05, 0.05)), {}),
    ("no pads", {}, dict(pads=False)),
    ("dust 3/mm²", {}, dict(dust_per_mm2=3.0)),
    ("notches ≤3 px on 10 %", {}, NOTCHES),
    ("all: notch+dust+pads+5 %", dict(lighting_gradient=(0.05, -0.05)), dict(dust_per_mm2=3.0, **NOTCHES)),
    ("16-bit, shot noise", dict(bit_depth=16, read_noise=1.5, electrons_per_level=50.0), {}),
    ("blur 0.5 (below the spec)", dict(blur_px=0.5), {}),          # sharp optics: few samples per edge
]


def baseline_centres(img):
    b = cv2.GaussianBlur(img, (0, 0), 1.0)
    _, bw = cv2.threshold(b, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    cs, _ = cv2.findContours(bw, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return np.array([cv2.minAreaRect(c)[0] for c in cs if cv2.contourArea(c) > 500]).reshape(-1, 2)


def run_condition(cam, wafer, frames, seed, width, height, baseline=False):
    st = station(seed, width, height, wafer, **cam)
    rng = np.random.default_rng(seed)
    ex, ey, ea, flagged = [], [], [], 0
    notched = notched_flagged = false_chipped = 0
    n_true = missed = false = 0
    t_det = 0.0
    for img, truth in sim_frames(st, frames, rng):
        n_true += len(truth["chips"])
        tx = np.array([c["x"] for c in truth["chips"]])
        ty = np.array([c["y"] for c in truth["chips"]])
        ta = np.array([c["angle_deg"] for c in truth["chips"]])
        if baseline:
            c = baseline_centres(img)
            d = np.hypot(tx[:, None] - c[None, :, 0], ty[:, None] - c[None, :, 1])
            j = np.argmin(d, 1)
            hit = d[np.arange(len(tx)), j] < 3
            ex += list(c[j[hit], 0] - tx[hit])
            ey += list(c[j[hit], 1] - ty[hit])
            missed += int((~hit).sum())
            continue
        t0 = time.perf_counter()
        r = detect(img, (W_PX, H_PX))
        t_det += time.perf_counter() - t0
        ti, dj, m, f = match(r, truth)
        missed += m
        false += f
        ex += list(r.x[dj] - tx[ti])
        ey += list(r.y[dj] - ty[ti])
        d = r.angle_deg[dj] - ta[ti]
        ea += list((d + 90) % 180 - 90)
        flagged += int((r.flags[dj] != 0).sum())
        # the chipped flag against the truth: notched chips flagged, and flags on chips without a notch
        tn = np.array([c["notched"] for c in truth["chips"]], bool)[ti]
        fc = (r.flags[dj] & CHIPPED) != 0
        notched += int(tn.sum())
        notched_flagged += int((tn & fc).sum())
        false_chipped += int((~tn & fc).sum())
    cam_p = st.camera
    # the noise where the edge is, halfway between background and chip (shot noise grows with
    # the level; quantization is added by the bound itself)
    mid = 0.5 * (cam_p.chip_level + cam_p.background)
    shot = cam_p.gain * mid / cam_p.electrons_per_level if cam_p.electrons_per_level > 0 else 0.0
    return dict(ex=np.array(ex), ey=np.array(ey), ea=np.array(ea), n_true=n_true, missed=missed, false=false,
                flagged=flagged, notched=notched, notched_flagged=notched_flagged, false_chipped=false_chipped,
                contrast=cam_p.chip_level - cam_p.background,
                noise=float(np.sqrt(cam_p.read_noise ** 2 + shot)),
                read_noise=cam_p.read_noise, blur=cam_p.blur_px, bits=cam_p.bit_depth,
                angle=st.config.wafer.rotation_deg, t=t_det / max(frames, 1))


def row(name, r, baseline=False):
    ex, ey, ea = r["ex"], r["ey"], r["ea"]
    sn = r["noise"]                  # the bound at the condition's own noise at the edge
    bx, by = crb_centre(W_PX, H_PX, r["contrast"], sn, r["blur"], r["angle"], bits=r["bits"])
    # the angle's bound for the whole blurred rectangle, corners included (limits.py)
    ba = crb_angle_exact_deg(W_PX, H_PX, r["contrast"], sn, r["blur"], r["angle"], bits=r["bits"])
    n = len(ex)
    recall = 100.0 * (r["n_true"] - r["missed"]) / max(r["n_true"], 1)
    rx, ry = np.sqrt(np.mean(ex ** 2)), np.sqrt(np.mean(ey ** 2))
    rad = np.sqrt(rx ** 2 + ry ** 2)
    mx = np.hypot(ex, ey).max() if n else np.nan
    cnr = r["contrast"] / max(r["read_noise"], 1e-9)
    failed = [name for name, bad in (
        ("recall", recall < 100.0), ("false", r["false"] > 0),
        ("bias", abs(ex.mean()) > 0.005 or abs(ey.mean()) > 0.005),
        ("rms", rx > 1.5 * bx or ry > 1.5 * by),
        ("radial", cnr >= 40 and rad > 0.015), ("max", cnr >= 40 and mx > 0.05),
        ("angle", cnr >= 40 and len(ea) > 0 and np.sqrt(np.mean(ea ** 2)) > 0.01)) if bad]
    # no unbiased detector gets under the bound: where the bound itself is above the target,
    # the row says so instead of failing the detector
    beyond = "angle" in failed and ba > 0.01 and np.sqrt(np.mean(ea ** 2)) <= 1.1 * ba
    if beyond:
        failed.remove("angle")
    ok = not failed
    ang = f"{np.sqrt(np.mean(ea ** 2)):8.4f} {ba:7.4f}" if len(ea) else f"{'-':>8} {ba:7.4f}"
    verdict = "-" if baseline else ("pass" if ok else "FAIL " + ",".join(failed))
    if beyond and not baseline:
        verdict += f" (angle: its bound {ba:.4f}° is above 0.01°)"
    notch = "-" if baseline else f"{r['notched_flagged']}/{r['notched']} +{r['false_chipped']}"
    print(f"{name:<26} {n:>5} {recall:6.1f} {r['false']:>3} {r['flagged']:>4} {notch:>9} {ex.mean():+8.4f} {ey.mean():+8.4f} "
          f"{rx:7.4f} {ry:7.4f} {bx:7.4f} {by:7.4f} {max(rx / bx, ry / by):6.2f} {rad:7.4f} {mx:7.4f} {ang} "
          f"{r['t'] * 1e3:6.1f}  {verdict}")
    return ok


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 frames per condition (about 110 chips)")
    ap.add_argument("--frames", type=int, help="frames per condition (default 24: about 1,350 chips, so that an "
                    "angle RMS is known to 2 %%)")
    ap.add_argument("--size", default="640x512", help="sensor size WxH px (default 640x512)")
    args = ap.parse_args(argv)
    frames = args.frames or (2 if args.quick else 24)
    w, h = (int(v) for v in args.size.lower().split("x"))
    print(f"{frames} frames of {w}x{h} px per condition; chips {W_PX:.1f} x {H_PX:.1f} px; errors in px, angles in °")
    print(f"{'condition':<26} {'chips':>5} {'recall':>6} {'fal':>3} {'flag':>4} {'notch':>9} {'bias x':>8} {'bias y':>8} "
          f"{'rms x':>7} {'rms y':>7} {'CRB x':>7} {'CRB y':>7} {'/CRB':>6} {'radial':>7} {'max':>7} "
          f"{'ang rms':>8} {'ang CRB':>7} {'ms/fr':>6}  target")
    passed = 0
    for k, (name, cam, wafer) in enumerate(CONDITIONS):
        r = run_condition(cam, wafer, frames, 100 + k, w, h)
        passed += row(name, r)
    r = run_condition({}, {}, frames, 100, w, h, baseline=True)
    row("baseline minAreaRect", r, baseline=True)
    print(f"{passed}/{len(CONDITIONS)} conditions meet every target the physics allows (the angle target "
          f"is tested where contrast-to-noise >= 40; ang CRB is its bound for the whole blurred chip, "
          f"corners included; where that bound is above 0.01° the row says so)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
