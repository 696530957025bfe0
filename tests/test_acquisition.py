"""The frame grabber: newest frame only, and pacing for a camera whose frames cost us the drawing."""

import time

from ledloc_gui.hardware.acquisition import FrameGrabber


class CountingCamera:
    """Delivers a frame on every grab at once and counts them."""

    sensor_size = (8, 8)
    is_open = True

    def __init__(self):
        self.grabs = 0

    def grab(self):
        from types import SimpleNamespace

        self.grabs += 1
        time.sleep(0.001)
        return SimpleNamespace(index=self.grabs, offset=(0, 0))


def test_a_paced_grabber_keeps_at_most_one_frame_ahead_of_its_consumer():
    cam = CountingCamera()
    g = FrameGrabber(cam, paced=True)
    g.PACE_TIMEOUT_S = 5.0
    g.start()
    try:
        time.sleep(0.3)
        assert cam.grabs == 2, "one frame, then one ahead, then it waits"
        g.latest()
        time.sleep(0.3)
        assert cam.grabs == 4
    finally:
        assert g.stop(1.0)


def test_an_unpaced_grabber_runs_at_the_camera_rate():
    cam = CountingCamera()
    g = FrameGrabber(cam)
    g.start()
    try:
        time.sleep(0.3)
        assert cam.grabs > 20
        assert g.latest().index >= cam.grabs - 1
    finally:
        assert g.stop(1.0)
