"""The OpenCV camera on a generated video file (VideoCapture's own path), and on a stand-in
capture device for what a file cannot show: driver settings and unplugging."""

import sys
import threading
import time

import cv2
import numpy as np
import pytest

from ledloc_gui.hardware.acquisition import FrameGrabber
from ledloc_gui.hardware.cameras import opencv_camera
from ledloc_gui.hardware.cameras.opencv_camera import OpenCVCamera, parse_source, write_test_video
from ledloc_gui.hardware.errors import CameraError, DeviceDisconnected, DeviceNotFound


@pytest.fixture
def video(tmp_path):
    return write_test_video(tmp_path / "clip.avi", frames=5)


def level(f):
    return float(f.image[-4:, -4:].mean())      # the flat part of the frame (20 + 20·i)


def test_a_video_file_replays_in_order_as_grey(video):
    with OpenCVCamera(source=str(video), fps=500, loop=False) as cam:
        frames = [cam.grab() for _ in range(5)]
        assert cam.sensor_size == (96, 64)
        with pytest.raises(CameraError, match="has ended"):
            cam.grab()
    assert not cam.is_open
    assert [round(level(f) / 20) for f in frames] == [1, 2, 3, 4, 5]
    assert all(f.image.shape == (64, 96) and f.image.dtype == np.uint8 for f in frames)
    assert [f.meta["pos_ms"] for f in frames] == sorted(f.meta["pos_ms"] for f in frames)
    assert all(b.index > a.index and b.timestamp >= a.timestamp for a, b in zip(frames, frames[1:]))


def test_a_video_file_loops_and_can_keep_colour(video):
    with OpenCVCamera(source=str(video), fps=500, grey=False) as cam:
        frames = [cam.grab() for _ in range(7)]
    assert frames[0].image.shape == (64, 96, 3)
    assert [round(level(f) / 20) for f in frames] == [1, 2, 3, 4, 5, 1, 2]
    assert frames[0].meta["exposure_known"] is False and frames[0].exposure_ms > 0


def test_a_slow_reader_still_gets_every_frame_of_a_file(video):
    with OpenCVCamera(source=str(video), fps=500, loop=False) as cam:
        a = cam.grab()
        time.sleep(0.1)
        assert cam.grab().index == a.index + 1


def test_settings_a_file_cannot_have_are_refused_plainly(video):
    with OpenCVCamera(source=str(video), fps=500) as cam:
        with pytest.raises(CameraError, match="video file has no exposure"):
            cam.set("exposure_ms", 5)
        with pytest.raises(KeyError):
            cam.set("focus", 1)
        s = cam.settings()
        assert s["width"] == 96 and s["loop"] is True and s["driver"]


def test_what_cannot_be_opened_says_so(tmp_path):
    with pytest.raises(DeviceNotFound, match="There is no video file"):
        OpenCVCamera(source=str(tmp_path / "none.avi")).open()
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"this is not a video" * 100)
    with pytest.raises(DeviceNotFound, match="cannot be opened|delivered no frame"):
        OpenCVCamera(source=str(junk)).open()
    with pytest.raises(ValueError, match="backend"):
        OpenCVCamera(backend="quicktime")
    assert parse_source("2") == 2 and parse_source("rtsp://h/x") == "rtsp://h/x"


class StandInCapture:
    """Enough of cv2.VideoCapture to be a USB camera: frames until ``unplugged`` is set."""

    unplugged = threading.Event()
    refuse = set()
    opened = []

    def __init__(self, source, api=cv2.CAP_ANY, *params):
        self.props = {cv2.CAP_PROP_FPS: 30.0}
        self.alive = not self.unplugged.is_set()
        self.n = 0
        StandInCapture.opened.append(self)

    def isOpened(self):
        return self.alive

    def read(self):
        time.sleep(0.002)
        if self.unplugged.is_set() or not self.alive:
            return False, None
        self.n += 1
        return True, np.full((6, 8, 3), self.n % 200, np.uint8)

    def set(self, prop, value):
        if prop in self.refuse:
            return False
        self.props[prop] = value
        return True

    def get(self, prop):
        return self.props.get(prop, 0.0)

    def getBackendName(self):
        return "V4L2"

    def release(self):
        self.alive = False


@pytest.fixture
def stand_in(monkeypatch):
    StandInCapture.unplugged.clear()
    StandInCapture.refuse = set()
    StandInCapture.opened = []
    monkeypatch.setattr(opencv_camera.cv2, "VideoCapture", StandInCapture)
    monkeypatch.setattr(opencv_camera, "RECONNECT_S", 0.05)
    return StandInCapture


def test_exposure_goes_to_the_driver_in_its_own_unit(stand_in):
    with OpenCVCamera(source=0, exposure_ms=5, gain=2) as cam:
        cap = stand_in.opened[-1]
        assert cap.props[cv2.CAP_PROP_AUTO_EXPOSURE] == 1          # V4L2 manual mode
        assert cap.props[cv2.CAP_PROP_EXPOSURE] == 50              # 100 µs units
        assert cam.grab().exposure_ms == 5
        stand_in.refuse = {cv2.CAP_PROP_GAIN}
        with pytest.raises(CameraError, match=r"driver \(V4L2\) does not let ledloc set the gain"):
            cam.set("gain", 4)
        cam.set("exposure_ms", 2)
        assert cap.props[cv2.CAP_PROP_EXPOSURE] == 20
        assert cam.settings()["exposure_ms"] == 2


def test_a_slow_reader_of_a_live_camera_gets_the_newest_frame(stand_in):
    with OpenCVCamera(source=0) as cam:
        a = cam.grab()
        time.sleep(0.1)                                        # the stand-in makes ~50 frames meanwhile
        assert cam.grab().index - a.index > 2


def wait_for(pred, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.01)
    pytest.fail(f"{what} did not happen within {timeout_s} s")


def test_unplugged_mid_stream_is_reported_and_reconnects(stand_in):
    cam = OpenCVCamera(source=0, timeout_s=2)
    grabber = FrameGrabber(cam)
    grabber.start()
    try:
        wait_for(lambda: grabber.frames >= 3, 5, "the first frames")
        stand_in.unplugged.set()
        wait_for(lambda: "stopped delivering frames; it may have been unplugged" in (grabber.error or ""),
                 5, "the loss report")
        assert grabber.latest() is not None                        # the last good frame stays
        with pytest.raises(DeviceDisconnected):
            cam.grab()
        n_caps, n = len(stand_in.opened), grabber.frames
        stand_in.unplugged.clear()
        wait_for(lambda: grabber.frames > n and grabber.error is None, 5, "the reconnection")
        assert len(stand_in.opened) > n_caps and grabber.latest().image.shape == (6, 8)
    finally:
        assert grabber.stop()
        cam.close()


def test_a_device_that_is_not_there_is_a_plain_error(stand_in):
    stand_in.unplugged.set()
    with pytest.raises(DeviceNotFound, match="camera 0 cannot be opened.*plugged in"):
        OpenCVCamera(source=0).open()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="lists /dev/video nodes on Linux")
def test_usb_cameras_are_listed_with_the_option_that_opens_them(stand_in, monkeypatch):
    monkeypatch.setattr(opencv_camera.glob, "glob", lambda pattern: ["/dev/video2", "/dev/video0", "/dev/vide"])
    found = OpenCVCamera.list_devices()
    assert [d.options for d in found] == [{"source": 0}, {"source": 2}]
    assert "V4L2" in found[0].label
