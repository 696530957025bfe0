"""Small helpers the commands share."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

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


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write to a temporary file beside the target, then rename: never a half-written file."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_json_atomic(path: str | os.PathLike, obj: Any) -> None:
    write_atomic(path, (json.dumps(obj, indent=1) + "\n").encode())


def positive_int(text: str) -> int:
    import argparse

    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text} is negative; give 0 or more")
    return v
