"""The station on the simulated station: calibration accuracy, fine positioning, cycle time,
and the paper's experiments beside the paper's numbers.

Run:  python benchmarks/bench_station.py [--quick] [--seeds N] [--trials N]

Accuracy is measured against the simulator's truth; the physical limits are printed beside
(the error budget: image and table repeatability plus the table's accuracy). Times are
simulated seconds for motion and camera, and this machine's seconds for detection.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from ledloc_gui.core.calibration import fit
from ledloc_gui.core.recipes import SHIPPED, ProfileStore
from ledloc_gui.core.station.calibration_flow import CalibrationFlow, FlowSettings, Verification
from ledloc_gui.core.station.positioning import Positioner, Timings
from ledloc_gui.core.station.sorder import far_chips
from ledloc_gui.core.station.station import Station
from ledloc_gui.hardware.sim.camera import SimCamera
from ledloc_gui.hardware.sim.clock import VirtualClock
from ledloc_gui.hardware.sim.presets import preset, with_chip
from ledloc_gui.hardware.sim.stage import SimStage
from ledloc_gui.hardware.sim.station import SimStation

TMP = Path(tempfile.mkdtemp(prefix="ledloc-bench-"))


def make(preset_name: str, seed: int, chip: str = "25mil"):
    cfg = with_chip(preset(preset_name), chip)
    sim = SimStation(cfg, seed=seed, clock=VirtualClock(), preset_name=preset_name)
    cam = SimCamera(sim, mode="accurate")
    cam.open()
    stage = SimStage(sim)
    stage.connect()
    recipe = SHIPPED[chip].with_(nominal_scale_um_per_px=cfg.camera.scale_um_per_px,
                                 table_accuracy_um=cfg.table.accuracy_um)
    wd = None if cfg.camera.telecentric else cfg.camera.working_distance_um
    st = Station(cam, stage, sim.clock, recipe, ProfileStore(chip, TMP / f"{preset_name}-{seed}-{chip}"),
                 None, working_distance_um=wd)
    return st, sim


# ---- A: calibration accuracy ---------------------------------------------------------------------
def calibration_accuracy(seeds: int) -> None:
    print("A. Calibration flow (5 chips, verification on 25 other chips in S order), over seeds;")
    print("   verification error after the coarse move: |e| radial and the largest single axis (the paper's ±)")
    print(f"{'preset':<8} {'seeds':>5} {'|alpha err| mean':>17} {'max':>8} {'target':>7} "
          f"{'max |e|':>9} {'max axis':>9} {'target':>14} {'budget':>8}  verdict")
    # default: radial max <= 2 µm; paper: below the paper's ±6 µm, a bound on each axis
    for name, a_tol, v_tol, axis in (("default", 0.01, 2.0, False), ("paper", 0.1, 6.0, True)):
        a_err, v_max, v_axis, budgets = [], [], [], []
        for seed in range(seeds):
            st, sim = make(name, seed)
            b, _, _ = st.measure_budget(frames=5, returns=5)
            budgets.append(b.systematic_error_um)
            res = st.calibrate(save=False)
            a_err.append(abs(res.final.params["alpha_deg"] - sim.truth_params()["alpha_deg"]))
            v_max.append(res.final_verification.max_error_um)
            v_axis.append(res.final_verification.max_axis_error_um)
        judged = max(v_axis) if axis else max(v_max)
        ok = max(a_err) <= a_tol and judged < v_tol
        print(f"{name:<8} {seeds:5d} {np.mean(a_err):16.4f}° {max(a_err):7.4f}° {a_tol:6.2f}° "
              f"{max(v_max):6.2f} µm {max(v_axis):6.2f} µm {('±' if axis else '|e| ') + f'{v_tol:.1f} µm':>14} "
              f"{np.mean(budgets):5.2f} µm  {'met' if ok else 'NOT met'}")
    print()


# ---- B, C: fine positioning and cycle time --------------------------------------------------------
def fine_positioning(trials: int) -> None:
    st, sim = make("default", 1)
    st.calibrate()          # saved (in a scratch folder): the positioner then uses the profile
    pos = st.positioner()
    rng = np.random.default_rng(0)
    tm = Timings()
    within2, true_ok, corrections, true_err = 0, 0, [], []
    done = 0
    while done < trials:
        base = np.array(sim.config.wafer.centre_um) + rng.uniform(-8000, 8000, 2)
        st.stage.move_to(*base)
        st.clock.sleep(st.settings.settle_s)
        _, det = pos.full_frame()
        ok = np.flatnonzero(det.usable)
        uv_all = det.centres[ok] - st.ctx.point
        for i in rng.choice(len(ok), size=min(20, trials - done), replace=False):
            r = pos.centre(uv_all[i], origin_um=base)
            tm.add(r.timings)
            corrections.append(r.corrections)
            within2 += r.success and r.corrections <= 2
            e = sim.centring_error_um()
            true_err.append(e)
            true_ok += e <= 1.0
            done += 1
    print(f"B. Fine positioning on default: {trials} trials, tolerance 1 µm, at most 3 corrections")
    c = np.bincount(corrections, minlength=4)
    print("   corrections used: " + ", ".join(f"{k}: {c[k]}" for k in range(len(c))))
    print(f"   reached 1 µm (as measured by vision) in <= 2 corrections: {100 * within2 / trials:.1f} % "
          f"(target >= 99 %) -> {'met' if within2 >= 0.99 * trials else 'NOT met'}")
    print(f"   true final error (simulator truth): median {np.median(true_err):.2f} µm, "
          f"95th pct {np.percentile(true_err, 95):.2f} µm, within 1 µm {100 * true_ok / trials:.1f} %")
    print()
    n = trials
    tot = tm.total_s
    print("C. Cycle time per chip (default preset, 1280 x 1024, ROI grabs)")
    print(f"{'part':<8} {'ms/chip':>9} {'share':>7}")
    for k, label in (("move_s", "move"), ("settle_s", "settle"), ("grab_s", "grab"), ("detect_s", "detect")):
        v = getattr(tm, k)
        print(f"{label:<8} {1e3 * v / n:9.2f} {100 * v / tot:6.1f}%")
    print(f"{'total':<8} {1e3 * tot / n:9.2f} {100.0:6.1f}%   (move/settle/grab: simulated time; detect: measured here)")
    print()


# ---- D: the paper's experiments -------------------------------------------------------------------
def verify_on(flow: CalibrationFlow, mapper, idx, uv_all, origin) -> Verification:
    pos = Positioner(flow.pos.ctx, mapper)
    out = [pos.centre(uv_all[i], origin_um=origin) for i in idx]
    flow.pos.ctx.stage.move_to(*origin, wait=True)
    return Verification(out, np.array([r.positioning_error_um for r in out]), uv_all[idx])


def paper_experiments(seed: int) -> None:
    print("D. The paper's experiments on the `paper` preset (alpha 2.78°, beta 0.18°, gamma 0.60°, 6 µm/px)")
    print(f"{'experiment':<44} {'max |e|':>8} {'RMS':>7}   {'the paper':<26}")
    st, sim = make("paper", seed)
    b, _, _ = st.measure_budget(frames=5, returns=5)
    s = st.recipe.nominal_scale_um_per_px
    flow = CalibrationFlow(st.positioner(), FlowSettings(s, b.systematic_error_um,
                                                         working_distance_um=st.working_distance_um))
    flow.collect_chips()
    uv5, w5 = np.array(flow.uv), np.array(flow.w)
    origin = np.asarray(st.stage.position(), float)
    _, det = flow.pos.full_frame()
    ok = np.flatnonzero(det.usable)
    uv_all = det.centres[ok] - st.ctx.point
    from ledloc_gui.core.station.sorder import grid_chips
    d = np.linalg.norm(uv_all[:, None] - uv5[None], axis=2)
    exclude = set(np.flatnonzero(d.min(1) < 10).tolist())
    grid = grid_chips(uv_all + st.ctx.point, 5, st.camera.sensor_size, 60, exclude)
    W, H = st.camera.sensor_size
    fits = {
        "no calibration (nominal scale only)": lambda uv: s * np.asarray(uv, float),
        "common calibration (R, t; paper 4.1)": fit(uv5, w5, "common", scale_um_per_px=s).map.pixel_to_table,
        "after alpha (paper 4.2, eqs. 8-11)": fit(uv5, w5, "paper", scale_um_per_px=s,
                                                 systematic_error_um=1e9).map.pixel_to_table,
        "after alpha, beta, gamma (eqs. 12-14)": fit(uv5, w5, "paper", scale_um_per_px=s,
                                                    systematic_error_um=0.0).map.pixel_to_table,
        "first-order alpha and scale (similarity)": fit(uv5, w5, "similarity").map.pixel_to_table,
    }
    paper_says = {"no calibration (nominal scale only)": "Table 1: up to ~75 µm",
                  "common calibration (R, t; paper 4.1)": "about ±15 µm (Figs. 9, 10)",
                  "after alpha (paper 4.2, eqs. 8-11)": "> ±6 µm (Fig. 18)",
                  "after alpha, beta, gamma (eqs. 12-14)": "< ±6 µm (Fig. 19)",
                  "first-order alpha and scale (similarity)": "—"}
    for name, m in fits.items():
        v = verify_on(flow, m, grid, uv_all, origin)
        print(f"{name:<44} {v.max_error_um:6.2f} µm {v.rms_error_um:5.2f} µm   {paper_says[name]:<26}")
    res = st.calibrate(save=False)
    v = res.final_verification
    print(f"{'ledloc flow (' + res.final.model + ')':<44} {v.max_error_um:6.2f} µm {v.rms_error_um:5.2f} µm   "
          f"{'< ±6 µm':<26}")
    far = far_chips(uv_all, (0.0, 0.0), 5)       # what `ledloc station position --far` runs
    vf = verify_on(flow, res.final.map.pixel_to_table, far, uv_all, origin)
    print(f"{'25 chips far from the localization point':<44} {vf.max_error_um:6.2f} µm {vf.rms_error_um:5.2f} µm   "
          f"{'< 6 µm (Fig. 21)':<26}")
    st35, sim35 = make("paper", seed, chip="35mil")
    st35.systematic_error_um = b.systematic_error_um
    r35 = st35.calibrate(save=False)
    v35 = r35.final_verification
    print(f"{'35 mil chips (a fresh station, calibrated)':<44} {v35.max_error_um:6.2f} µm {v35.rms_error_um:5.2f} µm   "
          f"{'< ±6 µm (Fig. 20)':<26}")
    print(f"error budget measured on this station: {b.systematic_error_um:.2f} µm "
          f"(image ±{b.as_dict()['image_um']:.2f}, table ±{b.as_dict()['table_um']:.2f}, "
          f"accuracy ±{b.table_accuracy_um:.2f}); the paper: about 6 µm")
    print(f"alpha found {res.final.params['alpha_deg']:.4f}° (truth {sim.truth_params()['alpha_deg']:.2f}°)")
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer seeds and trials")
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--trials", type=int, default=None)
    args = ap.parse_args()
    seeds = args.seeds or (2 if args.quick else 5)
    trials = args.trials or (100 if args.quick else 500)
    t0 = time.perf_counter()
    calibration_accuracy(seeds)
    fine_positioning(trials)
    paper_experiments(seed=0)
    print(f"(ran in {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
