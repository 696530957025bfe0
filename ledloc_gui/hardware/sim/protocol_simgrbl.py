"""pyserial URL handler ``simgrbl://``: a serial port wired to the simulated GRBL controller.

    simgrbl://                 the controller on the shared simulated station (the default one)
    simgrbl://KEY              a controller registered with url_for() (tests, scripts)
    ...?reset=0                opening does not restart the board (like grblHAL over native
                               USB: no start-up message until the host soft-resets it)

pyserial finds this module through ``serial.protocol_handler_packages`` (see register()).
One board per station; a new open of the same board takes the link over from the old one.
"""

from __future__ import annotations

import itertools
import threading
import time
import urllib.parse
import weakref

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException, to_bytes

from .grbl_controller import SimGrblController

PACKAGE = __name__.rpartition(".")[0]
_lock = threading.Lock()
_boards: dict[str, SimGrblController] = {}
_station_boards: "weakref.WeakKeyDictionary[object, SimGrblController]" = weakref.WeakKeyDictionary()
_keys = itertools.count(1)


def register() -> None:
    """Make ``simgrbl://`` known to serial.serial_for_url."""
    if PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(PACKAGE)


def board_for(station, **options) -> SimGrblController:
    """The one simulated controller wired to this station's table, made on first use (the
    options, e.g. homing_lock=True or faults=Faults(...), apply then). It holds the table,
    not the station, so a dropped station is forgotten."""
    with _lock:
        ctl = _station_boards.get(station)
        if ctl is None:
            ctl = _station_boards[station] = SimGrblController(station, **options)
        elif options:
            raise ValueError("this station already has its simulated controller; give options on first use")
        return ctl


def url_for(target, reset: bool = True) -> str:
    """A ``simgrbl://KEY`` URL for a station or a controller; release(url) forgets it."""
    register()
    ctl = target if isinstance(target, SimGrblController) else board_for(target)
    with _lock:
        key = f"board{next(_keys)}"
        _boards[key] = ctl
    return f"simgrbl://{key}" + ("" if reset else "?reset=0")


def release(url: str) -> None:
    key = urllib.parse.urlsplit(url).netloc
    with _lock:
        _boards.pop(key, None)


def _resolve(url: str) -> tuple[SimGrblController, bool]:
    parts = urllib.parse.urlsplit(url)
    if parts.scheme.lower() != "simgrbl":
        raise SerialException(f"expected a simgrbl:// URL, got {url!r}")
    try:
        opts = {k: v[-1] for k, v in urllib.parse.parse_qs(parts.query, strict_parsing=bool(parts.query)).items()}
    except ValueError:
        raise SerialException(f"malformed options in {url!r}") from None
    unknown = set(opts) - {"reset"}
    if unknown:
        raise SerialException(f"unknown option(s) {', '.join(sorted(unknown))} in {url!r}; known: reset")
    reset = opts.get("reset", "1") not in ("0", "false", "no")
    key = parts.netloc or parts.path.strip("/")
    if key in ("", "default"):
        from .station import shared_station

        return board_for(shared_station()), reset
    with _lock:
        ctl = _boards.get(key)
    if ctl is None:
        raise SerialException(f"no simulated controller is registered as {key!r}")
    return ctl, reset


class Serial(SerialBase):
    """The host end of the simulated board's serial cable."""

    def __init__(self, *args, **kwargs):
        self._ctl: SimGrblController | None = None
        self._epoch = -1
        self._cancel = False
        self.clock = None
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        ctl, reset = _resolve(self._port)
        self._reconfigure_port()
        self._ctl, self.clock = ctl, ctl.clock
        self._epoch = ctl.connect(reset=reset)
        self.is_open = True

    def _reconfigure_port(self) -> None:
        if not isinstance(self._baudrate, int) or not 0 < self._baudrate < 2 ** 32:
            raise ValueError(f"invalid baudrate: {self._baudrate!r}")

    def close(self) -> None:
        self.is_open = False
        self._cancel = True

    def _check(self) -> SimGrblController:
        if not self.is_open or self._ctl is None:
            raise PortNotOpenError()
        if self._ctl.link_epoch != self._epoch:
            raise SerialException("device disconnected (the simulated cable was pulled or another host took the port)")
        return self._ctl

    @property
    def in_waiting(self) -> int:
        return self._check().waiting()

    def read(self, size: int = 1) -> bytes:
        ctl = self._check()
        self._cancel = False
        end = None if self._timeout is None else time.monotonic() + self._timeout
        data = bytearray()
        while len(data) < size and not self._cancel:
            left = None if end is None else max(0.0, end - time.monotonic())
            data += ctl.read(size - len(data), 0.05 if left is None else min(left, 0.05))
            self._check()
            if end is not None and time.monotonic() >= end:
                break
        return bytes(data)

    def write(self, data) -> int:
        ctl = self._check()
        b = to_bytes(data)
        ctl.feed(b)
        return len(b)

    def cancel_read(self) -> None:
        self._cancel = True

    def reset_input_buffer(self) -> None:
        self._check().clear_output()

    def reset_output_buffer(self) -> None:
        self._check()

    def _update_dtr_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True
