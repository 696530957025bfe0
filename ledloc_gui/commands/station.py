"""``ledloc station``: calibrate, position, measure repeatability and the error budget, headless."""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import numpy as np

from ..core.words import listing, plural
from . import EXIT_CODES_HELP, EXIT_FAULT, EXIT_MISSED, EXIT_OK, NotKept, UserError, why_not_written
from ._io import (DEFAULT_BAUD, baud_rate, check_output_file, check_port, halt_table, interval_s, not_used, output_path, positive_float,
                  name_text, positive_int, seed_int, warn_ignored)

ACTIONS = ("calibrate", "position", "repeatability", "budget", "record")
DEFAULT_PRESET, DEFAULT_SEED = "default", 0     # the simulated station's (told as ignored on hardware)
TABLE_JOBS = ("calibrate", "position", "budget")    # the actions that move the table by what the camera sees
# options of some actions only: given to another one they are told as ignored (a script may pass
# one set of options to every action), and the ones about files are refused
REFUSED_ELSEWHERE = ("pairs_out", "out", "every")
FOR_ACTIONS = {"chips": ("calibrate", "position"), "method": ("calibrate",), "model": ("calibrate",),
               "no_save": ("calibrate",), "pairs_out": ("calibrate",), "returns": ("budget",),
               "frames": ("repeatability", "budget", "record"), "tolerance_um": TABLE_JOBS,
               "out": ("record",), "every": ("record",), "far": ("position",)}


