"""Shared fixtures: fresh simulated hardware and settings for every test, Qt warnings fail."""

from __future__ import annotations

import gc
import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import pytest

from ledloc_gui.hardware.sim import station as sim_station
from ledloc_gui.hardware.sim.clock import VirtualClock
from ledloc_gui.hardware.sim.station import SimStation


@pytest.fixture
def clock() -> VirtualClock:
    """Simulated time that jumps forward on sleep: motion takes no real time."""
    return VirtualClock()


@pytest.fixture
def station(clock) -> SimStation:
    """A fresh `default` simulated station on an instant clock."""
    return SimStation("default", seed=7, clock=clock)


@pytest.fixture(autouse=True)
def _fresh_hardware(tmp_path, monkeypatch):
    """No test sees another's shared simulated station, settings or data folders."""
    sim_station.set_shared_station(None)
    monkeypatch.setenv("LEDLOC_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.setenv("LEDLOC_DATA_DIR", str(tmp_path / "data"))
    yield
    sim_station.set_shared_station(None)


@pytest.fixture(autouse=True)
def _qt_garbage_in_the_main_thread(request):
    """As the app does (gui/gc_guard.py): while windows and their worker threads live, the
    cycle collector runs only here, so it never frees a Qt object from a worker thread."""
    if "qtbot" not in request.fixturenames:
        yield
        return
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        from PySide6 import QtWidgets

        app = QtWidgets.QApplication.instance()
        if app is not None:
            app.processEvents()
        gc.collect()
        gc.enable()
