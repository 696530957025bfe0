"""The GenICam camera against Aravis' fake GigE Vision camera on loopback (real GVCP/GVSP).

Skipped, with the reason, where Aravis, PyGObject or arv-fake-gv-camera-0.8 is missing.
"""

import json
import sys
import time

import numpy as np
import pytest

from ledloc_gui.hardware import registry
from ledloc_gui.hardware.acquisition import FrameGrabber
from childproc import isolated
from netns import run_isolated
from ledloc_gui.hardware.cameras import fake_gv, genicam_support
from ledloc_gui.hardware.cameras.genicam_camera import GenICamCamera
from ledloc_gui.hardware.errors import DeviceDisconnected, DeviceError, DeviceNotFound

REASON = fake_gv.unavailable_reason()
needs_fake = pytest.mark.skipif(REASON is not None, reason=f"fake GigE Vision camera unavailable: {REASON}")


@pytest.fixture
def fake():
    cam = fake_gv.FakeGvCamera()
    try:
        cam.start()
    except RuntimeError as exc:
        pytest.skip(str(exc))
    yield cam
    cam.stop()


@pytest.fixture
def camera(fake):
    cams = []

    def make(**options):
        options = {"device": fake.address, "region": "0,0,160,120", "frame_rate": 100.0, **options}
        cam = GenICamCamera(**options)
        cam.open()
        cams.append(cam)
        return cam

    yield make
    for c in cams:
        c.close()


def id_step(a, b):
    """Frames between two GigE Vision block ids, which count 1..65535 and wrap (the fake
    camera starts near the wrap on purpose)."""
    return (b - a) % 65535


