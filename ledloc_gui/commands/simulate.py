"""``ledloc simulate``: accurate-mode frames of the simulated station, with the truth beside each."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np

from . import NotKept, UserError, why_not_written
from ..core.files import write_atomic, write_json_atomic
from ._io import count_up_to, ensure_writable_dir, output_path, seed_int


def register(sub) -> None:
    from ..hardware.sim.presets import PRESETS
    from ..hardware.sim.wafer import CHIP_TYPES

    p = sub.add_parser(
        "simulate", help="render simulated frames (PNG) with their truth (JSON)",
        description="Render accurate-mode frames of the simulated station while the table steps across "
                    "the wafer. Each frame NAME.png gets NAME.json beside it with the truth: every whole "
                    "chip in view in pixel coordinates (centre of the top-left pixel = (0, 0)), the camera "
                    "parameters and the table position.")
    p.add_argument("--preset", default="default", choices=sorted(PRESETS), help="station preset (default: default)")
    p.add_argument("--seed", type=seed_int, default=0, help="random seed; the same seed gives the same frames")
    p.add_argument("--frames", type=count_up_to(MAX_FRAMES), default=1, metavar="N", help="number of frames (default 1)")
    p.add_argument("--chip", choices=sorted(CHIP_TYPES), help="chip type on the wafer (default: the preset's)")
    p.add_argument("--mode", choices=("accurate", "fast"), default="accurate",
                   help="render mode; accurate (default) is for measurements, fast for live view")
    p.add_argument("--out", required=True, type=output_path, metavar="DIR", help="folder for the frames (created if missing)")
    p.add_argument("--json", action="store_true", help="print a JSON summary instead of one line per frame")
    p.set_defaults(func=run)


MAX_FRAMES = 10_000     # a raster of more leaves any table's travel long before


def raster_positions(centre: np.ndarray, step: np.ndarray, n: int) -> list[np.ndarray]:
    """n table positions in S order on a square-ish raster around centre."""
    cols = max(1, math.ceil(math.sqrt(n)))
    rows = math.ceil(n / cols) if n else 0
    out = []
    for r in range(rows):
        order = range(cols) if r % 2 == 0 else range(cols - 1, -1, -1)
        for c in order:
            if len(out) < n:
                off = np.array([c - (cols - 1) / 2, r - (rows - 1) / 2]) * step
                out.append(centre + off)
    return out


def _fits(st, positions) -> bool:
    """Whether every position is inside the table's travel (its bounding box's two corners are)."""
    p = np.asarray(positions)
    try:
        for q in (p.min(0), p.max(0)):
            st.table.check_travel(*q)
    except Exception:
        return False
    return True


def _fitting_raster(st, centre, step, n: int) -> list[np.ndarray]:
    """The raster of n frames, refused before any frame is written when it leaves the table's
    travel (the message says how many frames fit)."""
    positions = raster_positions(centre, step, n)
    if _fits(st, positions):
        return positions
    lo, hi = 1, n            # the raster grows with n: find the most that fit
    while lo < hi:
        mid = (lo + hi + 1) // 2
        lo, hi = (mid, hi) if _fits(st, raster_positions(centre, step, mid)) else (lo, mid - 1)
    raise UserError(f"--frames {n}: a raster of {n} frames reaches beyond the table's travel; at most {lo} fit")


def run(args) -> int:
    from ..hardware.sim.clock import VirtualClock
    from ..hardware.sim.presets import preset, with_chip
    from ..hardware.sim.station import SimStation

    out = ensure_writable_dir(args.out)
    cfg = preset(args.preset)
    if args.chip:
        cfg = with_chip(cfg, args.chip)
    st = SimStation(cfg, seed=args.seed, clock=VirtualClock(), preset_name=args.preset)
    p = st.camera
    step = np.array([p.width, p.height]) * p.scale_um_per_px * 0.6
    centre = np.asarray(cfg.wafer.centre_um, float)
    positions = _fitting_raster(st, centre, step, args.frames)
    written: list[dict] = []
    try:
        _write_frames(st, positions, out, args, written)
    except KeyboardInterrupt:
        # a folder that held an earlier run now holds some of each: say which are this run's
        _tell_stale(out, len(written), f"interrupted after {len(written)} of {len(positions)} frames")
        raise
    _tell_stale(out, len(positions))
    if args.json:
        json.dump({"preset": args.preset, "seed": args.seed, "frames": written,
                   "truth_params": st.truth_params()}, sys.stdout, indent=1)
        print()
    return 0


def _tell_stale(out: Path, n: int, why: str = "") -> None:
    """Say on stderr which frame files in out are not of this run's first n frames."""
    ours = {f"frame_{i:04d}.png" for i in range(n)}
    stale = sorted(p.name for p in out.glob("frame_*.png") if p.name not in ours)
    lead = f"{why}; " if why else "note: "
    if stale:
        print(f"ledloc simulate: {lead}{out} also holds {len(stale)} frame(s) of an earlier run "
              f"({stale[0]}{' … ' + stale[-1] if len(stale) > 1 else ''}), not of this one", file=sys.stderr)
    elif why:
        print(f"ledloc simulate: {why}", file=sys.stderr)


def _write_frames(st, positions, out: Path, args, written: list[dict]) -> None:
    """Each frame's PNG and truth, appended to written as they are made."""
    for i, pos in enumerate(positions):
        try:
            st.table.move_to(*pos)
        except Exception as exc:
            raise UserError(f"frame {i}: {exc}") from None
        st.table.wait_idle()
        img, truth = st.frame(args.mode)
        name = f"frame_{i:04d}"
        ok, png = cv2.imencode(".png", img)
        if not ok:
            raise UserError(f"could not encode frame {i} as PNG")
        truth["image"] = f"{name}.png"
        try:
            # the truth first, and taken back if the image does not follow (Ctrl-C, a full disk):
            # no frame is ever left without its truth
            write_json_atomic(out / f"{name}.json", truth)
            try:
                write_atomic(out / f"{name}.png", png.tobytes())
            except BaseException:
                # neither file of this frame: the truth just written, nor an earlier run's image
                # of the same name, which that truth replaced
                for ext in (".json", ".png"):
                    (out / f"{name}{ext}").unlink(missing_ok=True)
                raise
        except OSError as exc:
            kept = "" if not i else "; frame 0 was written" if i == 1 else f"; frames 0 to {i - 1} were written"
            raise NotKept(f"cannot write frame {i} into {str(out)!r}: {why_not_written(exc)}{kept}") from None
        written.append({"image": str(out / f"{name}.png"), "truth": str(out / f"{name}.json"),
                        "chips": len(truth["chips"]), "table_um": truth["table"]["encoder_um"]})
        if not args.json:
            print(f"{out / (name + '.png')}: {len(truth['chips'])} whole chips, table at "
                  f"X {pos[0] / 1000:.3f} mm, Y {pos[1] / 1000:.3f} mm")
