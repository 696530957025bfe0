"""``ledloc simulate``: frames, truth beside them, determinism, and bad input."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from ledloc_gui.cli import main


def test_simulate_writes_frames_with_truth(tmp_path, capsys):
    assert main(["simulate", "--preset", "paper", "--seed", "4", "--frames", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.count("whole chips") == 3
    positions = []
    for i in range(3):
        img = cv2.imread(str(tmp_path / f"frame_{i:04d}.png"), cv2.IMREAD_UNCHANGED)
        truth = json.loads((tmp_path / f"frame_{i:04d}.json").read_text())
        assert img.shape == (truth["camera"]["height"], truth["camera"]["width"])
        assert truth["camera"]["alpha_deg"] == 2.78 and truth["image"] == f"frame_{i:04d}.png"
        assert truth["chips"], "a frame of the wafer shows chips"
        xy = np.array([[c["x"], c["y"]] for c in truth["chips"]])
        assert np.all((xy >= 0) & (xy <= [img.shape[1] - 1, img.shape[0] - 1]))
        bright = img[np.rint(xy[:, 1]).astype(int), np.rint(xy[:, 0]).astype(int)]
        assert np.median(bright) > truth["camera"]["background"] + 30
        for key in ("x", "y", "angle_deg", "width", "height", "id"):
            assert key in truth["chips"][0]
        positions.append(tuple(truth["table"]["encoder_um"]))
    assert len(set(positions)) == 3, "frames step the table across the wafer"


def test_simulate_is_deterministic_for_a_seed(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        assert main(["simulate", "--seed", "9", "--frames", "1", "--out", str(d)]) == 0
    assert (a / "frame_0000.png").read_bytes() == (b / "frame_0000.png").read_bytes()
    assert json.loads((a / "frame_0000.json").read_text()) == json.loads((b / "frame_0000.json").read_text())


def test_simulate_json_summary(tmp_path, capsys):
    assert main(["simulate", "--frames", "2", "--chip", "35mil", "--out", str(tmp_path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert len(summary["frames"]) == 2 and summary["truth_params"]["scale_um_per_px"] > 0
    truth = json.loads((tmp_path / "frame_0000.json").read_text())
    assert truth["wafer"]["chip"] == "35mil"


@pytest.mark.parametrize("args,needle", [
    (["--preset", "bogus"], "invalid choice: 'bogus'"),
    (["--frames", "-3"], "-3 is too small; give 1 or more"),
    (["--frames", "0"], "0 is too small; give 1 or more"),      # nothing to do is no run
    (["--seed", "-5"], "-5 is too small; give 0 or more"),
    (["--frames", "many"], "'many' is not a whole number"),
    (["--chip", "3mil"], "invalid choice"),
])
def test_bad_input_gets_one_clear_line(tmp_path, args, needle):
    r = subprocess.run([sys.executable, "-m", "ledloc_gui.cli", "simulate", "--out", str(tmp_path / "o"), *args],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert needle in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_an_output_path_that_is_a_file_is_told_so(tmp_path, capsys):
    from ledloc_gui.cli import main

    f = tmp_path / "afile"
    f.write_text("")
    assert main(["simulate", "--out", str(f)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_unwritable_output_folder_gets_one_clear_line(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    r = subprocess.run([sys.executable, "-m", "ledloc_gui.cli", "simulate", "--out", str(blocker / "frames")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "cannot create the output folder" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_a_raster_beyond_the_travel_is_refused_before_any_frame_is_written(tmp_path, capsys):
    from ledloc_gui.cli import main

    out = tmp_path / "frames"
    assert main(["simulate", "--frames", "1700", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "reaches beyond the table's travel" in err and "at most" in err and "frame 0" not in err
    assert not any(out.iterdir())


def test_a_frame_whose_image_cannot_be_written_leaves_no_truth_behind(tmp_path, capsys, monkeypatch):
    """The pair is written truth first and taken back when the image fails (Ctrl-C or a full
    disk between the two): never a frame of one file."""
    from ledloc_gui.commands import simulate

    calls = []

    def interrupted_on(n, real):
        def write(path, data):
            calls.append(path)
            if len(calls) == n:
                raise KeyboardInterrupt
            return real(path, data)
        return write
    # the fourth write is the second file of the second frame
    monkeypatch.setattr(simulate, "write_atomic", interrupted_on(4, simulate.write_atomic))
    monkeypatch.setattr(simulate, "write_json_atomic", interrupted_on(4, simulate.write_json_atomic))
    assert main(["simulate", "--frames", "3", "--out", str(tmp_path)]) == 130     # as Ctrl-C ends it
    assert "interrupted" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frame_0000.json", "frame_0000.png"]
    # the same again into that folder: the earlier run's image of the frame cut off goes too, not
    # left without a truth (the new truth had replaced its own)
    calls.clear()
    assert main(["simulate", "--frames", "3", "--out", str(tmp_path)]) == 130
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frame_0000.json", "frame_0000.png"]


def test_a_rerun_with_fewer_frames_says_the_folder_holds_an_earlier_runs(tmp_path, capsys):
    assert main(["simulate", "--frames", "4", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    assert main(["simulate", "--frames", "2", "--seed", "7", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "also holds 2 frame(s) of an earlier run (frame_0002.png … frame_0003.png)" in err
