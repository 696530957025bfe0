"""Small helpers the commands share."""

from __future__ import annotations

import argparse
import math
import os
import stat
import sys
from pathlib import Path

from . import UserError


def ensure_writable_dir(path: str | os.PathLike) -> Path:
    d = Path(path)
    if d.exists() and not d.is_dir():
        raise UserError(f"the output path {str(d)!r} is a file, not a folder: give a folder's name")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create the output folder {str(d)!r}: {exc.strerror or exc}") from None
    if not d.is_dir():
        raise UserError(f"the output path {str(d)!r} is not a folder")
    if not os.access(d, os.W_OK | os.X_OK):
        raise UserError(f"the output folder {str(d)!r} is not writable")
    return d


def not_used(option: str, users: str, this: str) -> str:
    """'--option is for users; this does not use it' (option: an argparse dest)."""
    return f"--{option.replace('_', '-')} is for {users}; {this} does not use it"


def warn_ignored(command: str, text: str) -> None:
    """An option given where it does not apply: told, and the command goes on (one set of
    options for several runs is a script's way)."""
    print(f"ledloc {command}: warning: {text} (ignored)", file=sys.stderr)


def check_output_file(path: str, what: str) -> None:
    """A file a job writes at its end (write_atomic), checked before the job starts: a
    calibration that ran for minutes must not end in "cannot write"."""
    from ..core.files import check_writable

    try:
        check_writable(path)
    except IsADirectoryError:
        raise UserError(f"{what}: {path} is a folder; give a file name") from None
    except OSError as exc:
        raise UserError(f"{what}: cannot write {path}: {exc.strerror or exc}") from None


DEFAULT_BAUD = 115200         # what GRBL boards run at
MAX_COUNT = 1_000_000_000     # beyond any count of frames, chips or runs: a typing slip


def name_text(text: str) -> str:
    """A name (a recipe's): an empty one (an unset shell variable) would quietly mean the
    default, or every one."""
    if not text.strip():
        raise argparse.ArgumentTypeError("the name is empty: give one, or leave the option out")
    return text


def output_path(text: str) -> str:
    """A file or folder to write: an empty one (an unset shell variable) would quietly mean the
    current folder, or nothing at all."""
    if not text.strip():
        raise argparse.ArgumentTypeError("the path is empty: give a file or folder name")
    return text


def check_input_file(path: str, what: str) -> None:
    """A file to read must be a regular file: a pipe or a device (/dev/zero) would be read
    forever, a folder not at all."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise UserError(f"cannot read {what} {path!r}: no such file") from None
    except OSError as exc:
        raise UserError(f"cannot read {what} {path!r}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise UserError(f"cannot read {what} {path!r}: it is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise UserError(f"cannot read {what} {path!r}: it is a device or a pipe, not a file")


def _whole(text: str, least: int, most: int = MAX_COUNT) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < least:
        raise argparse.ArgumentTypeError(f"{text} is too small; give {least} or more")
    if v > most:
        raise argparse.ArgumentTypeError(f"{text} is too large; give at most {most}")
    return v


def positive_int(text: str) -> int:
    """A count: 1 or more (0 frames, chips or repeats would quietly mean something else)."""
    return _whole(text, 1)


def count_up_to(most: int):
    """An argparse type: a count from 1 to most."""
    return lambda text: _whole(text, 1, most)


def baud_rate(text: str) -> int:
    """A serial baud rate: what serial ports take (GRBL boards run 115200)."""
    return _whole(text, 1, 4_000_000)


def seed_int(text: str) -> int:
    """A random seed: a whole number, 0 or more."""
    return _whole(text, 0)


def _finite(text: str, zero_ok: bool) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(v) and (v >= 0 if zero_ok else v > 0)):
        raise argparse.ArgumentTypeError(f"{text} must be {'0 or ' if zero_ok else ''}a positive number")
    return v


def positive_float(text: str) -> float:
    """A length or scale: a finite number above 0."""
    return _finite(text, zero_ok=False)


SCALE_RANGE_UM_PER_PX = (1e-3, 1e4)    # 1 nm to 10 mm a pixel: beyond any microscope or overview lens
MAX_INTERVAL_S = 86_400.0             # a day: a longer wait between frames is a typing slip


def scale_um_per_px(text: str) -> float:
    """A nominal pixel scale, within what a lens can give."""
    v = _finite(text, zero_ok=False)
    lo, hi = SCALE_RANGE_UM_PER_PX
    if not lo <= v <= hi:
        raise argparse.ArgumentTypeError(f"{text} µm/px is no pixel scale of a camera (from {lo:g} to {hi:g} µm/px)")
    return v


def interval_s(text: str) -> float:
    """A wait between frames in s: 0 or more (a finite number), at most a day."""
    v = _finite(text, zero_ok=True)
    if v > MAX_INTERVAL_S:
        raise argparse.ArgumentTypeError(f"{text} s is more than a day ({MAX_INTERVAL_S:g} s) between frames")
    return v


def check_port(port: str | None) -> None:
    """A controller's serial port, when given, is not blank: an unset $PORT in a script must not
    leave the simulator answering for the table."""
    if port is not None and not port.strip():
        raise UserError("--port is empty: give the controller's serial port, or leave --port out for the simulator")


def halt_table(stage, who: str) -> None:
    """Stop the table after Ctrl-C and say where it stopped (closing the port stops nothing: the
    controller would run its queued moves to the end)."""
    try:
        stage.stop()
    except Exception as exc:   # the interrupt is told in any case; this says the table may still move
        print(f"ledloc {who}: the table could not be stopped ({exc}); use the machine's own stop.",
              file=sys.stderr)
        return
    try:
        st = stage.status()
        where = f" at X {st.x_um:.1f} µm, Y {st.y_um:.1f} µm"
    except Exception:          # stopped, but the position is not to be had: say the first part
        where = ""
    print(f"ledloc {who}: the table was stopped{where}", file=sys.stderr)
