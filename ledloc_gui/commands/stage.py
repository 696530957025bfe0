"""``ledloc stage``: drive the X-Y table through its GRBL controller from the command line."""

from __future__ import annotations

import argparse
import json
import math
import re

from . import UserError
from ._io import DEFAULT_BAUD, baud_rate, check_port, halt_table, not_used, warn_ignored

_HELP = ("Drive the X-Y table through its GRBL 1.1 controller. Without --port an in-process "
         "simulated controller is used; each invocation is a fresh process, so the simulated "
         "table's position does not persist between invocations (serve one with "
         "'ledloc sim-controller --pty' and pass its device to --port for that).")


def _um(text: str, unit: str = "µm") -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of {unit}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number of {unit}")
    return v


MIN_SPEED_UM_S = 1.0     # GRBL's feed has 3 decimals in mm/min: below this it rounds to nothing


def _speed(text: str) -> float:
    v = _um(text, "µm/s")
    if not v >= MIN_SPEED_UM_S:
        raise argparse.ArgumentTypeError(f"speed {text} is too slow: give at least {MIN_SPEED_UM_S:g} µm/s")
    return v


NEGATIVE_NUMBER = re.compile(r"^-((\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|inf|infinity|nan)$", re.IGNORECASE)


def register(sub) -> None:
    p = sub.add_parser("stage", help="move, jog, home or query the X-Y table (GRBL controller)",
                       description=_HELP)
    p.add_argument("--port", metavar="URL_OR_DEVICE",
                   help="serial device (/dev/ttyUSB0, COM3, a pty) or pyserial URL; default: simulated controller")
    p.add_argument("--baud", type=baud_rate, default=DEFAULT_BAUD, help=f"baud rate (default {DEFAULT_BAUD})")
    p.add_argument("--json", action="store_true", help="print the final status as JSON")
    acts = p.add_subparsers(dest="action", metavar="ACTION", required=True, parser_class=type(p))

    def action(name: str, help_: str) -> argparse.ArgumentParser:
        a = acts.add_parser(name, help=help_, description=help_)
        # "-1e3" is a number here, not an option: argparse's own pattern knows no exponent
        a._negative_number_matcher = NEGATIVE_NUMBER
        a.add_argument("--json", action="store_true", default=argparse.SUPPRESS,
                       help="print the final status as JSON")
        return a

    action("status", "print the state and the table position (µm)")
    action("home", "run the homing cycle ($H)")
    action("unlock", "clear an alarm lock ($X)")
    m = action("move", "move to an absolute table position and wait for arrival")
    m.add_argument("x_um", metavar="X_UM", type=_um)
    m.add_argument("y_um", metavar="Y_UM", type=_um)
    m.add_argument("--speed", type=_speed, metavar="UM_S", help="feed speed in µm/s (default: rapid)")
    j = action("jog", "jog by a relative distance and wait until it ends (stops at the travel edge)")
    j.add_argument("dx_um", metavar="DX_UM", type=_um)
    j.add_argument("dy_um", metavar="DY_UM", type=_um)
    j.add_argument("--speed", type=_speed, metavar="UM_S", default=20_000.0, help="jog speed in µm/s (default 20000)")
    action("stop", "halt the table (jog cancel, or feed hold then soft reset)")
    action("reset", "soft-reset the controller (0x18)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..hardware.errors import StageAlarm, TravelLimitError
    from ..hardware.grbl import GrblStage

    check_port(args.port)
    if args.port is None and args.baud != DEFAULT_BAUD:
        warn_ignored("stage", not_used("baud", "a controller on a serial port (--port)",
                                       "the in-process simulated controller"))
    stage = GrblStage(port=args.port or None, baud=args.baud)
    stage.connect()
    try:
        try:
            note = _act(stage, args)
        except KeyboardInterrupt:
            halt_table(stage, "stage")   # Ctrl-C during a move or jog halts the table, then reports
            raise
        except TravelLimitError as exc:  # refused before anything was sent: the target is the input
            raise UserError(str(exc)) from None
        except StageAlarm as exc:
            raise StageAlarm(exc.args[0], hint="Run `ledloc stage unlock` (or `ledloc stage home`), with the "
                             "same --port, first.") from None
        st = stage.status()
    finally:
        stage.close()
    message = _message(note, st.message)
    if args.json:
        print(json.dumps({"action": args.action, "port": stage.port, "state": st.state.value,
                          "x_um": round(st.x_um, 3), "y_um": round(st.y_um, 3),
                          "feed_um_s": round(st.feed_um_s, 3), "message": message}))
    else:
        extra = f"  ({message})" if message else ""
        print(f"{st.state.value}  X {st.x_um:.1f} µm  Y {st.y_um:.1f} µm{extra}")
    return 0


def _message(note: str, status_message: str) -> str:
    """What the action said (e.g. unlock's "unlocked, but the position may be lost ..."), and
    the status's own message unless the note already says it."""
    if note and status_message and status_message not in note:
        return f"{note}; {status_message}"
    return note or status_message


def _act(stage, args) -> str:
    """Run the action; returns its words ('' for most: the final status tells)."""
    a = args.action
    if a == "home":
        stage.home()
    elif a == "unlock":
        said = stage.unlock()     # GrblStage: words on what was unlocked and what it means
        return said if isinstance(said, str) else ""
    elif a == "move":
        stage.move_to(args.x_um, args.y_um, args.speed)
    elif a == "jog":
        stage.jog(args.dx_um, args.dy_um, args.speed)
        stage.wait_idle()
    elif a == "stop":
        stage.stop()
    elif a == "reset":
        stage.reset()
    return ""
