"""Recording from a camera into a folder the image-folder camera replays, table positions included."""

import threading
import time

import numpy as np
import pytest

from ledloc_gui.hardware.acquisition import FrameGrabber
from ledloc_gui.hardware.camera import Frame
from ledloc_gui.hardware.cameras.folder_camera import FolderCamera
from ledloc_gui.hardware.cameras.recording import (INDEX_NAME, INFO_NAME, LiveRecording, Recorder, RecordingError,
                                                   TrackPosition, read_index, record_sequence, save_frame)
from ledloc_gui.hardware.sim.camera import SimCamera
from ledloc_gui.hardware.sim.stage import SimStage


@pytest.fixture
def sim(station):
    cam, stage = SimCamera(station=station), SimStage(station=station)
    cam.open()
    stage.connect()
    yield cam, stage
    cam.close()
    stage.close()


def frame(img, i=1, t=0.0):
    return Frame(np.asarray(img), t, 2.0, 1.5, i)


def test_a_sequence_records_frames_times_and_table_positions_and_replays(sim, tmp_path):
    cam, stage = sim
    positions = []

    def step(n, f):                          # move the table between frames, as a scan would
        x, y = stage.position()
        positions.append((x, y))
        stage.move_to(x + 500.0, y)

    paths = record_sequence(cam, tmp_path / "rec", 3, stage=stage, progress=step)
    assert [p.name for p in paths] == ["frame_000000.png", "frame_000001.png", "frame_000002.png"]
    assert (tmp_path / "rec" / INFO_NAME).exists()
    index = read_index(tmp_path / "rec")
    assert [index[p.name]["table_um"] for p in paths] == [pytest.approx(p, abs=0.01) for p in positions]
    with FolderCamera(path=str(tmp_path / "rec"), rate=0, loop=False) as replay:
        got = [replay.grab() for _ in range(3)]
    rec_t = [index[p.name]["timestamp_s"] for p in paths]
    assert [g.timestamp for g in got] == pytest.approx([t - rec_t[0] for t in rec_t], abs=1e-5)
    assert [g.meta["table_um"] for g in got] == [pytest.approx(p, abs=0.01) for p in positions]
    assert got[0].exposure_ms == pytest.approx(cam.settings()["exposure_ms"])
    assert got[1].meta["table_um"][0] - got[0].meta["table_um"][0] == pytest.approx(500.0, abs=0.01)


def test_16_bit_frames_come_back_bit_for_bit(tmp_path):
    img = (np.arange(20 * 30, dtype=np.uint32).reshape(20, 30) * 97 % 65536).astype(np.uint16)
    save_frame(frame(img), tmp_path / "r")
    with FolderCamera(path=str(tmp_path / "r"), rate=0) as cam:
        back = cam.grab()
    assert back.image.dtype == np.uint16 and np.array_equal(back.image, img)
    assert back.gain == 1.5 and "table_um" not in back.meta


def test_tiff_recordings_replay_too(tmp_path):
    rec = Recorder(tmp_path / "r", fmt="tiff")
    rec.add(frame(np.full((4, 5), 9, np.uint8)), table_um=(1.0, 2.0))
    assert rec.paths[0].suffix == ".tif"
    with FolderCamera(path=str(tmp_path / "r"), rate=0) as cam:
        f = cam.grab()
    assert f.image[0, 0] == 9 and f.meta["table_um"] == (1.0, 2.0)


def test_saving_the_current_frame_appends_but_a_new_recording_never_mixes(tmp_path):
    save_frame(frame(np.zeros((4, 4), np.uint8)), tmp_path / "r")
    p = save_frame(frame(np.ones((4, 4), np.uint8)), tmp_path / "r", table_um=(3.0, 4.0))
    assert p.name == "frame_000001.png" and len(read_index(tmp_path / "r")) == 2
    with pytest.raises(RecordingError, match="already holds a recording of 2 frames"):
        Recorder(tmp_path / "r")


def test_recording_from_a_running_grabber_takes_each_frame_once(sim, tmp_path):
    cam, stage = sim
    grabber = FrameGrabber(cam)
    grabber.start()
    try:
        record_sequence(grabber, tmp_path / "r", 4, stage=stage)
    finally:
        grabber.stop()
    with open(tmp_path / "r" / INDEX_NAME) as fh:
        rows = fh.read().splitlines()[1:]
    indices = [int(r.split(",")[1]) for r in rows]
    assert len(indices) == 4 and len(set(indices)) == 4 and indices == sorted(indices)


def test_a_set_stop_event_ends_the_recording_early(sim, tmp_path):
    cam, _ = sim
    stop = threading.Event()
    paths = record_sequence(cam, tmp_path / "r", 10, stop=stop, progress=lambda n, f: n == 2 and stop.set())
    assert len(paths) == 2


