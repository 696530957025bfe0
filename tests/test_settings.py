"""The settings file: defaults, round trip, damaged and foreign files never stop a start."""

import json

from ledloc_gui.core.settings import DEFAULTS, SETTINGS_VERSION, Settings


def test_defaults_when_there_is_no_file(tmp_path):
    s = Settings.load(tmp_path / "settings.json")
    assert s.data == DEFAULTS and s.messages == []


def test_round_trip_keeps_values(tmp_path):
    p = tmp_path / "settings.json"
    s = Settings.load(p)
    s.set("hardware", "stage", "grbl")
    s.set("hardware", "stage_options", {"port": "/dev/ttyUSB0", "baud": 115200})
    s.save()
    t = Settings.load(p)
    assert t.get("hardware", "stage") == "grbl"
    assert t.get("hardware", "stage_options") == {"port": "/dev/ttyUSB0", "baud": 115200}
    assert json.loads(p.read_text())["version"] == SETTINGS_VERSION


def test_wrong_types_and_unknown_keys_fall_back_to_defaults(tmp_path):
    p = tmp_path / "settings.json"
    p.write_text(json.dumps({"version": 1, "ui": {"jog_step_um": "lots", "jog_speed_um_s": 5000},
                             "hardware": {"seed": 3}, "mystery": 1}))
    s = Settings.load(p)
    assert s.get("ui", "jog_step_um") == DEFAULTS["ui"]["jog_step_um"]
    assert s.get("ui", "jog_speed_um_s") == 5000
    assert s.get("hardware", "seed") == 3
    assert "mystery" not in s.data


def test_a_file_from_a_newer_version_is_kept_aside(tmp_path):
    p = tmp_path / "settings.json"
    p.write_text(json.dumps({"version": SETTINGS_VERSION + 1}))
    s = Settings.load(p)
    assert s.data == DEFAULTS
    assert "unknown settings version" in s.messages[0]
    assert len(list(tmp_path.glob("settings.json.damaged-*"))) == 1 and not p.exists()


def test_garbage_bytes_are_kept_aside(tmp_path):
    p = tmp_path / "settings.json"
    p.write_bytes(b"\xff\xfe\x00garbage")
    s = Settings.load(p)
    assert s.data == DEFAULTS and s.messages
    s.save()
    assert json.loads(p.read_text())["version"] == SETTINGS_VERSION


def test_save_leaves_no_temporary_files(tmp_path):
    p = tmp_path / "sub" / "settings.json"
    Settings.load(p).save()
    assert [f.name for f in p.parent.iterdir()] == ["settings.json"]


def _load_with(tmp_path, ui=None, hardware=None):
    p = tmp_path / "settings.json"
    p.write_text(json.dumps({"version": 1, "ui": ui or {}, "hardware": hardware or {}}))
    return p, Settings.load(p)


def test_values_beyond_what_the_controls_hold_are_told_and_their_defaults_used(tmp_path):
    """A jog speed a control would clamp to the table's top speed, NaN, a negative count: not
    taken, told, and the file as it was copied aside; the good values stay in use."""
    p, s = _load_with(tmp_path, ui={"jog_speed_um_s": 2_000_000, "record_interval_s": float("nan"),
                                    "record_frames": -5, "jog_step_um": 500.0, "wizard_frames": 500,
                                    "wizard_returns": 0})
    assert s.get("ui", "jog_speed_um_s") == DEFAULTS["ui"]["jog_speed_um_s"]
    assert s.get("ui", "record_interval_s") == 0.0 and s.get("ui", "record_frames") == 0
    assert s.get("ui", "jog_step_um") == 500.0, "the good value is kept"
    (msg,) = s.messages
    assert "ui.jog_speed_um_s = 2000000 is outside 100 to 500000" in msg
    assert "ui.record_interval_s = nan is not a number" in msg and "ui.record_frames = -5 is outside" in msg
    assert "ui.wizard_frames = 500 is outside 2 to 100" in msg, "what the wizard's box holds"
    assert s.get("ui", "wizard_returns") == 0 and "wizard_returns" not in msg, "0: the wizard's own default"
    kept = [f for f in tmp_path.iterdir() if ".damaged-" in f.name]
    assert len(kept) == 1 and kept[0].name in msg and json.loads(kept[0].read_text())["ui"]["record_frames"] == -5
    assert p.exists(), "the file itself stays (its good values are in use)"


def test_a_jog_step_the_panel_does_not_offer_is_told(tmp_path):
    _, s = _load_with(tmp_path, ui={"jog_step_um": 7.0})
    assert s.get("ui", "jog_step_um") == DEFAULTS["ui"]["jog_step_um"]
    assert "ui.jog_step_um = 7.0 is none of 1, 5, 10, 50, 100, 500, 1000, 5000" in s.messages[0]


def test_damaged_entries_of_free_groups_are_dropped_one_by_one(tmp_path):
    """A camera's saved exposure that is no group of numbers, or a window state that is no
    base64, stopped the window from starting (a traceback, on every start)."""
    _, s = _load_with(tmp_path, ui={"window_state": "é"},
                      hardware={"camera_settings": {"sim": 5, "opencv": {"exposure_ms": 4.0}},
                                "camera_options": {"index": [1]}, "stage_options": {"port": "/dev/ttyUSB0"},
                                "sim_swaps": {"default/0": ["25mil"], "paper/1": {"x": 1}}})
    hw = s.data["hardware"]
    assert hw["camera_settings"] == {"opencv": {"exposure_ms": 4.0}}
    assert hw["camera_options"] == {} and hw["stage_options"] == {"port": "/dev/ttyUSB0"}
    assert hw["sim_swaps"] == {"default/0": ["25mil"]}
    assert s.get("ui", "window_state") == ""
    (msg,) = s.messages
    for told in ("hardware.camera_settings.sim = 5 is not a group of numbers", "hardware.camera_options.index",
                 "hardware.sim_swaps.paper/1", "ui.window_state is not a saved window state"):
        assert told in msg


def test_many_bad_values_are_counted_not_all_listed(tmp_path):
    _, s = _load_with(tmp_path, hardware={"camera_settings": {f"cam{i}": i for i in range(40)}})
    assert s.data["hardware"]["camera_settings"] == {}
    assert "and 34 more" in s.messages[0] and len(s.messages[0]) < 1000