def register(sub) -> None:
    from ..core.model_names import MODEL_NAMES
    from ..hardware.sim.presets import PRESETS
    from ..hardware.sim.wafer import CHIP_TYPES
    from ..core.station.analysis import STILL_FRAMES

    p = sub.add_parser(
        "station", help="run the station: calibrate | position | repeatability | budget | record",
        description="Run the station's jobs on the simulated station (the default) or on hardware. "
                    "calibrate: the two-step flow (solve alpha, verify against the systematic error, "
                    "solve the tilts only if needed, verify again) and save the profile for the recipe. "
                    "position: S-order positioning of k x k chips from one image, printing the error map. "
                    "repeatability: N still frames. budget: image and table repeatability and the "
                    "systematic error they give. record: N frames into a new folder (--out), with "
                    "the table position of each, for the image-folder camera to replay. "
                    "Every calibrate, position, repeatability and budget run is recorded in the results store. "
                    "Each call is a fresh process: on the simulated station the same seed gives the "
                    "same station, and profiles saved by calibrate are used by later calls.",
        epilog=EXIT_CODES_HELP)
    p.add_argument("action", choices=ACTIONS)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--sim", action="store_true", help="use the simulated station (default)")
    g.add_argument("--camera", metavar="NAME", help="camera plugin (see ledloc cameras)")
    p.add_argument("--camera-options", default="", metavar="K=V,...", help="options of the camera plugin")
    p.add_argument("--port", metavar="URL", help="serial port of the motion controller (GRBL)")
    p.add_argument("--baud", type=baud_rate, default=DEFAULT_BAUD, help=f"baud rate (default {DEFAULT_BAUD})")
    p.add_argument("--preset", default=DEFAULT_PRESET, choices=sorted(PRESETS), help="simulated station preset")
    p.add_argument("--seed", type=seed_int, default=DEFAULT_SEED, help="simulated station seed")
    p.add_argument("--wafer-swap", action="store_true",
                   help="simulated station: swap the wafer and re-zoom first (the swapped station keeps "
                        "profiles of its own, starting from the one before the swap)")
    p.add_argument("--chip", choices=sorted(CHIP_TYPES),
                   help="simulated station: the chip type on the wafer (default: the preset's); with "
                        "--wafer-swap, the chip type of the new wafer (the paper's Fig. 20: 35mil)")
    p.add_argument("--recipe", type=name_text, metavar="NAME", help="chip type (default: the wafer's, 25mil or 35mil)")
    p.add_argument("--chips", type=positive_int, metavar="N",
                   help="calibrate: chips to collect (default 5; a guide chip near the centre may be added "
                        "first when the camera's turn is not known yet); position: chips in a square grid (default 25)")
    p.add_argument("--far", action="store_true",
                   help="position: the chips farthest from the localization point instead of a grid over "
                        "the field (the paper's Fig. 21: a map's errors grow with that distance)")
    p.add_argument("--method", choices=("chips", "track"), default="chips",
                   help="calibrate: centre chips of one image, or track one chip over known table steps")
    p.add_argument("--model", default="auto", choices=[m for m in MODEL_NAMES if m not in ("common", "paper")],
                   help="calibrate: the full model for step 2, used only if step 1 misses the budget")
    p.add_argument("--frames", type=positive_int, default=STILL_FRAMES,
                   help=f"repeatability/budget: still frames; record: frames (default {STILL_FRAMES})")
    p.add_argument("--returns", type=positive_int, default=10, help="budget: out-and-back moves")
    p.add_argument("--tolerance-um", type=positive_float, metavar="T",
                   help="fine positioning ends when the chip is within T µm (default: the recipe's)")
    p.add_argument("--no-save", action="store_true", help="calibrate: do not save the profile")
    p.add_argument("--pairs-out", type=output_path, metavar="FILE",
                   help="calibrate: write every correspondence the flow measured (its chips and the "
                        "verifications') as PAIRS.csv, for `ledloc calibrate FILE --model paper|common|...`")
    p.add_argument("--out", type=output_path, metavar="DIR",
                   help="record: the folder for the frames (new, or without a recording in it)")
    p.add_argument("--every", type=interval_s, default=0.0, metavar="S",
                   help="record: one frame every S seconds (default 0: every frame)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run, option_defaults={d: p.get_default(d) for d in FOR_ACTIONS})


def _not_for_this_action(args) -> tuple[str | None, list[str]]:
    """Options given that the action does not use: the first of them to refuse (or None), and
    the ones to tell as ignored."""
    refuse, ignored = None, []
    for dest, actions in FOR_ACTIONS.items():
        if args.action not in actions and getattr(args, dest) != args.option_defaults[dest]:
            text = not_used(dest, listing(actions), args.action)
            if dest in REFUSED_ELSEWHERE:
                refuse = refuse or text
            else:
                ignored.append(text)
    return refuse, ignored


def _not_for_this_station(args, sim: bool) -> list[str]:
    """Options of the simulated station given for hardware, or of hardware for the simulator."""
    if sim:
        out = [not_used("baud", "a controller on a serial port (--port)", "the simulated station")] \
            if args.baud != DEFAULT_BAUD else []
        if args.camera_options.strip():
            out.append(not_used("camera_options", "a camera plugin (--camera NAME)", "the simulated camera"))
        return out
    return [not_used(dest, "the simulated station", "a station on hardware")
            for dest, default in (("preset", DEFAULT_PRESET), ("seed", DEFAULT_SEED)) if getattr(args, dest) != default]


def _open(args):
    from ..core.recipes import MAX_TOLERANCE_UM
    from ..core.settings import parse_options
    from ..hardware.devices import open_devices
    from ..hardware.sim.clock import RealClock, VirtualClock
    from ..station_setup import build_station

    check_port(args.port)
    # the arguments first: a refusal must not come after the station has been set up (and its
    # folders written)
    why, ignored = _not_for_this_action(args)
    if why:
        raise UserError(why)
    for text in ignored:
        warn_ignored("station", text)
    if args.action == "position" and args.chips and math.isqrt(args.chips) ** 2 != args.chips:
        raise UserError(f"--chips {args.chips}: the S-order run takes a square number of chips (k x k, e.g. 25)")
    if args.action == "calibrate" and args.chips is not None:
        if args.method == "track":
            raise UserError("--chips is for the chips method: the track method steps one chip over a "
                            "5 x 5 grid of table moves")
        if args.chips < 3:
            raise UserError(f"--chips {args.chips}: calibration needs at least 3 chips (alpha, scale and "
                            "the offset from their correspondences)")
    if args.action == "record":
        from ..hardware.cameras.recording import folder_problem

        if not args.out:
            raise UserError("record needs --out DIR: the folder for the frames")
        why = folder_problem(args.out)
        if why:
            raise UserError(f"--out: {why} Choose a new or empty folder.")
    if args.pairs_out:
        check_output_file(args.pairs_out, "--pairs-out")
    if args.action in ("repeatability", "budget") and args.frames < 2:
        raise UserError(f"--frames {args.frames}: a spread needs at least 2 still frames")
    if args.action == "budget" and args.returns < 2:
        raise UserError(f"--returns {args.returns}: a spread needs at least 2 out-and-back moves")
    if args.tolerance_um is not None and args.action in FOR_ACTIONS["tolerance_um"] \
            and args.tolerance_um > MAX_TOLERANCE_UM:            # (told as ignored elsewhere)
        raise UserError(f"--tolerance-um {args.tolerance_um:g}: at most {MAX_TOLERANCE_UM:g} µm")
    if args.sim and args.port:
        raise UserError("--sim and --port contradict each other: the simulated station has its own controller")
    if bool(args.camera) != bool(args.port):
        # half real, half simulated: the simulated half would answer for the real one
        # (a simulated camera never sees the real table), and its results would pass for real
        raise UserError("a station on hardware needs both --camera NAME and --port URL "
                        "(leave both out for the simulated station)")
    sim = not (args.camera or args.port)
    for text in _not_for_this_station(args, sim):
        warn_ignored("station", text)
    if args.wafer_swap and not sim:
        raise UserError("--wafer-swap is for the simulated station only")
    if args.chip and not sim:
        raise UserError("--chip is for the simulated station only (on hardware the wafer is what it is; "
                        "--recipe names its chip type)")
    try:
        pairs = [p for p in args.camera_options.split(",") if p.strip()]
        if args.camera and pairs and _declared_options(args.camera):
            # typed and checked by the plugin's own list of options, before anything is opened
            from ..hardware.cameras import parse_options as camera_options

            cam_opts = camera_options(args.camera, pairs)
        else:
            cam_opts = parse_options(args.camera_options)
    except ValueError as exc:
        raise UserError(f"--camera-options: {exc}") from None
    clock = VirtualClock() if sim else RealClock()
    devices = open_devices(args.camera or "sim", "grbl" if args.port else "sim", cam_opts,
                           {"port": args.port, "baud": args.baud} if args.port else None,
                           preset=args.preset, seed=args.seed, clock=clock, render_mode="accurate",
                           chip=None if args.wafer_swap else args.chip)
    if devices.messages and not sim:
        # a headless job asked for hardware must not quietly run on the simulator instead
        devices.close()
        raise UserError(devices.messages[0].split(" Using the simulated")[0])
    if args.action in TABLE_JOBS and not devices.camera.sees_table:
        devices.close()        # before the station is set up (its folders, its results store)
        raise UserError(f"{args.action} moves the table and watches the chips move with it, but the camera shows "
                        "recorded frames, which do not follow the table: use a live camera "
                        "(repeatability and record work on recorded frames)")
    for m in devices.messages:
        print(f"ledloc station: {m}", file=sys.stderr)
    if args.wafer_swap:
        devices.station.wafer_swap(chip=args.chip)
    try:
        station = build_station(devices, args.recipe)
    except ValueError as exc:
        devices.close()
        raise UserError(str(exc)) from None
    for m in station.messages:
        print(f"ledloc station: {m}", file=sys.stderr)
    if args.tolerance_um is not None:
        station.settings.tolerance_um = args.tolerance_um
    return station, devices


def _declared_options(plugin: str) -> tuple:
    """The options a camera plugin declares (none when it declares none, or is not there: opening
    it says so then)."""
    from ..hardware import registry

    try:
        return tuple(getattr(registry.load_factory("camera", plugin), "OPTIONS", ()))
    except Exception:
        return ()


def _progress(args):
    if args.json:
        return lambda p: None
    return lambda p: print(f"  {p.step}", file=sys.stderr) if p.done == 0 or p.done == p.total - 1 else None


def run(args) -> int:
    from ..core.calibration import CalibrationError
    from ..core.station.positioning import ChipLost

    station, devices = _open(args)
    try:
        out = _do(args, station, devices)
    except (ChipLost, CalibrationError, ValueError) as exc:
        _print_problems(station.take_problems())
        raise UserError(str(exc)) from None
    except KeyboardInterrupt:
        halt_table(devices.stage, "station")
        _print_problems(station.take_problems())
        raise
    except BaseException:       # a device fault: what the job could not keep is still told
        _print_problems(station.take_problems())
        raise
    finally:
        devices.close()
    problems = out.get("problems", []) + station.take_problems()
    if problems:
        out["problems"] = problems
    if args.json:
        json.dump(out, sys.stdout, indent=1, default=_json_default)
        print()
    _print_problems(problems)            # after the results, which are printed all the same
    if problems:
        return EXIT_FAULT
    return EXIT_MISSED if _missed(out) else EXIT_OK


def _missed(out: dict[str, Any]) -> bool:
    """The job ran to its end but not to its goal: a calibration that failed its verification
    (nothing saved), or chips that fine positioning did not centre."""
    if out["action"] == "calibrate":
        return not out["passed"]
    if out["action"] == "position":
        return out["centred"] < len(out["chips"])
    if out["action"] == "budget":
        return not out["budget_used"]           # measured, but no budget to judge by
    return False


def _write_pairs(path: str, uv, w) -> str | None:
    """The flow's correspondences in ledloc calibrate's PAIRS.csv format (written whole or not at
    all); what went wrong, if it could not be written. The path was checked before the job ran,
    so a failure here (a full disk) is something the job could not keep, told with its results."""
    from ..core.files import write_atomic

    rows = ["u_px,v_px,x_um,y_um"] + [f"{u:.4f},{v:.4f},{x:.3f},{y:.3f}" for (u, v), (x, y) in zip(uv, w)]
    try:
        write_atomic(path, ("\n".join(rows) + "\n").encode("ascii"))
    except OSError as exc:
        return (f"--pairs-out: the correspondences could not be written to {path}: {why_not_written(exc)}; "
                "the calibration itself is above")
    return None


def _print_problems(problems) -> None:
    for p in problems:
        print(f"ledloc station: {p}", file=sys.stderr)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)


