"""``ledloc cameras``: the plugins and the devices each can see, and the lists the GUI uses."""

import json
import sys

import pytest

from ledloc_gui.cli import main
from netns import run_isolated
from ledloc_gui.hardware.cameras import fake_gv, genicam_support, open_camera, parse_options, plugin_info
from ledloc_gui.hardware.errors import DeviceError, DeviceNotFound


def test_every_camera_plugin_is_listed_with_a_description(capsys):
    assert main(["cameras", "--no-devices"]) == 0
    out = capsys.readouterr().out
    for name in ("sim", "opencv", "folder", "genicam"):
        assert f"\n{name}: " in "\n" + out
    assert "any folder of PNG, TIFF or BMP frames" in out


def test_json_lists_options_for_the_settings_form(capsys):
    assert main(["cameras", "opencv", "--no-devices", "--json"]) == 0
    (info,) = json.loads(capsys.readouterr().out)
    assert info["name"] == "opencv" and info["error"] is None
    names = [o["name"] for o in info["options"]]
    assert names[:2] == ["source", "backend"] and "exposure_ms" in names
    assert {p["name"] for p in plugin_info()} >= {"sim", "opencv", "folder", "genicam"}


def test_an_unknown_plugin_is_one_line_and_exit_2(capsys):
    assert main(["cameras", "hal9000"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no camera plugin named 'hal9000'" in err and "opencv" in err


def test_a_plugin_that_cannot_look_for_devices_says_why(capsys, monkeypatch):
    monkeypatch.setattr(genicam_support, "_aravis_mod", None)
    monkeypatch.setitem(sys.modules, "gi", None)
    assert main(["cameras", "genicam"]) == 0
    out = capsys.readouterr().out
    assert "cannot look for devices: GenICam cameras need Aravis" in out and "gir1.2-aravis-0.8" in out


@pytest.mark.skipif(fake_gv.unavailable_reason() is not None,
                    reason=f"fake GigE Vision camera unavailable: {fake_gv.unavailable_reason()}")
def test_the_fake_gige_camera_is_listed_with_the_option_that_opens_it():
    # discovery broadcasts on every interface: run it where loopback is the only one
    r = run_isolated("""
        from ledloc_gui.cli import main
        from ledloc_gui.hardware.cameras import fake_gv
        with fake_gv.FakeGvCamera():
            raise SystemExit(main(["cameras", "genicam"]))
    """)
    assert r.returncode == 0, r.stderr
    assert "Aravis Fake, serial GV01 (GigEVision, 127.0.0.1)" in r.stdout
    assert "[device=127.0.0.1]" in r.stdout


def test_command_line_options_are_typed_by_the_plugin():
    assert parse_options("opencv", ["source=0", "fps=30", "grey=no", "backend=v4l2"]) == \
        {"source": "0", "fps": 30.0, "grey": False, "backend": "v4l2"}
    with pytest.raises(ValueError, match="has no option 'zoom'"):
        parse_options("opencv", ["zoom=2"])
    with pytest.raises(ValueError, match="not a valid float"):
        parse_options("folder", ["rate=fast"])
    with pytest.raises(ValueError, match="one of"):
        parse_options("genicam", ["trigger=hardware"])
    with pytest.raises(ValueError, match="NAME=VALUE"):
        parse_options("folder", ["path"])


def test_open_camera_never_falls_back_to_the_simulator(tmp_path):
    with pytest.raises(DeviceNotFound, match="holds no PNG"):
        open_camera("folder", {"path": str(tmp_path)})
    with pytest.raises(DeviceError, match="rate"):
        open_camera("folder", {"path": str(tmp_path), "rate": -5})
    with pytest.raises(DeviceError, match="unexpected keyword"):
        open_camera("folder", {"colour": True})
