"""`ledloc calibrate PAIRS.csv`: fit a calibration model to correspondences.

PAIRS.csv has the header u_px,v_px,x_um,y_um: the chip's pixel offset from the
localization point (v down) and the table displacement that centred it.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys

import numpy as np

from ..core.model_names import MODEL_NAMES
from . import NotKept, UserError, why_not_written
from ._io import check_input_file, check_output_file, not_used, output_path, positive_float, scale_um_per_px, warn_ignored

PAIR_COLUMNS = ("u_px", "v_px", "x_um", "y_um")
QUERY_COLUMNS = ("u_px", "v_px")


MAX_VALUE = 1e9      # px or µm: a kilometre of table, a gigapixel field; beyond is a slip


def read_table(path: str, columns: tuple[str, ...], what: str) -> np.ndarray:
    """Rows of the named columns as floats; lines starting with # are comments."""
    check_input_file(path, what)
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            # kept with their numbers in the file, for the messages
            lines = [(n, ln) for n, ln in enumerate(f, start=1) if ln.strip() and not ln.lstrip().startswith("#")]
    except OSError as exc:
        raise UserError(f"cannot read {what} {path!r}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise UserError(f"{what} {path!r} is not UTF-8 text (a binary file, or text in another encoding: "
                        "save it as UTF-8 CSV)") from None
    if not lines:
        raise UserError(f"{what} {path!r} is empty; expected the header {','.join(columns)}")
    numbers = [n for n, _ in lines]
    reader = csv.reader(ln for _, ln in lines)
    header = [h.strip() for h in next(reader)]
    missing = [c for c in columns if c not in header]
    if missing:
        raise UserError(f"{what} {path!r} lacks the column(s) {', '.join(missing)} "
                        f"(found: {','.join(header) or 'nothing'}; expected the header {','.join(columns)})")
    twice = [c for c in columns if header.count(c) > 1]
    if twice:
        raise UserError(f"{what} {path!r} has the column {twice[0]} more than once; keep one")
    idx = [header.index(c) for c in columns]
    rows = []
    for n, rec in zip(numbers[1:], reader):
        if not any(x.strip() for x in rec):
            continue
        if any("\n" in x for x in rec):        # the reader ran on past the line's end
            raise UserError(f"{what} {path!r} line {n}: a quote (\") is opened and never closed")
        vals = []
        for c, i in zip(columns, idx):
            text = rec[i].strip() if i < len(rec) else ""
            try:
                v = float(text)
            except ValueError:
                raise UserError(f"{what} {path!r} line {n}: {c} is {text!r}, not a number") from None
            if not math.isfinite(v):
                raise UserError(f"{what} {path!r} line {n}: {c} is {text!r}, not a finite number")
            if abs(v) > MAX_VALUE:
                raise UserError(f"{what} {path!r} line {n}: {c} is {text}, beyond any camera or table "
                                f"(at most {MAX_VALUE:g} px or µm)")
            vals.append(v)
        rows.append(vals)
    if not rows:
        raise UserError(f"{what} {path!r} has a header but no data rows")
    return np.array(rows, float)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not WIDTHxHEIGHT, e.g. 1280x1024") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: width and height must be positive")
    if max(w, h) > MAX_SENSOR_PX:
        raise argparse.ArgumentTypeError(f"{text!r}: beyond any camera sensor (at most {MAX_SENSOR_PX} px a side)")
    return w, h


MAX_SENSOR_PX = 100_000


