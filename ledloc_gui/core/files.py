"""Atomic file writing: a file is either the old good one or the whole new one."""

from __future__ import annotations

import errno
import json
import os
import stat
import tempfile
from pathlib import Path
from typing import Any


def plain_json(v):
    """v with numpy scalars and arrays made plain, and every non-finite number None: JSON has
    no NaN or Infinity (json.dumps would write them, and strict readers refuse the file)."""
    import numpy as np

    if isinstance(v, (np.floating, float)):
        return float(v) if np.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, dict):
        return {k: plain_json(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [plain_json(x) for x in v]
    return v


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _umask()    # read once: setting it to read it is not safe while other threads create files


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write to a temporary file beside the target, fsync, then rename over it. The file gets
    the mode a plain open() would give it (the temporary file's own is owner-only), or keeps
    the one of the file it replaces.

    A symbolic link is followed: the file it points to is replaced, the link kept. A target
    that is no regular file (a terminal, a pipe, /dev/null), or a descriptor's name
    (/dev/stdout, /dev/fd/N, whatever it was redirected to), is written to as it is, appending:
    renaming over it would put a plain file in the device's place, or replace what the shell
    was appending to. A disk device is refused."""
    given = Path(path)
    st, in_place = _target(given)
    if in_place:
        with open(given, "ab") as f:
            f.write(data)
        return
    path = Path(os.path.realpath(given))
    mode = st.st_mode & 0o7777 if st is not None else 0o666 & ~_UMASK
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            if hasattr(os, "fchmod"):          # not on Windows, where the mode means little
                os.fchmod(f.fileno(), mode)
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


def _target(given: Path):
    """(stat of the path as given or None, whether write_atomic writes it in place); a folder or
    a disk device is refused as write_atomic refuses it."""
    try:
        st = os.stat(given)                 # as given: /dev/stdout is whatever descriptor 1 is now
    except OSError:
        st = None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise IsADirectoryError(f"{given} is a folder, not a file")
    if st is not None and stat.S_ISBLK(st.st_mode):
        raise OSError(errno.EINVAL, f"{given} is a disk device, not a file")
    in_place = st is not None and (not stat.S_ISREG(st.st_mode) or str(given).startswith(("/dev/", "/proc/")))
    return st, in_place


def check_writable(path: str | os.PathLike) -> None:
    """Raise the OSError write_atomic(path) would meet, without writing anything: a target it
    writes in place must take writing; else its real folder must take a new file (tried with
    one: permission bits say nothing to root, nor of a read-only disk)."""
    given = Path(path)
    _, in_place = _target(given)
    if in_place:
        if not os.access(given, os.W_OK):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(given))
        return
    fd, tmp = tempfile.mkstemp(dir=Path(os.path.realpath(given)).parent, prefix=".ledloc-probe-")
    os.close(fd)
    os.unlink(tmp)


def write_json_atomic(path: str | os.PathLike, obj: Any) -> None:
    write_atomic(path, (json.dumps(obj, indent=1) + "\n").encode())


def aside_path(path: Path) -> Path:
    """A free name beside path for a damaged file kept aside: path.damaged-STAMP[-n]."""
    import time

    stamp = time.strftime("%Y%m%d-%H%M%S")
    target, n = path.with_name(f"{path.name}.damaged-{stamp}"), 1
    while target.exists():
        target, n = path.with_name(f"{path.name}.damaged-{stamp}-{n}"), n + 1
    return target
