"""Speed of the sub-pixel chip detector against the plain OpenCV baseline, in the same run.

    /work/venv/bin/python benchmarks/bench_detection_speed.py [--quick] [--stages] [--against DIR]

Baseline: Gaussian blur, Otsu, findContours, minAreaRect per contour (what a plain OpenCV
pipeline does, at about 0.4 px). Timings interleave the two (the machine is shared and
noisy) and report medians; the ratio is what the target is about (≤ 1.5 x). --stages adds
where the full detection's time goes: seeding (segmentation and blob filter), pass 1 (levels,
noise, blur, coarse lines) and pass 2 (matched filter, robust lines, rectangles).
--against DIR prints instead this detector against the one of another checkout (DIR holds
its ledloc_gui/, e.g. from `git worktree add`), interleaved, and how far their detections
differ: a change worth 0.1 ms is below the spread between separate runs on a shared
machine, not below that of interleaved calls.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time
import types

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_detection_accuracy as scenes  # noqa: E402

import ledloc_gui.core.detection as detection  # noqa: E402

from ledloc_gui.core.detection import detect, detect_near  # noqa: E402
from ledloc_gui.hardware.sim.wafer import CHIP_TYPES  # noqa: E402


def baseline(img):
    b = cv2.GaussianBlur(img, (0, 0), 1.0)
    _, bw = cv2.threshold(b, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    cs, _ = cv2.findContours(bw, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return [cv2.minAreaRect(c) for c in cs if len(c) > 4]


def interleaved(fns, reps):
    """(median, min) wall seconds of each function, calls interleaved round-robin. The minimum
    is the figure least disturbed by other work on a shared machine."""
    for f in fns:
        f()
    ts = [[] for _ in fns]
    for _ in range(reps):
        for k, f in enumerate(fns):
            t = time.perf_counter()
            f()
            ts[k].append(time.perf_counter() - t)
    return [(float(np.median(v)), float(np.min(v))) for v in ts]


def ms(t) -> str:
    """(median, min) seconds as "median/min" ms."""
    return f"{t[0] * 1e3:6.2f}/{t[1] * 1e3:6.2f}"


def stage_times(img, size, reps):
    """Median ms per frame of seeding, pass 1 and pass 2 inside detect(), timed by wrapping the
    stages' entry points in the detection package for the duration."""
    names = {"find_seeds": "seeding", "_refine": "pass 2"}
    spent = {}
    saved = {n: getattr(detection, n) for n in names}

    def timed(name, f):
        def run(*a, **k):
            t = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                spent[name] = spent.get(name, 0.0) + time.perf_counter() - t
        return run

    rows = []
    try:
        for n, f in saved.items():
            setattr(detection, n, timed(names[n], f))
        for _ in range(reps):
            spent.clear()
            t = time.perf_counter()
            detect(img, size)
            total = time.perf_counter() - t
            rows.append((spent["seeding"], total - spent["seeding"] - spent["pass 2"], spent["pass 2"], total))
    finally:
        for n, f in saved.items():
            setattr(detection, n, f)
    return [float(np.median(v)) * 1e3 for v in zip(*rows)]