def _do(args, station, devices) -> dict[str, Any]:
    from ..core.station.positioning import ChipLost

    truth = devices.station.truth_params() if devices.station is not None else None
    out: dict[str, Any] = {"action": args.action, "recipe": station.recipe.name}
    if truth is not None:
        out["truth"] = truth
    if args.action == "calibrate":
        res = station.calibrate(args.method, args.chips or 5, args.model, _progress(args), save=not args.no_save)
        f = res.final
        out.update(model=f.model, params=f.params, stderr=f.stderr, warnings=f.warnings, passed=res.passed,
                   decisions=res.decisions, budget_um=res.budget_um,
                   step1={"model": res.step1.model, "params": res.step1.params,
                          "verification": res.verification1.as_dict()},
                   verification=res.final_verification.as_dict(),
                   profile=res.saved_profile)
        if args.pairs_out:
            lost = _write_pairs(args.pairs_out, res.uv_px, res.w_um)
            if lost:
                res.problems.append(lost)
            else:
                out["pairs"] = args.pairs_out
        if not args.json:
            for d in res.decisions:
                print(d)
            print(f"alpha {f.params.get('alpha_deg', float('nan')):.4f}°, scale "
                  f"{f.params.get('scale_um_per_px', float('nan')):.5f} µm/px ({f.model})"
                  + (f"; truth alpha {truth['alpha_deg']:.4f}°, scale {truth['scale_um_per_px']:.5f} µm/px"
                     if truth else ""))
            tilts = [f"{k} {f.params[k + '_deg']:.3f}°" + (f" ± {f.stderr[k + '_deg']:.3f}°"
                                                           if f.stderr.get(k + "_deg") is not None else "")
                     for k in ("beta", "gamma") if f.params.get(k + "_deg") is not None]
            if tilts:
                print(", ".join(tilts) + (f"; truth beta {truth['beta_deg']:.3f}°, gamma {truth['gamma_deg']:.3f}°"
                                          if truth else ""))
            for w in f.warnings:
                print(f"note: {w}")
            if out["profile"]:
                print(f"profile saved: {out['profile']}")
        if res.problems:
            out["problems"] = res.problems
    elif args.action == "position":
        k = math.isqrt(args.chips or 25)         # a square: checked before the station was set up
        if not station.calibrated and not station.profile_unusable:    # a damaged or unfit one was told as such
            print("ledloc station: no calibration profile for this recipe yet; positioning with the "
                  "nominal scale (run `ledloc station calibrate` first)", file=sys.stderr)
        run_ = station.position_run(k, _progress(args), far=args.far)
        drift = station.drift_status()
        out.update(run_.as_dict(), calibrated=station.calibrated, drift=drift.message,
                   tolerance_um=station.settings.tolerance_um, frames_per_check=station.settings.frames())
        if not args.json:
            _print_error_map(run_, k)
            print(run_.centring_line(station.settings.tolerance_um, station.shortfall(drift)))
            print(drift.message)
    elif args.action == "repeatability":
        try:
            r = station.image_repeatability(args.frames, _progress(args))
        except ChipLost as exc:
            raise UserError(f"{exc} Check that the camera sees the wafer, its focus and lighting, and that the "
                            "recipe's chip size matches the lens.") from None
        out.update(r.as_dict())
        track = r.result.track(station.ctx.point)
        out["track"] = track                      # one chip through the frames (the paper's Fig. 5)
        if not args.json:
            print(f"image repeatability over {args.frames} frames, {r.result.summary()['chips']} chips: "
                  f"σ {r.sigma_px:.4f} px = {r.sigma_um:.3f} µm; largest range "
                  f"{r.result.summary()['range_max_px']:.3f} px")
            if track:
                mx, my = track["mean_px"]
                print(f"the chip nearest the localization point, at ({mx:.2f}, {my:.2f}) px, frame by frame "
                      f"(px from its mean):")
                for i, (x, y) in enumerate(zip(track["x_px"], track["y_px"]), 1):
                    print(f"  {i:3d}  {x - mx:+.3f}  {y - my:+.3f}")
    elif args.action == "record":
        out.update(_record(args, devices))
    else:
        b, img, tab = station.measure_budget(args.frames, args.returns, _progress(args))
        n = station.settings.frames()
        used = b.usable
        out.update(budget=b.as_dict(), budget_used=used, budget_in_force_um=station.systematic_error_um,
                   image=img.as_dict(), table=tab.as_dict(), frames_per_check=n)
        if not used:
            print(f"ledloc station: the error budget came out {b.systematic_error_um:g} µm: image and table repeat "
                  "exactly, as only a noise-free simulated station does, and a budget of 0 µm would fail every "
                  f"verification. It is neither saved nor used; the budget of {station.systematic_error_um:g} µm "
                  "stays in force.", file=sys.stderr)
        if not args.json:
            d = b.as_dict()
            print(f"image   ±{d['image_um']:.2f} µm  (σ {img.sigma_px:.4f} px = {img.sigma_um:.3f} µm)")
            print(f"table   ±{d['table_um']:.2f} µm  (σ {tab.sigma_um:.3f} µm out and back)")
            print(f"table accuracy (data sheet) ±{d['table_accuracy_um']:.2f} µm")
            print(f"systematic error (error budget): {d['systematic_error_um']:.2f} µm"
                  + ("" if used else f" (not used: {station.systematic_error_um:g} µm stays in force)"))
            if used:
                print(f"fine positioning averages {plural(n, 'frame')} a check from now on "
                      f"(tolerance {station.settings.tolerance_um:g} µm)")
    return out