def wait_for(pred, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    pytest.fail(f"{what} did not happen within {timeout_s} s")


def test_without_aravis_the_plugin_imports_and_says_what_to_install(monkeypatch):
    monkeypatch.setattr(genicam_support, "_aravis_mod", None)
    monkeypatch.setitem(sys.modules, "gi", None)          # as if PyGObject were not installed
    with pytest.raises(DeviceError) as err:
        GenICamCamera(device="127.0.0.1").open()
    assert "gir1.2-aravis-0.8" in str(err.value) and "ledloc[genicam]" in str(err.value)
    res = registry.open_device("camera", "genicam", {"device": "127.0.0.1"})
    assert res.fell_back and "Aravis" in res.messages[0]


def test_bad_options_are_refused_before_any_device_is_touched():
    with pytest.raises(ValueError, match="trigger"):
        GenICamCamera(trigger="hardware")
    with pytest.raises(ValueError, match="region"):
        GenICamCamera(region="0,0,0,10")
    with pytest.raises(ValueError, match="2 buffers"):
        GenICamCamera(buffers=1)
    assert GenICamCamera(region="1:2:30:40").settings() == {"dropped_frames": 0, "reconnects": 0,
                                                           "connected": False, "grey": True}
    assert GenICamCamera._parse_region("1:2:30:40") == (1, 2, 30, 40)


@needs_fake
def test_discovery_finds_the_fake_camera():
    # discovery broadcasts on every interface: run it where loopback is the only one
    r = run_isolated("""
        import json
        from ledloc_gui.hardware.cameras import fake_gv
        from ledloc_gui.hardware.cameras.genicam_camera import GenICamCamera
        with fake_gv.FakeGvCamera() as fake:
            found = {d.id: d for d in GenICamCamera.list_devices()}
            d = found[fake.device_id]
            with GenICamCamera(**d.options) as cam:
                print(json.dumps({"label": d.label, "options": d.options, "size": int(cam.grab().image.size),
                                  "name": cam.name}))
    """)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert "127.0.0.1" in got["label"]
    assert got["options"] == {"device": "127.0.0.1"}     # opens and streams on loopback
    assert got["size"] > 0 and "Aravis Fake" in got["name"]


@needs_fake
def test_free_run_delivers_frames_of_the_region(camera):
    cam = camera()
    frames = [cam.grab() for _ in range(3)]
    assert [f.index for f in frames] == [1, 2, 3]
    for f in frames:
        assert f.image.shape == (120, 160) and f.image.dtype == np.uint8
        assert f.image.std() > 0                       # the fake camera draws a pattern
    assert frames[2].timestamp >= frames[0].timestamp
    assert cam.sensor_size == (160, 120)
    assert cam.settings()["pixel_format"] == "Mono8"


@needs_fake
def test_free_run_returns_the_newest_frame_not_a_queued_one(camera):
    cam = camera()
    first = cam.grab()
    time.sleep(0.2)                                    # about 20 frames at 100 frames/s
    assert id_step(first.meta["frame_id"], cam.grab().meta["frame_id"]) > 2


@needs_fake
def test_software_trigger_delivers_one_frame_per_grab(camera):
    cam = camera(trigger="software")
    ids = []
    for _ in range(3):
        ids.append(cam.grab().meta["frame_id"])
        time.sleep(0.1)                                # free run would send ~10 frames meanwhile
    assert [id_step(a, b) for a, b in zip(ids, ids[1:])] == [1, 1]
    cam.set("trigger", "free")
    a = cam.grab().meta["frame_id"]
    time.sleep(0.1)
    assert id_step(a, cam.grab().meta["frame_id"]) > 2


@needs_fake
def test_mono16_gives_16_bit_frames(camera):
    cam = camera(pixel_format="Mono16")
    f = cam.grab()
    assert f.image.dtype == np.uint16 and f.image.max() > 255
    cam.set("pixel_format", "Mono8")
    assert cam.grab().image.dtype == np.uint8


@needs_fake
def test_exposure_gain_and_region_change_on_a_running_camera(camera):
    cam = camera()
    cam.set("exposure_ms", 2.5)
    cam.set("gain", 3.0)
    s = cam.settings()
    assert s["exposure_ms"] == pytest.approx(2.5) and s["gain"] == pytest.approx(3.0)
    assert cam.grab().exposure_ms == pytest.approx(2.5)
    cam.set("region", "16,8,200,100")
    f = cam.grab()
    assert f.image.shape == (100, 200) and cam.sensor_size == (200, 100)
    assert cam.settings()["region"] == (16, 8, 200, 100)
    with pytest.raises(ValueError, match="between"):
        cam.set("exposure_ms", 1e9)
    with pytest.raises(KeyError):
        cam.set("white_balance", 1)
    assert cam.grab().image.shape == (100, 200)        # still streaming after the refusals


@needs_fake
def test_settings_change_while_a_grabber_streams(camera):
    cam = camera()
    grabber = FrameGrabber(cam)
    grabber.start()
    try:
        for region, shape in (("0,0,64,48", (48, 64)), ("10,10,120,80", (80, 120))):
            cam.set("region", region)
            wait_for(lambda: grabber.latest() is not None and grabber.latest().image.shape == shape,
                     10, f"frames of {shape}")
        cam.set("pixel_format", "Mono16")
        wait_for(lambda: grabber.latest().image.dtype == np.uint16, 10, "16-bit frames")
        assert grabber.error is None
    finally:
        assert grabber.stop()


@needs_fake
def test_a_full_buffer_pool_counts_dropped_frames(request):
    if isolated(request):      # it runs Aravis' stream threads to their edge cases
        return
    camera = request.getfixturevalue('camera')
    cam = camera(buffers=2, frame_rate=200.0)
    cam.grab()
    time.sleep(0.3)                                    # nobody takes frames: the pool overflows
    cam.grab()
    assert cam.dropped_frames > 0
    assert cam.settings()["dropped_frames"] == cam.dropped_frames


@needs_fake
def test_unplugged_mid_stream_is_reported_and_recovers(request):
    if isolated(request):      # it runs Aravis' stream threads to their edge cases
        return
    fake = request.getfixturevalue('fake')
    camera = request.getfixturevalue('camera')
    cam = camera(region="0,0,96,64", pixel_format="Mono16")
    grabber = FrameGrabber(cam)
    grabber.start()
    try:
        wait_for(lambda: grabber.frames >= 3, 10, "the first frames")
        fake.stop()                                    # as if the cable were pulled
        wait_for(lambda: grabber.error and "stopped answering" in grabber.error, 20, "the loss report")
        last = grabber.latest()
        assert last is not None and last.image.shape == (64, 96)   # the last good frame stays
        assert not cam.connected
        fake.start()
        n = grabber.frames
        wait_for(lambda: grabber.frames > n and grabber.error is None, 20, "the reconnection")
    finally:
        assert grabber.stop(timeout=10)
    assert cam.reconnects == 1 and cam.connected
    f = cam.grab()
    assert f.image.shape == (64, 96) and f.image.dtype == np.uint16   # settings came back with it


@needs_fake
def test_a_loss_between_triggered_grabs_is_noticed_by_the_heartbeat(request):
    if isolated(request):      # it runs Aravis' stream threads to their edge cases
        return
    fake = request.getfixturevalue('fake')
    camera = request.getfixturevalue('camera')
    cam = camera(trigger="software")
    cam.grab()
    fake.stop()
    wait_for(lambda: cam._lost_flag.is_set(), 20, "Aravis' control-lost signal")
    with pytest.raises(DeviceDisconnected, match="stopped answering"):
        cam.grab()
    fake.start()
    wait_for(lambda: _grabs(cam), 20, "the reconnection")
    assert cam.reconnects == 1 and cam.settings()["trigger"] == "software"


def _grabs(cam):
    try:
        return cam.grab().image.shape == (120, 160)
    except DeviceError:
        return False


@needs_fake
def test_a_camera_that_is_not_there_is_a_plain_error(request):
    if isolated(request):      # it runs Aravis' stream threads to their edge cases
        return
    fake = request.getfixturevalue('fake')
    fake.stop()
    with pytest.raises(DeviceNotFound, match="cannot be opened") as err:
        GenICamCamera(device="127.0.0.1").open()
    assert "cable" in str(err.value)
