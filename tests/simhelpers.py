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


def _one_holder_camera():
    from ledloc_gui.hardware.errors import DeviceError
    from ledloc_gui.hardware.sim.camera import SimCamera

    class OneHolderCamera(SimCamera):
        """A camera plugin that one holder at a time may open (as most USB and GigE cameras):
        the simulated camera, refused while another instance holds it."""

        holders = 0

        def __init__(self, **options):
            super().__init__()
            self._mine = False

        def open(self):
            if OneHolderCamera.holders:
                raise DeviceError("the camera is in use by another program")
            super().open()
            OneHolderCamera.holders += 1
            self._mine = True

        def close(self):
            if self._mine:
                OneHolderCamera.holders -= 1
                self._mine = False
            super().close()

    return OneHolderCamera


OneHolderCamera = _one_holder_camera()
