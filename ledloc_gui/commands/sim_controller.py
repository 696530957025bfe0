"""``ledloc sim-controller --pty``: the simulated GRBL controller on a pseudo-terminal, for any
serial client (a terminal, a G-code sender, ``ledloc stage --port``)."""

from __future__ import annotations

import os
import select
import signal
import time

from . import UserError
from ._io import seed_int


def register(sub) -> None:
    p = sub.add_parser("sim-controller", help="serve the simulated GRBL controller on a pseudo-terminal",
                       description="Serve the simulated GRBL 1.1 controller (on a simulated station, real time) "
                                   "on a pseudo-terminal. The device path is printed alone on the first line "
                                   "of stdout; it runs until interrupted. Clients may open and close the port "
                                   "many times; like a GRBL board on an Arduino, it restarts (prints its "
                                   "start-up message) whenever a client opens the port.")
    p.add_argument("--pty", action="store_true", help="serve on a new pseudo-terminal (required)")
    p.add_argument("--preset", default="default", help="station preset (default, ideal, paper)")
    p.add_argument("--seed", type=seed_int, default=0, help="station seed")
    p.add_argument("--homing-lock", action="store_true",
                   help="start in alarm until homed ($H) or unlocked ($X), as GRBL with homing enabled")
    p.add_argument("--no-reset-on-open", action="store_true",
                   help="do not restart when a client opens the port (as grblHAL over native USB); "
                        "clients then soft-reset it (0x18) to get the start-up message")
    p.set_defaults(func=run)


def run(args) -> int:
    if not args.pty:
        raise UserError("give --pty (the only transport so far)")
    if not hasattr(os, "openpty"):
        raise UserError("pseudo-terminals are not available on this system")
    from ..hardware.sim.grbl_controller import SimGrblController
    from ..hardware.sim.station import SimStation

    try:
        station = SimStation(args.preset, seed=args.seed)
    except (KeyError, ValueError) as exc:
        raise UserError(exc.args[0] if exc.args else f"unknown preset {args.preset!r}") from None
    ctl = SimGrblController(station, homing_lock=args.homing_lock)
    master, path = open_pty()
    print(path, flush=True)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        serve(ctl, master, reset_on_open=not args.no_reset_on_open)
    except KeyboardInterrupt:
        pass
    finally:
        os.close(master)
    return 0


def _interrupt(*_):
    raise KeyboardInterrupt


def open_pty() -> tuple[int, str]:
    """A raw pseudo-terminal. The server closes its own slave end, so the master sees a
    hang-up whenever no client has the port open (that is how an open is noticed)."""
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    os.close(slave)
    os.set_blocking(master, False)
    return master, path


def serve(ctl, master: int, stop=None, reset_on_open: bool = True) -> None:
    """Shuttle bytes between the pty and the controller and tick it, so motion and acks flow
    in real time. Output while no client is attached is dropped, as a board's TX would be."""
    poll = select.poll()
    poll.register(master, select.POLLIN)
    client = False
    while stop is None or not stop.is_set():
        events = poll.poll(5)
        if any(ev & select.POLLHUP for _fd, ev in events):
            client = False
            ctl.read(1 << 16, 0)
            time.sleep(0.005)
            continue
        if not client:
            client = True
            ctl.connect(reset=reset_on_open)
        if any(ev & select.POLLIN for _fd, ev in events):
            try:
                data = os.read(master, 4096)
            except (BlockingIOError, InterruptedError):
                data = b""
            except OSError:  # EIO: the client went away between poll and read
                continue
            if data:
                ctl.feed(data)
        out = ctl.read(4096, 0)
        while out:
            try:
                n = os.write(master, out)
            except (BlockingIOError, OSError):
                break
            out = out[n:]
