"""``ledloc detect``: the command-line contract (DESIGN.md section 7) and its handling of bad input."""

from __future__ import annotations

import json
import os

import cv2
import numpy as np
import pytest

from ledloc_gui.cli import main
from test_detection import SIZE, sim_frame


@pytest.fixture(scope="module")
def frame_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("frames")
    img, truth = sim_frame(11, (23.0, -41.0))
    paths = {"grey": d / "grey.png", "deep": d / "deep.png", "colour": d / "colour.png"}
    cv2.imwrite(str(paths["grey"]), img)
    cv2.imwrite(str(paths["deep"]), img.astype(np.uint16) * 257)
    cv2.imwrite(str(paths["colour"]), np.dstack([img] * 3))
    return paths, truth


def run(capsys, *argv):
    try:
        code = main(["detect", *map(str, argv)])
    except SystemExit as exc:                # argparse refuses an argument
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def test_json_contract(frame_files, capsys):
    paths, truth = frame_files
    code, out, err = run(capsys, paths["grey"], "--chip-size-px", f"{SIZE[0]:.3f}x{SIZE[1]:.3f}", "--json")
    assert code == 0 and err == ""
    doc = json.loads(out)
    assert {"image", "width", "height", "seconds_per_frame", "chips"} <= set(doc)
    assert (doc["width"], doc["height"]) == (400, 300) and doc["image"] == str(paths["grey"])
    chips = doc["chips"]
    assert chips and {"x", "y", "angle_deg", "width", "height", "partial", "flags"} <= set(chips[0])
    whole = [c for c in chips if not c["partial"]]
    assert len(whole) == len(truth["chips"])
    for t in truth["chips"]:                 # pixel convention: centre of the top-left pixel = (0, 0)
        d = min(np.hypot(c["x"] - t["x"], c["y"] - t["y"]) for c in whole)
        assert d < 0.03
    assert all(c["flags"] == ["partial"] or "partial" not in c["flags"] for c in chips)


def test_several_images_deep_and_colour_agree(frame_files, capsys):
    paths, _ = frame_files
    code, out, _ = run(capsys, paths["grey"], paths["deep"], paths["colour"], "--json", "--repeat", "3")
    assert code == 0
    docs = json.loads(out)
    assert isinstance(docs, list) and len(docs) == 3
    xs = [sorted(round(c["x"], 2) for c in d["chips"] if not c["partial"]) for d in docs]
    assert xs[0] == xs[1] == xs[2]
    assert all(d["seconds_per_frame"] > 0 for d in docs)


def test_without_a_size_the_json_gives_the_size_measured_beside_the_rough_one(frame_files, capsys):
    paths, truth = frame_files
    code, out, _ = run(capsys, paths["grey"], "--json")
    doc = json.loads(out)
    tw, th = truth["chips"][0]["width"], truth["chips"][0]["height"]
    # the blobs' rough size filtered them; the chips' own median is what the detector measured
    assert doc["chip_size_measured_px"] == pytest.approx([tw, th], abs=0.05)
    assert abs(doc["chip_size_px"][0] - tw) > abs(doc["chip_size_measured_px"][0] - tw)


def test_table_output_without_size(frame_files, capsys):
    paths, truth = frame_files
    code, out, _ = run(capsys, paths["grey"])
    assert code == 0
    assert f"{len(truth['chips'])} whole chips" in out and "ms per frame" in out


def test_repeatability_over_frames_of_a_still_scene(frame_files, capsys):
    paths, _ = frame_files
    code, out, _ = run(capsys, paths["grey"], paths["deep"], "--repeatability", "--scale-um-per-px", "10.58",
                       "--json")
    assert code == 0
    rep = json.loads(out)["repeatability"]
    assert rep["summary"]["chips"] > 5 and rep["summary"]["std_x_px"] < 1e-3   # the same pixels twice
    code, _, err = run(capsys, paths["grey"], "--repeatability")
    assert code == 2 and "at least two images" in err
    crop = paths["grey"].parent / "crop.png"
    cv2.imwrite(str(crop), cv2.imread(str(paths["grey"]), cv2.IMREAD_UNCHANGED)[:-8])
    code, _, err = run(capsys, paths["grey"], crop, "--repeatability")
    assert code == 2 and "the images differ in size" in err


def test_an_image_without_chips_is_an_empty_list(tmp_path, capsys):
    for name, img in (("black.png", np.zeros((80, 120), np.uint8)), ("grey.png", np.full((80, 120), 90, np.uint8))):
        p = tmp_path / name
        cv2.imwrite(str(p), img)
        code, out, err = run(capsys, p, "--json")
        assert code == 0 and json.loads(out)["chips"] == [] and err == ""


