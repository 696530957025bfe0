"""The image-folder camera on generated frames: order, bit depth, looping, and faulty data."""

import time

import cv2
import numpy as np
import pytest

from ledloc_gui.hardware.acquisition import FrameGrabber
from ledloc_gui.hardware.cameras import open_image_camera
from ledloc_gui.hardware.cameras.folder_camera import FolderCamera
from ledloc_gui.hardware.errors import CameraError, DeviceNotFound


def write(path, img):
    assert cv2.imwrite(str(path), img), path
    return path


def level_frames(folder, names, dtype=np.uint8, step=10):
    """Frame k is a flat image of level (k + 1) * step, written under names[k]."""
    folder.mkdir(exist_ok=True)
    for k, name in enumerate(names):
        write(folder / name, np.full((12, 16), (k + 1) * step, dtype))
    return folder


def levels(cam, n):
    return [int(cam.grab().image[0, 0]) for _ in range(n)]


def test_frames_replay_in_natural_name_order_with_their_bit_depth(tmp_path):
    names = ["f_1.png", "f_2.tif", "f_10.bmp", "f_11.tiff"]
    level_frames(tmp_path / "d", names)
    (tmp_path / "d" / "notes.txt").write_text("not an image")
    with FolderCamera(path=str(tmp_path / "d"), rate=0, loop=False) as cam:
        assert cam.frame_count == 4 and cam.sensor_size == (16, 12)
        assert levels(cam, 4) == [10, 20, 30, 40]
        with pytest.raises(CameraError, match="has ended"):
            cam.grab()
        assert cam.finished


def test_16_bit_frames_stay_16_bit(tmp_path):
    level_frames(tmp_path / "d", ["a.png", "b.tif"], np.uint16, step=20_000)
    with FolderCamera(path=str(tmp_path / "d"), rate=0) as cam:
        f = cam.grab()
        assert f.image.dtype == np.uint16 and f.image.max() == 20_000
        assert cam.grab().image.max() == 40_000


def test_loop_wraps_and_time_keeps_rising(tmp_path):
    level_frames(tmp_path / "d", ["a.png", "b.png"])
    with FolderCamera(path=str(tmp_path / "d"), rate=0, loop=True) as cam:
        frames = [cam.grab() for _ in range(5)]
    assert [int(f.image[0, 0]) for f in frames] == [10, 20, 10, 20, 10]
    assert [f.index for f in frames] == [1, 2, 3, 4, 5]
    assert all(b.timestamp > a.timestamp for a, b in zip(frames, frames[1:]))
    assert frames[2].meta["loop"] == 1
    with FolderCamera(path=str(tmp_path / "d"), rate="0", loop="off") as cam:   # options as typed text
        assert levels(cam, 2) == [10, 20] and cam.finished


def test_replay_rate_paces_the_frames(tmp_path):
    level_frames(tmp_path / "d", ["a.png", "b.png", "c.png"])
    with FolderCamera(path=str(tmp_path / "d"), rate=20) as cam:
        t0 = time.monotonic()
        for _ in range(3):
            cam.grab()
        assert time.monotonic() - t0 >= 2 / 20 * 0.9          # a lower bound only: never flaky
    with pytest.raises(ValueError, match="rate"):
        FolderCamera(path=str(tmp_path / "d"), rate=-1)


def test_colour_becomes_grey_unless_asked_to_keep_it(tmp_path):
    img = np.zeros((8, 10, 3), np.uint8)
    img[:, :, 2] = 200                                         # pure red in BGR
    write(tmp_path / "c.png", img)
    with FolderCamera(path=str(tmp_path), rate=0) as cam:
        g = cam.grab().image
        assert g.ndim == 2 and 50 < g[0, 0] < 70                # 0.299 * 200
    with FolderCamera(path=str(tmp_path), rate=0, grey=False) as cam:
        assert cam.grab().image.shape == (8, 10, 3)


def test_a_single_image_is_a_still_camera(tmp_path):
    p = write(tmp_path / "one.png", np.full((5, 7), 77, np.uint8))
    cam = open_image_camera(p, rate=0)
    try:
        assert cam.is_open and cam.sensor_size == (7, 5)
        assert levels(cam, 3) == [77, 77, 77]
    finally:
        cam.close()
    (tmp_path / "bad.txt").write_text("x")
    with pytest.raises(DeviceNotFound, match="not a PNG, TIFF or BMP"):
        open_image_camera(tmp_path / "bad.txt")


def test_a_folder_with_no_images_says_so(tmp_path):
    (tmp_path / "readme.txt").write_text("nothing here")
    with pytest.raises(DeviceNotFound, match="holds no PNG, TIFF or BMP images"):
        FolderCamera(path=str(tmp_path)).open()
    with pytest.raises(DeviceNotFound, match="There is no folder or image"):
        FolderCamera(path=str(tmp_path / "missing")).open()
    with pytest.raises(DeviceNotFound, match="No folder or image given"):
        FolderCamera()


def test_a_damaged_file_is_skipped_with_its_name(tmp_path):
    level_frames(tmp_path / "d", ["a.png", "c.png"])
    (tmp_path / "d" / "b.png").write_bytes(b"\x89PNG\r\n\x1a\n broken")
    with FolderCamera(path=str(tmp_path / "d"), rate=0, loop=False) as cam:
        assert int(cam.grab().image[0, 0]) == 10
        with pytest.raises(CameraError, match="b.png could not be read: the file is damaged"):
            cam.grab()
        assert int(cam.grab().image[0, 0]) == 20                # replay goes on after it
        assert cam.skipped == ["b.png"]


def test_the_grabber_keeps_the_last_good_frame_over_a_damaged_one(tmp_path):
    level_frames(tmp_path / "d", ["a.png"])
    (tmp_path / "d" / "b.png").write_bytes(b"garbage")
    cam = FolderCamera(path=str(tmp_path / "d"), rate=200, loop=False)
    grabber = FrameGrabber(cam)
    grabber.start()
    try:
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and "has ended" not in (grabber.error or ""):
            time.sleep(0.01)
        assert "has ended" in (grabber.error or "")
        assert cam.skipped == ["b.png"]
        assert int(grabber.latest().image[0, 0]) == 10
    finally:
        assert grabber.stop()
        cam.close()


def test_a_folder_of_damaged_files_cannot_be_opened(tmp_path):
    for n in ("a.png", "b.tif"):
        (tmp_path / n).write_bytes(b"not really")
    with pytest.raises(DeviceNotFound, match="None of the 2 images"):
        FolderCamera(path=str(tmp_path)).open()


def test_float_images_are_refused_in_plain_words(tmp_path):
    write(tmp_path / "f.tif", np.ones((4, 4), np.float32))
    write(tmp_path / "g.tif", np.ones((4, 4), np.uint8))
    with FolderCamera(path=str(tmp_path), rate=0, loop=False) as cam:
        with pytest.raises(CameraError, match="f.tif has float32 pixels; ledloc reads 8-bit and 16-bit"):
            cam.grab()
        assert cam.grab().image.dtype == np.uint8


def test_seek_and_settings(tmp_path):
    level_frames(tmp_path / "d", ["a.png", "b.png", "c.png"])
    with FolderCamera(path=str(tmp_path / "d"), rate=0) as cam:
        cam.set("position", 2)
        assert levels(cam, 1) == [30]
        s = cam.settings()
        assert s["frames"] == 3 and s["position"] == 0 and s["loop"] is True
        with pytest.raises(ValueError, match="position"):
            cam.set("position", 3)
        with pytest.raises(KeyError):
            cam.set("exposure_ms", 2)
