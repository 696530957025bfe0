"""Atomic writes: the whole new content or the old one, with the mode a plain write would give."""

import os
import stat
import sys

import pytest

from ledloc_gui.core.files import write_atomic


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX modes")
def test_a_new_file_gets_the_umask_mode_and_a_replaced_one_keeps_its_own(tmp_path):
    old = os.umask(0o022)
    os.umask(old)
    p = tmp_path / "a.csv"
    write_atomic(p, b"one\n")
    assert p.read_bytes() == b"one\n"
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~old
    os.chmod(p, 0o640)
    write_atomic(p, b"two\n")
    assert p.read_bytes() == b"two\n" and stat.S_IMODE(p.stat().st_mode) == 0o640
    assert [f.name for f in tmp_path.iterdir()] == ["a.csv"]          # no temporary file left


def test_a_failed_write_keeps_the_previous_file(tmp_path, monkeypatch):
    p = tmp_path / "b.json"
    write_atomic(p, b"good")

    def broken(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", broken)
    with pytest.raises(OSError):
        write_atomic(p, b"half")
    assert p.read_bytes() == b"good" and [f.name for f in tmp_path.iterdir()] == ["b.json"]
