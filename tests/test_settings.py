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
