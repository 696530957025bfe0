"""How often the GRBL driver asks the controller for its status, the way the window runs it.

    /work/venv/bin/python benchmarks/bench_status_rate.py

The real driver against the simulated controller in real time, with the window's stage
readout (StageController) polling beside the driver's own poller: '?' queries per second
standing still, during a 1 s move (its wait polls too) and while a held arrow key jogs.
DESIGN section 6: one '?' outstanding at 5-10 Hz. A query rate is no speed: it is what the
code asks for, so it is printed against that range, not against a baseline.
"""

from __future__ import annotations

import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from ledloc_gui.hardware.grbl import GrblStage  # noqa: E402
from ledloc_gui.hardware.sim import protocol_simgrbl  # noqa: E402
from ledloc_gui.hardware.sim.clock import RealClock  # noqa: E402
from ledloc_gui.hardware.sim.station import SimStation  # noqa: E402
from ledloc_gui.hardware.stage_worker import StageController  # noqa: E402


def rate(queries, t0: float, t1: float) -> tuple[float, float, int]:
    """Queries per second between the first and the last one in [t0, t1] (a count over the
    window would add one query's worth at its edges), the shortest gap (s), and the gaps under
    90 ms: only a reader that needs a report of a command just sent may ask that soon."""
    q = sorted(x for x in list(queries) if t0 <= x <= t1)
    if len(q) < 2:
        return 0.0, float("nan"), 0
    gaps = [b - a for a, b in zip(q, q[1:])]
    return (len(q) - 1) / (q[-1] - q[0]), min(gaps), sum(g < 0.09 for g in gaps)


def main() -> int:
    station = SimStation("ideal", seed=0, clock=RealClock())
    board = protocol_simgrbl.board_for(station)
    url = protocol_simgrbl.url_for(station)
    stage = GrblStage(url)
    stage.connect()
    ctl = StageController(stage)
    ctl.start()
    rows = []
    try:
        time.sleep(1.0)
        t0 = time.monotonic()
        time.sleep(3.0)
        rows.append(("standing still, 3 s", rate(board.queries, t0, time.monotonic())))
        t0 = time.monotonic()
        stage.move_to(170_000, 150_000, speed_um_s=20_000)
        rows.append((f"a move of 20 mm at 20 mm/s, {time.monotonic() - t0:.1f} s",
                     rate(board.queries, t0, time.monotonic())))
        t0 = time.monotonic()
        stage.jog_continuous(-1, 0, 10_000)
        time.sleep(2.0)
        stage.jog_stop()
        rows.append(("a held arrow key at 10 mm/s, 2 s", rate(board.queries, t0, time.monotonic())))
    finally:
        ctl.shutdown()
        stage.close()
        protocol_simgrbl.release(url)
    print("status queries ('?') per second, GRBL driver with the window's readout; DESIGN: 5-10 Hz")
    print(f"{'':<40} {'rate':>9} {'shortest gap':>13} {'gaps < 90 ms':>13}")
    for name, (hz, gap, short) in rows:
        print(f"{name:<40} {hz:6.1f} Hz {gap * 1e3:10.0f} ms {short:>13}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