def register(subparsers) -> None:
    p = subparsers.add_parser("calibrate", help="fit the pixel-to-table calibration to correspondences",
                              description=__doc__)
    p.add_argument("pairs", metavar="PAIRS.csv", help="header u_px,v_px,x_um,y_um")
    p.add_argument("--model", default="auto", choices=MODEL_NAMES, help="default: auto")
    p.add_argument("--scale-um-per-px", type=scale_um_per_px, metavar="S",
                   help="nominal pixel scale (needed by common and paper)")
    p.add_argument("--systematic-error-um", type=positive_float, metavar="E",
                   help="error budget; auto picks the simplest model whose leave-one-out RMS fits it")
    p.add_argument("--working-distance-um", type=positive_float, metavar="D",
                   help="entocentric lens: tilts read from perspective (physical, homography)")
    p.add_argument("--image-size", type=_size, metavar="WxH",
                   help="sensor size in px, for the field edge and the distortion radius")
    p.add_argument("--radial", action="store_true", help="physical: fit radial distortion k1")
    p.add_argument("--predict", metavar="QUERY.csv", help="header u_px,v_px: print the table moves")
    p.add_argument("--save-profile", type=output_path, metavar="PROFILE.json", help="write the calibration profile")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


# options of some models only (auto may choose any of them): given to another, told as ignored
FOR_MODELS = {"scale_um_per_px": ("common", "paper", "auto"), "working_distance_um": ("homography", "physical", "auto"),
              "radial": ("physical", "auto")}


def _check_in_field(uv: np.ndarray, size) -> None:
    """Pixel offsets from a localization point inside a W x H image are below W and H: one
    beyond is a typing slip (a misplaced decimal point), refused with its number."""
    W, H = size
    bad = np.flatnonzero((np.abs(uv[:, 0]) > W - 1) | (np.abs(uv[:, 1]) > H - 1))
    if len(bad):
        i = int(bad[0])
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        raise UserError(f"point {i + 1}{more} lies at ({uv[i, 0]:g}, {uv[i, 1]:g}) px from the localization point, "
                        f"outside a {W} x {H} px image (--image-size): check its u_px, v_px")


def run(args) -> int:
    from ..core.calibration import CalibrationError, fit, result_dict, save_profile
    from ..core.calibration.report import result_text
    from ..core.words import listing

    for dest, models in FOR_MODELS.items():
        if getattr(args, dest) not in (None, False) and args.model not in models:
            warn_ignored("calibrate", not_used(dest, f"the {listing(models)} models", f"the {args.model} model"))
    data = read_table(args.pairs, PAIR_COLUMNS, "PAIRS.csv")
    query = read_table(args.predict, QUERY_COLUMNS, "QUERY.csv") if args.predict else None
    if args.image_size is not None:
        _check_in_field(data[:, :2], args.image_size)
    if args.save_profile:
        check_output_file(args.save_profile, "--save-profile")
    if args.model in ("common", "paper") and args.scale_um_per_px is None:
        raise UserError(f"the {args.model} model needs the nominal scale: give --scale-um-per-px")
    try:
        res = fit(data[:, :2], data[:, 2:], args.model, scale_um_per_px=args.scale_um_per_px,
                  systematic_error_um=args.systematic_error_um,
                  working_distance_um=args.working_distance_um, radial=args.radial,
                  image_size=args.image_size)
    except CalibrationError as exc:
        raise UserError(str(exc)) from None
    pred = None
    if query is not None:
        with np.errstate(all="ignore"):     # a point on a homography's horizon maps to infinity: told below
            pred = res.map.pixel_to_table(query)
        off = np.flatnonzero(~np.isfinite(pred).all(1) | (np.abs(pred) > MAX_VALUE).any(1))
        if len(off):
            rows = ", ".join(str(i + 1) for i in off[:10]) + (" …" if len(off) > 10 else "")
            print(f"ledloc calibrate: warning: QUERY.csv point(s) {rows} lie on or beyond the {res.map.model.name} "
                  "map's horizon: no table move reaches them (their predictions are not numbers)", file=sys.stderr)
            pred[off] = np.nan
    lost = None
    if args.save_profile:
        try:
            save_profile(args.save_profile, res)
        except OSError as exc:
            lost = f"the profile could not be written to {args.save_profile!r}: {why_not_written(exc)}"
    if args.json:
        print(json.dumps(result_dict(res, pred), indent=1, ensure_ascii=False))
    else:
        print(result_text(res, pred))
    if lost:                 # the fit is above all the same; its file is what was not kept
        raise NotKept(lost)
    return 0
