"""The calibration wizard after a wafer swap, with default choices, on the simulated station:
the verified profile it ends with (against the issue's targets and the measured budget)
and the worst stall of the GUI thread while every step runs.

Run:  QT_QPA_PLATFORM=offscreen python benchmarks/bench_wizard.py [--seeds N]

Each seed is a fresh station (real-time clock, as an operator sees it) whose wafer is
swapped before the wizard starts; the stall probe is a 5 ms timer in the GUI thread, read
from Start to the step's results on screen (opening a page is the engineer's click, not
the step's work).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import numpy as np
from PySide6 import QtWidgets

sys.path.insert(0, str(Path(__file__).parent))
from bench_gui import StallProbe, run_for  # noqa: E402

TARGETS = {"default": 2.0, "paper": 6.0}
STEPS = ("image", "table", "collect", "solve", "verify")
FREEZE_MS = 100     # a pause longer than this is seen as the window hanging


def walk(app, win, probe) -> dict:
    from ledloc_gui.gui.wizard import PAGES

    Btn = QtWidgets.QWizard.WizardButton
    win.devices.station.wafer_swap()
    wiz = win.calibration.open_wizard()
    run_for(app, 0.5)
    probe.reset()
    t0 = time.perf_counter()
    stalls, gaps = {}, []
    while PAGES[wiz.currentId()] != "save":
        name = PAGES[wiz.currentId()]
        if name in STEPS:
            page = wiz.currentPage()
            run_for(app, 0.3)          # the page is laid out and painted: opening it is not the step's work
            probe.reset()
            page.start_button.click()
            while page.running:
                run_for(app, 0.05)
            run_for(app, 0.2)          # the results shown
            if not page.isComplete():
                return {"failed": f"{name}: {page.problem.text()}"}
            stalls[name] = max(probe.gaps) if probe.gaps else 0.0
            gaps.extend(probe.gaps)
        else:
            run_for(app, 0.3)
        wiz.button(Btn.NextButton).click()
        run_for(app, 0.1)
    s = wiz.session
    out = {"max_um": s.verification.max_error_um, "rms_um": s.verification.rms_error_um,
           "budget_um": s.budget_um, "passed": s.passed, "model": s.solution.final.model,
           "alpha_err_deg": s.solution.final.params["alpha_deg"] - win.devices.station.truth_params()["alpha_deg"],
           "seconds": time.perf_counter() - t0, "worst_stall_ms": max(stalls.values()), "stalls": stalls,
           "p99_ms": float(np.percentile(gaps, 99)) if gaps else 0.0}
    wiz.save_page.write_report.setChecked(False)
    wiz.button(Btn.FinishButton).click()
    run_for(app, 0.3)
    out["saved"] = win.station.calibrated
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    from ledloc_gui.core.settings import Settings
    from ledloc_gui.gui.gc_guard import MainThreadCollector
    from ledloc_gui.gui.main_window import MainWindow
    from ledloc_gui.hardware.devices import open_devices

    collector = MainThreadCollector(parent=app)
    rows = []
    for preset in TARGETS:
        for seed in range(1, args.seeds + 1):
            os.environ["LEDLOC_CONFIG_DIR"] = tempfile.mkdtemp(prefix="ledloc-bench-cfg-")
            os.environ["LEDLOC_DATA_DIR"] = tempfile.mkdtemp(prefix="ledloc-bench-data-")
            win = MainWindow(open_devices(preset=preset, seed=seed), Settings.load())
            win.resize(1400, 900)
            win.show()
            run_for(app, 1.5)
            probe = StallProbe()
            r = walk(app, win, probe)
            win.close()
            run_for(app, 0.2)
            rows.append((preset, seed, r))

    print("Calibration wizard after a wafer swap, default choices (real-time simulated station)")
    print(f"{'preset':<8} {'seed':>4} {'max µm':>7} {'RMS µm':>7} {'budget':>7} {'target':>7} {'model':>11} "
          f"{'α err °':>8} {'s':>5} {'stall ms':>9}  verdict")
    ok_all, worst = True, 0.0
    for preset, seed, r in rows:
        if "failed" in r:
            ok_all = False
            print(f"{preset:<8} {seed:4d}  FAILED: {r['failed']}")
            continue
        good = r["passed"] and r["saved"] and r["max_um"] < TARGETS[preset]
        ok_all &= good
        worst = max(worst, r["worst_stall_ms"])
        print(f"{preset:<8} {seed:4d} {r['max_um']:7.2f} {r['rms_um']:7.2f} {r['budget_um']:7.2f} "
              f"{TARGETS[preset]:7.1f} {r['model']:>11} {r['alpha_err_deg']:+8.4f} {r['seconds']:5.1f} "
              f"{r['worst_stall_ms']:9.1f}  {'verified, saved' if good else 'MISSED'}")
    print("worst stall per step, ms: " + "; ".join(
        f"{st} {max(r['stalls'][st] for _, _, r in rows if 'stalls' in r):.0f}" for st in STEPS))
    print(f"targets (default < 2 µm, paper < 6 µm, verified and saved): {'met' if ok_all else 'NOT met'}")
    p99 = max((r["p99_ms"] for _, _, r in rows if "p99_ms" in r), default=0.0)
    print(f"GUI thread while the steps run: 99th percentile {p99:.1f} ms, worst {worst:.1f} ms; "
          f"no freeze (nothing over {FREEZE_MS} ms) -> {'met' if worst <= FREEZE_MS else 'NOT met'}; "
          f"the live view's stricter 50 ms -> {'met' if worst <= 50 else 'NOT met'}")
    collector.stop()


if __name__ == "__main__":
    main()
