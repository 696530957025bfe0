"""Small builders for simulated scenes used by several tests."""

from __future__ import annotations

from ledloc_gui.hardware.sim.scenes import (  # noqa: F401  (shared with the benchmarks)
    intensity_centroid, projected_outline_centre, random_view_offsets, single_chip_station)


class FailingCamera:
    """A camera plugin whose device cannot be opened (for the fallback tests)."""

    def __init__(self, **options):
        self.options = options

    def open(self):
        from ledloc_gui.hardware.errors import DeviceNotFound

        raise DeviceNotFound("camera 3 is not connected")
