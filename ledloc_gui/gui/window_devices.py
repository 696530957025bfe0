"""The main window's devices: the hardware dialog and the devices it chooses, a recorded image
shown in place of the camera and back, and the simulated station's swaps resumed. A device
chosen that does not open leaves the station as it was; a stage left as it was stays open."""

from __future__ import annotations

from PySide6 import QtWidgets

from ..hardware.devices import Devices, open_camera, open_devices
from .hardware_dialog import HardwareDialog
from .station_actions import swaps_made


class DevicesMixin:
    """For MainWindow: needs its devices, settings, stage_panel, actions_, back_action,
    connection_label, report, _attach, _detach, _keep_camera_settings, _describe_devices and
    save_settings."""

    def switch_devices(self, devices: Devices) -> None:
        self._replace_devices(lambda: devices)

    def _replace_devices(self, make) -> None:
        """The window on the devices make() opens once the ones in use are closed; the jog
        settings kept."""
        step, speed = self.stage_panel.step_um, self.stage_panel.jog_speed_um_s
        self._keep_camera_settings()
        self._detach()
        self._attach(make())
        self.stage_panel.set_step_um(step)
        self.stage_panel.speed_spin.setValue(speed / 1000.0)
        self.back_action.setEnabled(False)

    def _open_image_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self, "Open image", "",
                                                        "Images (*.png *.tif *.tiff *.bmp)")
        if path:
            self.open_image(path)

    def _open_recording_dialog(self) -> None:
        start = self.settings.data["ui"].get("record_folder") or ""
        path = QtWidgets.QFileDialog.getExistingDirectory(self, "Open a recording (a folder of frames)", start)
        if path:
            self.open_image(path)

    def open_image(self, path: str) -> bool:
        """Show a recorded image (or replay a folder) in place of the camera, with the overlay;
        the table stays as it is. A file that cannot be read is told and nothing changes."""
        from ..hardware.cameras import open_image_camera

        if self.actions_.busy:            # the job has the camera and moves the table by it
            self.report(f"Finish or stop what is running before opening {path}.")
            return False
        try:
            cam = open_image_camera(path)
        except Exception as exc:
            self.report(f"Cannot open {path}: {exc}")
            return False
        if self.devices.camera_plugin != "image":
            self._live_camera = self.devices.camera_plugin      # what File → Back to the camera reopens
        self._swap_camera(cam, "image")
        self.connection_label.setText(f"image {path}  ·  {self._describe_devices()}")
        self.report(f"Showing {path}. File → Back to the live camera returns to the camera.")
        return True

    def back_to_camera(self) -> bool:
        """Leave a recorded image for the live camera it stood in for; the table, and on the
        simulated station its wafer, stay as they are."""
        d = self.devices
        if d.camera_plugin != "image":
            return False
        if self.actions_.busy:
            self.report("Finish or stop what is running before going back to the camera.")
            return False
        name, hw = self._live_camera, self.settings.data["hardware"]
        try:
            got = open_camera(name, hw["camera_options"] if name == hw["camera"] else {}, d.station)
        except Exception as exc:          # no simulated station to fall back on
            self.report(f"The camera could not be opened again: {exc}")
            return False
        self._swap_camera(got.device, got.name)
        for m in got.messages:
            self.report(m)
        self.report(f"Back to the live camera: {self._describe_devices()}.")
        return True

    def _swap_camera(self, cam, plugin: str) -> None:
        """The window on another camera, the stage (and the jog settings) kept."""
        self._release_camera()
        d = self.devices
        self._attach_camera(cam, plugin, d.station, d.fell_back)

    def _release_camera(self) -> None:
        """The camera closed and the window's work on it ended; the stage stays open."""
        self._keep_camera_settings()
        self._detach(close_stage=False)
        self.devices.camera.close()

    def _attach_camera(self, cam, plugin: str, station, fell_back: tuple, messages=()) -> None:
        """The window on a camera opened after _release_camera, with the stage it had."""
        d = self.devices
        self._attach(Devices(cam, d.stage, station, list(messages), plugin, d.stage_plugin, fell_back),
                     reuse_stage=True)
        self.back_action.setEnabled(plugin == "image")

    def hardware_in_use(self) -> dict:
        """The hardware this window runs on, in the settings' terms (the command line's --sim,
        --preset, --seed may differ from what the settings hold); fell_back: the kinds whose
        plugin failed and gave way to the simulator."""
        hw = self.settings.data["hardware"]
        d = self.devices
        # a recorded image shown in place of the camera: the camera it stands in for (which OK reopens)
        camera = self._live_camera if d.camera_plugin == "image" else d.camera_plugin
        out = {"camera": camera, "stage": d.stage_plugin,
               # the simulated camera takes none (an older version kept what was typed for it)
               "camera_options": hw["camera_options"] if camera == hw["camera"] != "sim" else {},
               "stage_options": hw["stage_options"] if d.stage_plugin == hw["stage"] else {},
               "preset": hw["preset"], "seed": hw["seed"], "fell_back": d.fell_back}
        if d.station is not None:
            out.update(preset=d.station.preset_name, seed=d.station.seed)
        return out

    def open_hardware_dialog(self) -> None:
        if self.actions_.busy:
            self.report("Finish or stop what is running before changing the hardware.")
            return
        dlg = HardwareDialog(self.settings, self, self.hardware_in_use(), opener=self.open_chosen_hardware)
        dlg.setModal(True)
        # OK without a change: the station stays, and so do the settings (from a recorded image,
        # the camera it stood in for comes back)
        dlg.accepted.connect(lambda: self._hardware_applied() if dlg.changed else self.back_to_camera())
        dlg.open()
        self.hardware_dialog = dlg

    def open_chosen_hardware(self, chosen: dict) -> str | None:
        """The window on the devices chosen in the hardware dialog; a device that fails leaves
        the station as it was, and what went wrong is returned (and told in Messages).

        A stage that stays the same is kept open: a controller's port opened twice has two
        readers, and opening it again resets the controller. A camera, or a port, that may be open
        to one holder only is closed before the new devices open, and reopened if they fail."""
        in_use = self.hardware_in_use()
        same_stage = (chosen["stage"], chosen["stage_options"]) == (in_use["stage"], in_use["stage_options"]) \
            and "stage" not in in_use["fell_back"]
        same_station = (chosen["preset"], chosen["seed"]) == (in_use["preset"], in_use["seed"])
        if same_stage and (chosen["stage"] != "sim" or same_station):
            return self._reopen_camera(chosen, same_station)
        same_port = "sim" not in (in_use["stage"], chosen["stage"]) and \
            chosen["stage_options"].get("port") == in_use["stage_options"].get("port")
        if self._camera_held() or same_port:
            return self._reopen_all(chosen, in_use)
        try:
            devices = open_devices(chosen["camera"], chosen["stage"], chosen["camera_options"],
                                   chosen["stage_options"], preset=chosen["preset"], seed=chosen["seed"],
                                   fallback=False)
        except Exception as exc:
            return self._not_opened(exc)
        self.settings.data["hardware"].update(chosen)     # the camera's settings are filed by its name
        self.switch_devices(devices)
        return None

    def _camera_held(self) -> bool:
        """The camera in use is a device that may be open to one holder only (the simulator and
        a recorded image are not)."""
        return self.devices.camera_plugin not in ("sim", "image")

    def _reopen_all(self, chosen: dict, old: dict) -> str | None:
        """Every device anew, the ones in use closed first; they are reopened if the new fail."""
        def make():
            try:
                devices = open_devices(chosen["camera"], chosen["stage"], chosen["camera_options"],
                                       chosen["stage_options"], preset=chosen["preset"], seed=chosen["seed"],
                                       fallback=False)
            except Exception as exc:
                problems.append(self._not_opened(exc))
                return open_devices(old["camera"], old["stage"], old["camera_options"], old["stage_options"],
                                    preset=old["preset"], seed=old["seed"])
            self.settings.data["hardware"].update(chosen)
            return devices

        problems: list[str] = []
        self._replace_devices(make)
        return problems[0] if problems else None

    def _reopen_camera(self, chosen: dict, same_station: bool) -> str | None:
        """Another camera (or other options) on the stage in use. A camera that may be open to one
        holder only is closed first, and reopened if the new one fails; beside the simulator or
        a recorded image the new one opens first."""
        from ..hardware.sim.station import SimStation

        d = self.devices
        if chosen["camera"] != "sim":
            station = d.station if d.stage_plugin == "sim" else None
        elif d.station is not None and same_station:
            station = d.station
        else:                                # the simulated camera on a real table: a station of its own
            station = SimStation(chosen["preset"], seed=chosen["seed"])
        fell = tuple(k for k in d.fell_back if k != "camera")
        if not self._camera_held():
            # the simulator or a recorded image: the new camera opens beside it, and a failure
            # leaves the window as it is (a recorded image shown, too)
            try:
                got = open_camera(chosen["camera"], chosen["camera_options"], station, fallback=False)
            except Exception as exc:
                return self._not_opened(exc)
            self.settings.data["hardware"].update(chosen)
            self._release_camera()
            self._attach_camera(got.device, got.name, station, fell, got.messages)
            return None
        old = self.hardware_in_use()
        self._release_camera()
        problem = None
        try:
            got = open_camera(chosen["camera"], chosen["camera_options"], station, fallback=False)
            self.settings.data["hardware"].update(chosen)
        except Exception as exc:
            problem = self._not_opened(exc)
            station = d.station
            # the camera that was open: its own plugin and options (the simulator if it fails now)
            got = open_camera(old["camera"], old["camera_options"], station)
        # a failure reopens what ran: what stood in for a camera that failed stands in still
        fell = tuple(k for k in d.fell_back if k != "camera" or problem) + \
            (("camera",) if got.fell_back and "camera" not in d.fell_back else ())
        self._attach_camera(got.device, got.name, station, fell, got.messages)
        return problem

    def _not_opened(self, exc: Exception) -> str:
        problem = str(exc).strip() or f"The hardware could not be opened ({type(exc).__name__})."
        problem += "" if problem.endswith(".") else "."
        self.report(f"{problem} The station stays as it was.")
        return problem

    def _hardware_applied(self) -> None:
        self.report(f"Hardware settings applied: {self._describe_devices()}.")
        self.save_settings()

    def _resume_swaps(self, sim) -> None:
        """The simulated station as it was left: the wafer swaps made on it before (the same
        preset and seed give the same swaps), so that the profiles made since still apply."""
        made = swaps_made(self.settings.data["hardware"]["sim_swaps"].get(f"{sim.preset_name}/{sim.seed}"))
        if not sim.swaps < len(made):
            return
        n = len(made)
        while sim.swaps < n:
            sim.wafer_swap(chip=made[sim.swaps] or None)
        self.report(f"The simulated station resumes as it was left: after wafer swap {n} "
                    "(Stage → Simulate a wafer swap); its profiles are that wafer's.")
