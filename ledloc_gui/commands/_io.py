"""Small helpers the commands share."""

from __future__ import annotations

import os
from pathlib import Path

from . import UserError


def ensure_writable_dir(path: str | os.PathLike) -> Path:
    d = Path(path)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create the output folder {str(d)!r}: {exc.strerror or exc}") from None
    if not d.is_dir():
        raise UserError(f"the output path {str(d)!r} is not a folder")
    if not os.access(d, os.W_OK | os.X_OK):
        raise UserError(f"the output folder {str(d)!r} is not writable")
    return d


def positive_int(text: str) -> int:
    import argparse

    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text} is negative; give 0 or more")
    return v
