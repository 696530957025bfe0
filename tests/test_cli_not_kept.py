"""Work done, its output not kept (a full disk): exit 1 with what was kept, not "bad input" (2)."""

import errno
import json

import numpy as np

from ledloc_gui.cli import main


def full_disk_after(n_ok: int, match: str = ""):
    """A write_atomic that takes n_ok writes (of paths containing match), then finds the disk full."""
    import ledloc_gui.core.files as files

    real, seen = files.write_atomic, []

    def write(path, data, *a, **k):
        if match in str(path):
            seen.append(path)
            if len(seen) > n_ok:
                raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, data, *a, **k)
    return write


def test_simulate_tells_which_frames_were_written(tmp_path, capsys, monkeypatch):
    import ledloc_gui.commands.simulate as simulate

    monkeypatch.setattr(simulate, "write_atomic", full_disk_after(1, ".png"))
    assert main(["simulate", "--frames", "3", "--out", str(tmp_path / "f")]) == 1
    err = capsys.readouterr().err
    assert "cannot write frame 1" in err and "frame 0 was written" in err and "free some space" in err
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == ["frame_0000.json", "frame_0000.png"]


def test_calibrate_prints_the_fit_when_its_profile_cannot_be_written(tmp_path, capsys, monkeypatch):
    import ledloc_gui.core.files as files

    uv = np.array([(x, y) for x in (-400, 0, 400) for y in (-300, 0, 300)], float)
    p = tmp_path / "pairs.csv"
    p.write_text("u_px,v_px,x_um,y_um\n" + "".join(f"{u},{v},{6 * u},{6 * v}\n" for u, v in uv))
    monkeypatch.setattr(files, "write_atomic", full_disk_after(0))
    assert main(["calibrate", str(p), "--model", "similarity", "--json",
                 "--save-profile", str(tmp_path / "prof.json")]) == 1
    out = capsys.readouterr()
    assert json.loads(out.out)["params"]["scale_um_per_px"] == 6.0
    assert "the profile could not be written" in out.err and not (tmp_path / "prof.json").exists()
    # a path that cannot be written at all is refused before the fit, as bad input
    assert main(["calibrate", str(p), "--save-profile", str(tmp_path / "no" / "such" / "dir.json")]) == 2


def test_results_csv_on_a_full_disk_is_not_kept(tmp_path, capsys, monkeypatch):
    import ledloc_gui.core.files as files

    assert main(["station", "--seed", "5", "repeatability", "--frames", "2"]) == 0
    capsys.readouterr()
    monkeypatch.setattr(files, "write_atomic", full_disk_after(0, "runs.csv"))
    assert main(["results", "--csv", str(tmp_path / "runs.csv")]) == 1
    assert "No space left on device (free some space" in capsys.readouterr().err


def test_record_tells_how_many_frames_it_kept(tmp_path, capsys, monkeypatch):
    import ledloc_gui.hardware.cameras.recording as recording

    monkeypatch.setattr(recording, "write_atomic", full_disk_after(2, "frame_"))
    assert main(["station", "record", "--frames", "4", "--out", str(tmp_path / "rec")]) == 1
    err = capsys.readouterr().err
    assert "No space left on device" in err and "2 frames of 4 kept in" in err
    assert len(list((tmp_path / "rec").glob("frame_*.png"))) == 2


def test_a_command_started_with_stdout_or_stderr_closed_still_runs(tmp_path):
    import shlex
    import subprocess
    import sys

    cli = f"{shlex.quote(sys.executable)} -m ledloc_gui.cli"
    out = tmp_path / "f"
    r = subprocess.run(["sh", "-c", f"{cli} simulate --frames 1 --out {shlex.quote(str(out))} >&- 2>&-"],
                       timeout=120)
    assert r.returncode == 0 and (out / "frame_0000.png").exists()
    png = shlex.quote(str(out / "frame_0000.png"))
    r = subprocess.run(["sh", "-c", f"{cli} detect {png} 2>&-"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "whole chips" in r.stdout


def test_an_interrupted_simulate_says_which_frames_are_of_an_earlier_run(tmp_path, capsys, monkeypatch):
    import ledloc_gui.commands.simulate as simulate

    out = str(tmp_path / "f")
    assert main(["simulate", "--seed", "1", "--frames", "4", "--out", out]) == 0
    real, pngs = simulate.write_atomic, []

    def ctrl_c_at_the_third(path, data):
        if str(path).endswith(".png"):
            pngs.append(path)
            if len(pngs) == 3:
                raise KeyboardInterrupt
        return real(path, data)

    monkeypatch.setattr(simulate, "write_atomic", ctrl_c_at_the_third)
    capsys.readouterr()
    assert main(["simulate", "--seed", "2", "--frames", "4", "--out", out]) == 130
    err = capsys.readouterr().err
    assert "interrupted after 2 of 4 frames" in err
    assert "also holds 1 frame(s) of an earlier run (frame_0003.png)" in err