def _png_header(width: int, height: int) -> bytes:
    """A PNG's signature, header (8-bit grey) and the start of its pixel data: what a decoder
    reads before it decodes a row."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(bytes(1000)))


@pytest.mark.parametrize("content, words", [(None, "no such file"), (b"", "the file is empty"),
                                            (b"\x89PNG\r\n\x1a\n" + b"\0" * 40, "damaged"),
                                            (b"just some text", "not an image"),
                                            (_png_header(40000, 40000), "more pixels than can be decoded")])
def test_unreadable_files_are_one_line_and_a_nonzero_exit(tmp_path, capsys, content, words):
    p = tmp_path / "frame.png"
    if content is not None:
        p.write_bytes(content)
    code, out, err = run(capsys, p, "--json")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and words in err and "Traceback" not in err


def test_an_image_too_large_to_decode_costs_only_its_own_line(tmp_path, capsys):
    """OpenCV raises for a header beyond its pixel limit (it returns None for a damaged file):
    the other images of the batch are still measured."""
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), np.full((64, 80), 30, np.uint8))
    huge = tmp_path / "huge.png"
    huge.write_bytes(_png_header(40000, 40000))
    code, out, err = run(capsys, good, huge, "--json")
    assert code == 2 and [d["image"] for d in json.loads(out)] == [str(good)]
    assert "huge.png" in err and "more pixels than can be decoded" in err and "OpenCV" not in err


def test_a_folder_is_not_an_image(tmp_path, capsys):
    code, _, err = run(capsys, tmp_path)
    assert code == 2 and "folder" in err


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="POSIX pipes")
def test_a_pipe_or_a_device_is_refused_not_read_forever(tmp_path, capsys):
    fifo = tmp_path / "frame.png"
    os.mkfifo(fifo)
    code, _, err = run(capsys, fifo)
    assert code == 2 and "a device or a pipe" in err
    link = tmp_path / "zero.png"
    link.symlink_to("/dev/zero")
    code, _, err = run(capsys, link)
    assert code == 2 and "a device or a pipe" in err


@pytest.mark.parametrize("size, words", [("60", "not a chip size"), ("axb", "not a chip size"),
                                         ("2x2", "too small"), ("-5x4", "--chip-size-px")])
def test_bad_chip_size_argument(frame_files, capsys, size, words):
    paths, _ = frame_files
    code, _, err = run(capsys, paths["grey"], "--chip-size-px", size)
    assert code == 2 and words in err and err.count("\n") == 1


@pytest.mark.parametrize("args, words", [(["--repeat", "0"], "give 1 or more"),
                                         (["--repeatability", "--scale-um-per-px", "nan"], "positive number"),
                                         (["--repeatability", "--scale-um-per-px", "-6"], "positive number")])
def test_bad_counts_and_scales(frame_files, capsys, args, words):
    paths, _ = frame_files
    code, _, err = run(capsys, paths["grey"], paths["grey"], *args)
    assert code == 2 and words in err and err.count("\n") == 1


def test_a_scale_without_repeatability_is_told_as_ignored(frame_files, capsys):
    paths, _ = frame_files
    code, out, err = run(capsys, paths["grey"], "--scale-um-per-px", "6", "--json")
    assert code == 0 and json.loads(out)["chips"]
    assert err.count("\n") == 1 and "--scale-um-per-px is for --repeatability" in err and "ignored" in err


def test_wrong_chip_size_is_explained(frame_files, capsys):
    paths, _ = frame_files
    code, out, err = run(capsys, paths["grey"], "--chip-size-px", "150x130", "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["chips"] == [] and doc["warnings"]
    assert "warning" in err and "60 x 52" in err and "150 x 130" in err


@pytest.mark.parametrize("size, words", [("500x500", "no chip of 500 x 500 px found"),   # far too big
                                         ("10x10", "no chip of 10 x 10 px found"),      # far too small
                                         ("48x42", "most chips measure about 60 x 52 px, not 48 x 42 px")])
def test_every_wrong_chip_size_is_explained(frame_files, capsys, size, words):
    import warnings as pywarnings

    paths, _ = frame_files
    with pywarnings.catch_warnings():
        pywarnings.simplefilter("error")             # and no numpy warning on the way
        code, out, err = run(capsys, paths["grey"], "--chip-size-px", size, "--json")
    assert code == 0 and words in err
    assert any(words in w for w in json.loads(out)["warnings"])


def test_the_right_chip_size_gets_no_warning(frame_files, capsys):
    paths, _ = frame_files
    code, out, err = run(capsys, paths["grey"], "--chip-size-px", "60x52", "--json")
    assert code == 0 and not json.loads(out)["warnings"] and "warning" not in err


def test_an_interrupt_before_the_command_starts_is_one_line(capsys, monkeypatch):
    from ledloc_gui import cli

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["detect", "x.png"]) == 130
    err = capsys.readouterr().err
    assert err.strip() == "ledloc: interrupted"


def test_a_reader_that_goes_away_is_no_traceback(capsys, monkeypatch, tmp_path):
    from ledloc_gui import cli
    from ledloc_gui.commands import detect

    def gone(args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(detect, "run", gone)
    assert cli.main(["detect", str(tmp_path / "x.png")]) == 1
    assert "Traceback" not in capsys.readouterr().err


def test_a_damaged_png_is_one_line_even_at_the_file_descriptor(tmp_path, capfd):
    from ledloc_gui.cli import main

    ok, png = cv2.imencode(".png", (np.arange(64 * 64) % 251).astype(np.uint8).reshape(64, 64))
    data = bytearray(png.tobytes())
    data[60:80] = b"\xff" * 20                     # spoils the compressed rows: libpng complains
    p = tmp_path / "damaged.png"
    p.write_bytes(bytes(data))
    assert main(["detect", str(p)]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "damaged.png" in err and "libpng" not in err, err


def test_among_several_images_a_bad_one_is_told_and_the_others_measured(frame_files, tmp_path, capsys):
    paths, _ = frame_files
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    code, out, err = run(capsys, paths["grey"], str(bad), paths["deep"], "--json")
    assert code == 2
    docs = json.loads(out)
    assert [d["image"] for d in docs] == [str(paths["grey"]), str(paths["deep"])]
    assert err.count("\n") == 1 and "bad.png" in err