def _record(args, devices) -> dict[str, Any]:
    from ..hardware.cameras.recording import RecordingError, record_sequence

    def progress(n, frame):
        if not args.json and (n == 1 or n == args.frames or n % 10 == 0):
            print(f"  frame {n} of {args.frames}", file=sys.stderr)
    try:
        paths = record_sequence(devices.camera, args.out, args.frames, stage=devices.stage,
                                interval_s=args.every, progress=progress,
                                clock=devices.station.clock if devices.station is not None else None)
    except RecordingError as exc:
        kept = getattr(exc, "kept", None)
        if kept is None:               # the folder was refused before any frame: bad input
            raise UserError(str(exc)) from None
        raise NotKept(f"{exc} {plural(len(kept), 'frame')} of {args.frames} kept in {args.out}.") from None
    folder = str(paths[0].parent) if paths else args.out
    if not args.json:
        print(f"{plural(len(paths), 'frame')} recorded in {folder} (with the table position of each in frames.csv)")
    return {"folder": folder, "frames": len(paths), "files": [p.name for p in paths]}


def _print_error_map(run_, k: int) -> None:
    e = run_.errors_um
    if run_.far:               # a ring around the field, not a grid: one line per chip, with where it lay
        print(f"Positioning errors (µm, after the coarse move) of the {k * k} chips farthest from the "
              "localization point, round the field:")
        for j, ((u, v), (ex, ey)) in enumerate(zip(run_.uv_px, e), 1):
            print(f"  S{j:<3d} at ({u:+7.1f}, {v:+7.1f}) px, {np.hypot(u, v):6.1f} px out:  ({ex:+6.2f},{ey:+6.2f})")
        print(f"max {run_.max_error_um:.2f} µm, RMS {run_.rms_error_um:.2f} µm")
        return
    print(f"S-order positioning errors (µm, after the coarse move), {k} x {k} chips:")
    grid = [["" for _ in range(k)] for _ in range(k)]
    for j in range(k * k):
        r, c = divmod(j, k)
        c = c if r % 2 == 0 else k - 1 - c
        grid[r][c] = f"({e[j, 0]:+6.2f},{e[j, 1]:+6.2f})"
    for row in grid:
        print("  " + "  ".join(row))
    print(f"max {run_.max_error_um:.2f} µm, RMS {run_.rms_error_um:.2f} µm")
