"""Jogging for GrblStage: ``$J=`` in machine coordinates, cancelled with 0x85 only after the
jog's ``ok`` (GRBL ignores a cancel that arrives before its jog is parsed), and the
continuous jog of a held key after GRBL's jogging guide."""

from __future__ import annotations

import math
import threading
import time

from ..errors import StageError, StageStopped
from .protocol import JOG_CANCEL, mm


class JoggingMixin:
    def _clip(self, x: float, y: float) -> tuple[float, float]:
        tr = self._travel
        return min(max(x, tr.x_min), tr.x_max), min(max(y, tr.y_min), tr.y_max)

    def jog(self, dx_um: float, dy_um: float, speed_um_s: float) -> None:
        """Start a relative jog (stopping at the travel edge) and return once it is acknowledged."""
        if not all(math.isfinite(v) for v in (dx_um, dy_um, speed_um_s)) or speed_um_s <= 0:
            raise StageError("A jog needs finite distances and a positive speed.")
        stops = self.asked_marks()
        if self._ready().state != "Jog":
            self._jog_end = None  # start from where the table is, not where an old jog ended
        self._jog_step(dx_um, dy_um, speed_um_s, stops)

    def _jog_step(self, dx_um: float, dy_um: float, speed_um_s: float, stops: tuple[int, int]) -> bool:
        """One $J= (False at the travel edge). stops: halt_marks() when the jog was asked for; a stop
        or jog cancel since drops it (GRBL would ignore a cancel sent before it)."""
        with self._jog_lock:  # jog_cancel waits here until the jog is acknowledged
            base = self._jog_end or self._xy(self._fresh())
            tx, ty = self._clip(base[0] + dx_um, base[1] + dy_um)
            if math.hypot(tx - base[0], ty - base[1]) < 1.0:
                return False  # at the travel edge already: nothing to send
            tr = self._travel
            mx, my = mm((tx - tr.x_max) / 1000.0), mm((ty - tr.y_max) / 1000.0)
            with self._motion_lock:
                if self.halt_marks() != stops:
                    raise StageStopped("The jog was stopped before it started.")
                queued = self._jog_end is not None
                # the next step of a jog under way changes no state: reports stay usable
                self._command(f"$J=G21 G90 G53 X{mx} Y{my} F{speed_um_s * 0.06:.3f}", continues=queued)
                self._jog_end = (tx, ty)
                self._target = (tr.x_max + float(mx) * 1000.0, tr.y_max + float(my) * 1000.0)
            step = self._budget(math.hypot(tx - base[0], ty - base[1]), min(speed_um_s, self._rapid_um_s()))
            self._budget_s = (self._budget_s if queued else 0.0) + step
            return True

    def jog_cancel(self) -> None:
        """End the jog (a released key): a jog asked for before this is not sent any more. A move
        under way (a Go-to) is no jog: it goes on."""
        self._count_halt(jog_only=True)
        self._cancel_jog(force=False)

    def _cancel_jog(self, force: bool = True) -> None:
        """0x85 only after the jog's ok (sent earlier is ignored by GRBL), then wait for Idle.
        force False: only when a jog of ours is under way (not a move's target to clear)."""
        link = self._live()
        with self._jog_lock:
            if not force and self._jog_end is None:
                return
            link.write(JOG_CANCEL)
            self._jog_end = self._target = None
        self.wait_idle(timeout_s=self._budget(0.0, 1.0) + self._brake_s())

    def jog_continuous(self, ux: float, uy: float, speed_um_s: float) -> None:
        """Jog along (ux, uy) until jog_stop() (a held key): short jogs keep the planner fed,
        never more than a few ahead, so the stop is prompt (GRBL's jogging guide)."""
        n = math.hypot(ux, uy)
        if n == 0 or not math.isfinite(n) or not (speed_um_s > 0):
            raise StageError("A continuous jog needs a direction and a positive speed.")
        stops = self.asked_marks()
        if self._ready().state != "Jog":
            self._jog_end = None
        # the guide's dt > v²/(2·a·(N − 1)), N = 15 planner blocks, in its units: mm/s and mm/s²
        # (in µm it would be a thousand times longer: 7 mm steps at 10 mm/s, 21 mm queued that a
        # lost connection would still run)
        v_mm, a_mm = speed_um_s / 1000.0, self._accel_um_s2() / 1000.0
        dt = max(0.05, v_mm ** 2 / (2 * a_mm * 14))
        step = speed_um_s * dt
        stop = threading.Event()
        self._cont_error = None

        def run():
            try:
                while not stop.is_set():
                    if self._jog_end is not None:
                        # a report up to a readout's period old will do (shared with the
                        # readout): the table has gone on at the jog's speed since its moment
                        st = self._recent()
                        x, y = self._xy(st)
                        gone = speed_um_s * max(time.monotonic() - st.at, 0.0) if st.at and st.state == "Jog" else 0.0
                        if math.hypot(self._jog_end[0] - x, self._jog_end[1] - y) - gone > 3 * step:
                            self.clock.sleep(dt)
                            continue
                    if not self._jog_step(ux / n * step, uy / n * step, speed_um_s, stops):
                        return  # reached the travel edge
            except StageStopped:
                return              # released (or stopped) before the next step went out
            except Exception as exc:  # reported by jog_stop()
                self._cont_error = exc

        t = threading.Thread(target=run, name="grbl-jog", daemon=True)
        self._cont = (t, stop)
        t.start()

    def jog_stop(self) -> None:
        self._count_halt(jog_only=True)
        self._stop_continuous(cancel=True)
        if self._cont_error is not None:
            err, self._cont_error = self._cont_error, None
            raise err

    def _stop_continuous(self, cancel: bool) -> None:
        cont, self._cont = self._cont, None
        if cont is None:
            return
        t, stop = cont
        stop.set()
        t.join(timeout=self.reply_timeout_s * 4 + 1.0)
        if cancel and self.link is not None and self.link.dead is None:
            self._cancel_jog()