def test_a_folder_that_cannot_be_written_is_a_plain_error(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(RecordingError, match="cannot be created"):
        Recorder(tmp_path / "file" / "sub")
    with pytest.raises(ValueError, match="format"):
        Recorder(tmp_path / "r", fmt="jpeg")
    with pytest.raises(ValueError, match="at least one"):
        record_sequence(SimCamera(), tmp_path / "r", 0)


def test_a_damaged_index_loses_only_the_metadata(tmp_path):
    save_frame(frame(np.full((3, 3), 5, np.uint8)), tmp_path / "r", table_um=(1.0, 1.0))
    (tmp_path / "r" / INDEX_NAME).write_text("file,index\nframe_000000.png,not-a-number\n")
    with FolderCamera(path=str(tmp_path / "r"), rate=0) as cam:
        f = cam.grab()
    assert f.image[0, 0] == 5 and "table_um" not in f.meta


def test_detection_on_a_replayed_recording_matches_the_live_frame(station, tmp_path):
    from ledloc_gui.core.detection import detect

    cam = SimCamera(station=station, mode="accurate")
    with cam:
        live = cam.grab()
    save_frame(live, tmp_path / "r")
    with FolderCamera(path=str(tmp_path / "r"), rate=0) as replay:
        again = replay.grab()
    chips = detect(live.image).chips()
    assert len(chips) > 10 and detect(again.image).chips() == chips


# ---- a live recording, beside the view -------------------------------------------------------------

@pytest.fixture
def live(tmp_path):
    """A real-time simulated station with its camera grabbed as the live view grabs it and the
    stage read out as the GUI reads it (frames and readouts on the host clock)."""
    from ledloc_gui.hardware.sim.clock import RealClock
    from ledloc_gui.hardware.sim.station import SimStation
    from ledloc_gui.hardware.stage_worker import StageController

    st = SimStation("default", seed=0, clock=RealClock())
    cam, stage = SimCamera(station=st), SimStage(station=st)
    stage.connect()
    grabber = FrameGrabber(cam, paced=True)
    grabber.start()
    ctl = StageController(stage)
    ctl.start()
    yield grabber, ctl
    ctl.shutdown()
    grabber.stop()
    cam.close()


def rows(folder):
    import csv
    return list(csv.DictReader((folder / INDEX_NAME).open()))


def test_a_live_recording_places_each_frame_where_the_table_was(live, tmp_path):
    """Frames taken while the table stands still get its position; frames taken while it moves
    are placed between the two readouts around them and say so: their error is within the
    distance between those readouts (the table moves straight). Order and count are kept;
    stop() ends it with every row written."""
    grabber, ctl = live
    truth = {}
    latest = grabber.latest

    def spy():                                   # the simulator's encoder at each frame, by index
        f = latest()
        if f is not None:
            truth[f.index] = f.meta["truth"]["table"]["encoder_um"]
        return f
    grabber.latest = spy
    rec = LiveRecording(grabber, tmp_path / "rec", position=TrackPosition(ctl.track)).start()
    time.sleep(0.3)
    ctl.move_to(160_000, 150_000, speed_um_s=10_000)          # 10 mm at 10 mm/s
    deadline = time.monotonic() + 10
    while ctl.stage.position()[0] < 159_999 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    assert rec.stop() and rec.error is None
    got = rows(tmp_path / "rec")
    assert len(got) == rec.frames == len(list((tmp_path / "rec").glob("frame_*.png"))) >= 10
    assert [r["file"] for r in got] == sorted(r["file"] for r in got)

    def err(r):
        x, y = truth[int(r["index"])]
        return np.hypot(float(r["table_x_um"]) - x, float(r["table_y_um"]) - y)
    known = [r for r in got if r["table_span_um"] != ""]
    still = [r for r in known if r["table_moving"] == "0"]
    moving = [r for r in known if r["table_moving"] == "1"]
    assert len(known) >= 0.8 * len(got) and len(still) >= 2 and len(moving) >= 3
    assert max(err(r) for r in still) <= 1.0                   # the encoder's resolution
    for r in moving:
        assert err(r) <= float(r["table_span_um"]) + 2.0, r    # within what the row says


def test_a_disk_fault_keeps_the_rows_of_the_frames_already_saved(live, tmp_path, monkeypatch):
    """Rows wait for a readout after their frame; a disk fault on the next image must not drop
    them: every image on the disk has its row, and the replay keeps the recorded times."""
    grabber, ctl = live

    class Late:                                   # rows are due a second after their frame
        wait_s = 1.0

        def ready(self, f):
            return time.monotonic() - f.host_time_s > 1.0

        def __call__(self, f):
            return (1.0, 2.0)

        def motion(self, f):
            return (0.0, False)
    import ledloc_gui.hardware.cameras.recording as recording
    real, calls = recording.write_atomic, []

    def fails_later(path, data):
        calls.append(path)
        if len(calls) > 4:                        # recording.json, then three frames
            raise OSError(28, "No space left on device")
        real(path, data)
    monkeypatch.setattr(recording, "write_atomic", fails_later)
    rec = LiveRecording(grabber, tmp_path / "rec", position=Late()).start()
    rec._thread.join(10)
    assert not rec.running and "No space left on device" in rec.error
    got = rows(tmp_path / "rec")
    assert [r["file"] for r in got] == sorted(p.name for p in (tmp_path / "rec").glob("frame_*.png"))
    assert len(got) == 3 and all(r["table_x_um"] == "1.000" for r in got)


def test_a_replay_keeps_recorded_times_when_rows_are_missing(tmp_path):
    for i in range(4):
        save_frame(frame(np.full((8, 8), i, np.uint8), i=i, t=10.0 + 0.25 * i), tmp_path / "r")
    index = tmp_path / "r" / INDEX_NAME
    lines = index.read_text().splitlines()
    index.write_text("\n".join(lines[:2] + lines[3:4]) + "\n")    # the 2nd and 4th rows lost
    with FolderCamera(path=str(tmp_path / "r"), rate=0, loop=False) as cam:
        t = [cam.grab().timestamp for _ in range(4)]
    assert t == pytest.approx([0.0, 0.25, 0.5, 0.75])


def test_a_folder_of_other_files_is_refused_but_an_empty_one_taken(tmp_path):
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "holiday.png").write_bytes(b"")
    with pytest.raises(RecordingError, match=r"is not empty \(1 file in it\)"):
        Recorder(tmp_path / "other")
    (tmp_path / "empty" / ".hidden").mkdir(parents=True)
    Recorder(tmp_path / "empty")                   # hidden files do not count
    Recorder(tmp_path / "empty")                   # nor the info of a recording of no frames
    with pytest.raises(RecordingError, match="is a file, not a folder"):
        Recorder(tmp_path / "other" / "holiday.png")


