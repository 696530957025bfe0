"""``ledloc detect``: sub-pixel chip detection on image files."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import sys
import time

import numpy as np

from . import EXIT_BAD_INPUT, EXIT_OK, UserError
from ._io import check_input_file, not_used, positive_int, scale_um_per_px, warn_ignored


def chip_size(text: str) -> tuple[float, float]:
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*[xX,*]\s*([0-9]*\.?[0-9]+)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"{text!r} is not a chip size; give WIDTHxHEIGHT in px, e.g. 60x52")
    w, h = float(m.group(1)), float(m.group(2))
    if w < 6 or h < 6:
        raise argparse.ArgumentTypeError(f"chip size {w:g}x{h:g} px is too small to measure (at least 6x6 px)")
    return w, h


def register(sub) -> None:
    p = sub.add_parser(
        "detect", help="find every chip in images with sub-pixel precision",
        description="Find every chip in each image: centre, angle, size and quality flags, in pixel "
                    "coordinates with the centre of the top-left pixel at (0, 0). Grey (8- or 16-bit) "
                    "and colour images are accepted. An image without chips gives an empty list. With "
                    "several images, --json prints a list with one object per image.")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files (PNG, TIFF, BMP, JPEG, ...)")
    p.add_argument("--chip-size-px", type=chip_size, metavar="WxH",
                   help="chip width x height in px from the recipe (default: measured from the image)")
    p.add_argument("--repeat", type=positive_int, default=1, metavar="N",
                   help="run the detection N times on each loaded image and report the median time per frame")
    p.add_argument("--repeatability", action="store_true",
                   help="treat the images as frames of a still scene and report each chip's spread")
    p.add_argument("--scale-um-per-px", type=scale_um_per_px, metavar="S",
                   help="pixel scale, to give the repeatability spread in µm too")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


@contextlib.contextmanager
def _decoders_quiet():
    """libpng and libtiff print their own complaints about a damaged file straight to the
    process's stderr; the command says it in one line of its own, so theirs go nowhere."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
        null = os.open(os.devnull, os.O_WRONLY)
    except (OSError, ValueError):         # no real stderr (embedded, captured): nothing to quiet
        yield
        return
    try:
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def load_image(path: str) -> np.ndarray:
    from ..core.image_files import decode_image

    check_input_file(path, "the image")
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise UserError(f"cannot read {path!r}: {exc.strerror or exc}") from None
    with _decoders_quiet():
        try:
            return decode_image(data)
        except ValueError as exc:
            raise UserError(f"cannot read {path!r}: {exc}") from None


def _result_dict(path, img, res, seconds) -> dict:
    return {"image": path, "width": int(img.shape[1]), "height": int(img.shape[0]),
            "seconds_per_frame": round(seconds, 6),
            "chip_size_px": [round(v, 3) for v in res.chip_size_px] if res.chip_size_px else None,
            "chip_size_measured_px": _measured_size(res),
            "noise_sigma": _f(res.noise_sigma), "blur_px": _f(res.blur_px),
            "warnings": list(res.warnings), "chips": res.chips()}


def _measured_size(res) -> list[float] | None:
    """The median width and height of the chips fit for positioning, as measured (chip_size_px
    is the size the blobs were filtered by: the recipe's, or a rough one from the blobs)."""
    ok = res.usable
    if not ok.any():
        return None
    return [round(float(np.median(res.width[ok])), 3), round(float(np.median(res.height[ok])), 3)]


def _f(v):
    return None if v is None or not np.isfinite(v) else round(float(v), 4)


def _measure(path: str, args):
    """The image at path, its detection and the median seconds per detection; UserError when the
    file cannot be read or measured."""
    from ..core.detection import ImageError, detect

    img = load_image(path)
    times = []
    try:
        for _ in range(max(args.repeat, 1)):
            t0 = time.perf_counter()
            res = detect(img, args.chip_size_px)
            times.append(time.perf_counter() - t0)
    except (ImageError, ValueError) as exc:
        raise UserError(f"{path}: {exc}") from None
    return img, res, float(np.median(times))


def run(args) -> int:
    from ..core.detection import repeatability

    if args.scale_um_per_px is not None and not args.repeatability:
        warn_ignored("detect", not_used("scale_um_per_px", "--repeatability (the spread in µm)", "a detection"))
    out, results, failed = [], [], 0
    # several images: one that cannot be read is told and the others are measured all the same;
    # frames for --repeatability are one still scene, where a missing one spoils the whole
    each_alone = len(args.images) > 1 and not args.repeatability
    for path in args.images:
        try:
            img, res, seconds = _measure(path, args)
        except UserError as exc:
            if not each_alone:
                raise
            print(f"ledloc detect: {exc}", file=sys.stderr)
            failed += 1
            continue
        results.append(res)
        out.append(_result_dict(path, img, res, seconds))
        for w in res.warnings:
            print(f"ledloc detect: warning: {path}: {w}", file=sys.stderr)
    rep = None
    if args.repeatability:
        if len(results) < 2:
            raise UserError("--repeatability needs at least two images of the same still scene")
        sizes = sorted({(d["width"], d["height"]) for d in out})
        if len(sizes) > 1:
            raise UserError("--repeatability needs frames of one still scene, but the images differ in size ("
                            + ", ".join(f"{w} x {h} px" for w, h in sizes) + ")")
        r = repeatability(results, args.scale_um_per_px)
        rep = {"summary": r.summary(),
               "chips": [{"x": round(float(x), 4), "y": round(float(y), 4), "std_x_px": round(float(sx), 5),
                          "std_y_px": round(float(sy), 5)} for x, y, sx, sy in zip(r.x, r.y, r.std_x, r.std_y)]}
    if args.json:
        doc = out[0] if len(args.images) == 1 else out      # the shape follows what was asked
        if rep is not None:
            doc = {"images": out, "repeatability": rep}
        print(json.dumps(doc, indent=1))
        return EXIT_BAD_INPUT if failed else EXIT_OK
    for d in out:
        chips = d["chips"]
        n_part = sum(c["partial"] for c in chips)
        print(f"{d['image']}: {d['width']} x {d['height']} px, {len(chips) - n_part} whole chips, "
              f"{n_part} partial, {d['seconds_per_frame'] * 1e3:.2f} ms per frame")
        if chips:
            print(f"  {'x':>10} {'y':>10} {'angle°':>9} {'width':>8} {'height':>8}  flags")
        for c in chips:
            ang = "" if c["angle_deg"] is None else f"{c['angle_deg']:9.4f}"
            print(f"  {c['x']:10.4f} {c['y']:10.4f} {ang:>9} {c['width']:8.3f} {c['height']:8.3f}  "
                  f"{','.join(c['flags']) or '-'}")
    if rep is not None and not rep["summary"]["chips"]:
        print("repeatability: no chip was found in every frame")
    elif rep is not None:
        s = rep["summary"]
        line = f"repeatability over {s['frames']} frames, {s['chips']} chips: σx {s['std_x_px']:.4f} px, " \
               f"σy {s['std_y_px']:.4f} px, max range {s['range_max_px']:.4f} px"
        if "std_x_um" in s:
            line += f" (σx {s['std_x_um']:.3f} µm, σy {s['std_y_um']:.3f} µm)"
        print(line)
    return EXIT_BAD_INPUT if failed else EXIT_OK