def load_detection(root: str, name: str = "ledloc_other"):
    """The detection package of another checkout, imported under another name (it imports
    nothing of the project outside itself)."""
    path = os.path.join(os.path.abspath(root), "ledloc_gui", "core", "detection")
    if not os.path.isfile(os.path.join(path, "__init__.py")):
        raise SystemExit(f"--against: no ledloc_gui/core/detection in {root}")
    for part, sub in ((name, "ledloc_gui"), (name + ".core", "ledloc_gui/core")):
        pkg = types.ModuleType(part)
        pkg.__path__ = [os.path.join(os.path.abspath(root), sub)]
        sys.modules[part] = pkg
    spec = importlib.util.spec_from_file_location(name + ".core.detection", os.path.join(path, "__init__.py"),
                                                  submodule_search_locations=[path])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def compare(other, cases, reps):
    """This detector against another checkout's, interleaved, and how far their answers differ."""
    print(f"this checkout against {other.__file__}, {reps} interleaved repetitions; ms as median / minimum")
    print(f"{'frame':<20} {'baseline':>13} {'other':>13} {'this':>13} {'this - other':>13} "
          f"{'max |dxy| px':>13} {'max |da| deg':>13}")
    for name, w, h, chip in cases:
        img, truth, size, pitch = scene(w, h, chip)
        a, b = other.detect(img, size), detect(img, size)
        if len(a) == len(b):
            dxy = float(np.max(np.abs(np.r_[a.x - b.x, a.y - b.y]), initial=0.0))
            dang = float(np.max(np.abs(a.angle_deg - b.angle_deg), initial=0.0))
            diff = f"{dxy:13.2e} {dang:13.2e}"
        else:
            diff = f"{len(a)} chips against {len(b)}"
        tb, to, tt = interleaved([lambda: baseline(img), lambda: other.detect(img, size),
                                  lambda: detect(img, size)], reps)
        print(f"{name:<20} {ms(tb):>13} {ms(to):>13} {ms(tt):>13} "
              f"{(tt[0] - to[0]) * 1e3:+6.3f}/{(tt[1] - to[1]) * 1e3:+6.3f} {diff}")


def scene(width, height, chip, seed=3):
    st = scenes.station(seed, width, height, wafer=dict(chip=CHIP_TYPES[chip], dust_per_mm2=0.3,
                                                       rotation_jitter_deg=0.3))
    img, truth = st.frame("accurate")
    c = CHIP_TYPES[chip]
    return img, truth, (c.width_um / scenes.SCALE, c.height_um / scenes.SCALE), (c.pitch_x_um / scenes.SCALE,
                                                                          c.pitch_y_um / scenes.SCALE)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--stages", action="store_true", help="also print where the full detection's time goes")
    ap.add_argument("--against", metavar="DIR", help="instead of the table: this detector against the one of the checkout in DIR, interleaved")
    args = ap.parse_args(argv)
    reps = 15 if args.quick else 60
    cases = [("1280x1024, 35 mil", 1280, 1024, "35mil"), ("1280x1024, 25 mil", 1280, 1024, "25mil"),
             ("2448x2048, 35 mil", 2448, 2048, "35mil")]
    if args.against:
        compare(load_detection(args.against), cases, reps)
        return 0
    print(f"cv2 {cv2.__version__}, threads {cv2.getNumThreads()}, {reps} interleaved repetitions; "
          f"ms as median / minimum; ratios to the baseline of the same run")
    print(f"{'frame':<20} {'chips':>5} {'baseline':>13} {'full':>13} {'ratio':>11} {'no size':>13} "
          f"{'ratio':>11} {'ROI':>11}  targets: full <= 1.5 x baseline, ROI <= 2 ms")
    stages = []
    for name, w, h, chip in cases:
        img, truth, size, pitch = scene(w, h, chip)
        r = detect(img, size)
        centre = ((w - 1) / 2, (h - 1) / 2)
        tb, tf, tn, tr = interleaved([lambda: baseline(img), lambda: detect(img, size), lambda: detect(img),
                                      lambda: detect_near(img, centre, size, pitch_px=pitch,
                                                          blur_px=r.blur_px, gradient=r.gradient)], reps)
        def ratio(t):
            return f"{t[0] / tb[0]:5.2f}/{t[1] / tb[1]:5.2f}"

        print(f"{name:<20} {int(r.whole.sum()):>5} {ms(tb):>13} {ms(tf):>13} {ratio(tf):>11} {ms(tn):>13} "
              f"{ratio(tn):>11} {tr[0] * 1e3:5.2f}/{tr[1] * 1e3:5.2f}")
        if args.stages:
            st = stage_times(img, size, reps)
            stages.append(f"{name:<20} " + " ".join(f"{v:9.2f}" for v in st) + f"  (baseline {tb[0] * 1e3:.2f})")
    if args.stages:
        print(f"\nfull detection by stage, ms (medians of {reps}; 'pass 1' is what remains of the total)")
        print(f"{'frame':<20} {'seeding':>9} {'pass 1':>9} {'pass 2':>9} {'total':>9}")
        print("\n".join(stages))
    return 0


if __name__ == "__main__":
    sys.exit(main())