def test_a_replayed_frame_is_recorded_with_the_position_it_was_recorded_with(sim, tmp_path):
    cam, stage = sim
    save_frame(frame(np.zeros((8, 8), np.uint8)), tmp_path / "first", table_um=(1000.0, 2000.0))
    stage.move_to(123_000, 124_000)
    with FolderCamera(path=str(tmp_path / "first"), rate=0) as replay:
        record_sequence(replay, tmp_path / "again", 1, stage=stage)
    assert read_index(tmp_path / "again")["frame_000000.png"]["table_um"] == (1000.0, 2000.0)


def test_a_live_recording_stops_at_its_count_and_keeps_an_interval(live, tmp_path):
    grabber, ctl = live
    rec = LiveRecording(grabber, tmp_path / "rec", count=4, interval_s=0.2).start()
    rec._thread.join(10)
    assert not rec.running and rec.frames == 4 and rec.error is None
    t = np.array([float(r["timestamp_s"]) for r in rows(tmp_path / "rec")])
    due = t[0] + 0.2 * np.arange(4)
    assert len(t) == 4 and np.all(t >= due - 1e-6)            # none early
    assert t[-1] - due[-1] < 0.2                               # and no drift from each one's lateness


def test_a_live_recording_refuses_a_used_folder_and_tells_a_disk_fault(live, tmp_path, monkeypatch):
    grabber, ctl = live
    save_frame(frame(np.zeros((8, 8), np.uint8)), tmp_path / "used")
    with pytest.raises(RecordingError, match="already holds a recording of 1 frame"):
        LiveRecording(grabber, tmp_path / "used")
    rec = LiveRecording(grabber, tmp_path / "full")

    def no_space(path, data):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr("ledloc_gui.hardware.cameras.recording.write_atomic", no_space)
    rec.start()
    rec._thread.join(10)
    assert not rec.running and rec.frames == 0
    assert "No space left on device" in rec.error


def test_frames_a_station_job_takes_while_the_recording_waits_are_not_called_missed(live, tmp_path):
    grabber, ctl = live
    rec = LiveRecording(grabber, tmp_path / "rec").start()
    deadline = time.monotonic() + 10
    while rec.frames < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    grabber.pause()                          # a job takes the camera: its own grabs
    time.sleep(0.2)
    before = rec.skipped
    for _ in range(20):
        grabber.camera.grab()
    grabber.resume()
    n = rec.frames
    while rec.frames < n + 1 and time.monotonic() < deadline:
        time.sleep(0.002)
    across = rec.skipped - before            # the first frame after the pause
    assert rec.stop() and rec.error is None
    assert across < 20, across               # the job's 20 grabs are not frames it missed
