"""Plugin discovery, the contract every plugin keeps, and the visible fallback to the simulator."""

import contextlib

import numpy as np
import pytest

from ledloc_gui.hardware import registry
from ledloc_gui.hardware.camera import Camera, Frame
from ledloc_gui.hardware.errors import PluginError
from ledloc_gui.hardware.sim.camera import SimCamera
from ledloc_gui.hardware.sim.clock import VirtualClock
from ledloc_gui.hardware.sim.stage import SimStage
from ledloc_gui.hardware.sim.station import SimStation, set_shared_station
from ledloc_gui.hardware.stage import Stage, StageState


@pytest.fixture(autouse=True)
def _instant_shared_station():
    set_shared_station(SimStation("default", seed=1, clock=VirtualClock()))


@pytest.fixture
def extra_plugins():
    added = []

    def add(kind, name, value):
        registry.add_entry_point(kind, name, value)
        added.append((kind, name))

    yield add
    for kind, name in added:
        registry.remove_entry_point(kind, name)


def _contract_options(factory):
    """Options under which a plugin runs on the simulated station (plugins may declare them)."""
    return getattr(factory, "contract_options", dict)()


@contextlib.contextmanager
def _contract_setup(factory):
    """A plugin may say why it cannot run here (``contract_skip_reason()``) and may bring up
    what it needs for the test (``contract_context()``, yielding its options)."""
    reason = getattr(factory, "contract_skip_reason", lambda: None)()
    if reason:
        pytest.skip(reason)
    if hasattr(factory, "contract_context"):
        with factory.contract_context() as options:
            yield options
    else:
        yield _contract_options(factory)


def test_project_registers_its_own_devices_as_entry_points():
    assert registry.discover("camera")["sim"].load() is SimCamera
    assert registry.discover("stage")["sim"].load() is SimStage


@pytest.mark.parametrize("name", sorted(registry.discover("camera")))
def test_camera_plugin_contract(name):
    factory = registry.load_factory("camera", name)
    with _contract_setup(factory) as options:
        _check_camera_contract(factory(**options))


def _check_camera_contract(cam):
    assert isinstance(cam, Camera)
    with cam:
        assert cam.is_open
        f = cam.grab()
        assert isinstance(f, Frame)
        w, h = cam.sensor_size
        assert f.image.shape[:2] == (h, w)
        assert f.image.dtype in (np.uint8, np.uint16)
        assert f.exposure_ms > 0
        g = cam.grab()
        assert g.timestamp >= f.timestamp and g.index > f.index
        assert isinstance(cam.settings(), dict)
    assert not cam.is_open


@pytest.mark.parametrize("name", sorted(registry.discover("stage")))
def test_stage_plugin_contract(name):
    factory = registry.load_factory("stage", name)
    stage = factory(**_contract_options(factory))
    assert isinstance(stage, Stage)
    with stage:
        st = stage.status()
        assert st.state in (StageState.IDLE, StageState.ALARM)
        if st.state is StageState.ALARM:
            stage.home()
        x, y = stage.position()
        tx = x - 1_000 if x - 1_000 >= stage.travel.x_min else x + 1_000
        stage.move_to(tx, y)
        assert stage.position() == pytest.approx((tx, y), abs=1.0)
        assert stage.status().state is StageState.IDLE
        with pytest.raises(Exception) as err:
            stage.move_to(stage.travel.x_max + 1_000, y)
        assert "travel" in str(err.value)
        assert stage.position() == pytest.approx((tx, y), abs=1.0)


def test_a_plugin_that_fails_to_import_is_reported_and_the_simulator_takes_over(extra_plugins):
    extra_plugins("camera", "broken", "no_such_module_for_ledloc:Camera")
    assert "broken" in registry.discover("camera")
    with pytest.raises(PluginError, match="could not be loaded"):
        registry.load_factory("camera", "broken")
    res = registry.open_device("camera", "broken")
    assert res.fell_back and res.name == "sim"
    assert isinstance(res.device, SimCamera) and res.device.is_open
    assert len(res.messages) == 1
    assert "'broken'" in res.messages[0] and "simulated camera instead" in res.messages[0]


def test_a_plugin_that_fails_to_connect_is_reported_and_the_simulator_takes_over(extra_plugins):
    extra_plugins("camera", "flaky", "simhelpers:FailingCamera")
    res = registry.open_device("camera", "flaky", {"index": 3})
    assert res.fell_back
    assert "camera 3 is not connected" in res.messages[0]
    assert res.device.grab().image.size > 0
    # the device's own words for the operator, not its class's name
    assert "CameraError" not in res.messages[0] and "DeviceNotFound" not in res.messages[0]


def test_an_unknown_plugin_name_falls_back_with_a_message():
    res = registry.open_device("stage", "acme-xy")
    assert res.fell_back and isinstance(res.device, SimStage)
    assert "No stage plugin named 'acme-xy'" in res.messages[0]


def test_a_working_plugin_does_not_fall_back():
    res = registry.open_device("stage", "sim")
    assert not res.fell_back and res.messages == []


def test_unknown_device_kind_is_a_plugin_error():
    with pytest.raises(PluginError, match="unknown device kind"):
        registry.discover("microscope")


def test_a_device_choice_refused_leaves_the_shared_simulated_station(extra_plugins):
    """open_devices without the fallback raises for a device that fails, and the station the
    simulated plugins share stays the one in use (a refused choice had replaced it)."""
    from ledloc_gui.hardware.devices import open_devices
    from ledloc_gui.hardware.sim.station import shared_station

    extra_plugins("camera", "acme-cam", "simhelpers:FailingCamera")
    extra_plugins("stage", "acme-xy", "simhelpers:FailingCamera")
    in_use = shared_station()
    for camera, stage in (("acme-cam", "sim"), ("sim", "acme-xy")):
        with pytest.raises(PluginError, match="could not be opened"):
            open_devices(camera, stage, preset="ideal", seed=4, fallback=False)
        assert shared_station() is in_use
