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


@pytest.mark.skipif(sys.platform == "win32", reason="symbolic links and FIFOs")
def test_a_link_is_followed_and_kept(tmp_path):
    target = tmp_path / "real.json"
    target.write_bytes(b"old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_atomic(link, b"new")
    assert link.is_symlink() and target.read_bytes() == b"new"


@pytest.mark.skipif(sys.platform == "win32", reason="FIFOs")
def test_a_pipe_is_written_to_not_replaced(tmp_path):
    import threading

    fifo = tmp_path / "out"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(open(fifo, "rb").read()), daemon=True)
    reader.start()
    write_atomic(fifo, b"rows\n")
    reader.join(10)
    assert got == [b"rows\n"] and stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_a_folder_is_refused(tmp_path):
    with pytest.raises(IsADirectoryError, match="is a folder"):
        write_atomic(tmp_path, b"x")


@pytest.mark.skipif(not os.path.exists("/dev/stdout"), reason="/dev/stdout")
def test_standard_output_by_name_is_written_through_wherever_it_points(tmp_path):
    import subprocess

    out = tmp_path / "out.txt"
    out.write_bytes(b"kept\n")
    code = "from ledloc_gui.core.files import write_atomic; write_atomic('/dev/stdout', b'rows\\n')"
    with open(out, "ab") as f:                       # the shell's >> out.txt
        subprocess.run([sys.executable, "-c", code], stdout=f, check=True)
    assert out.read_bytes() == b"kept\nrows\n", "appended, not renamed over"
    piped = subprocess.run([sys.executable, "-c", code], stdout=subprocess.PIPE, check=True)
    assert piped.stdout == b"rows\n"
