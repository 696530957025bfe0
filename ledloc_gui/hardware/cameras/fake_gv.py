"""Aravis' fake GigE Vision camera (``arv-fake-gv-camera-0.8``) as a managed process.

It speaks the real GigE Vision protocol (GVCP control, GVSP stream) on the loopback
address, so the GenICam plugin's whole path runs without a camera: tests, demos and the
plugin contract use it. The protocol's control port is fixed at 3956, so one fake camera
runs per machine at a time; :func:`unavailable_reason` says when it cannot run here.
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

PROGRAM = "arv-fake-gv-camera-0.8"
ADDRESS = "127.0.0.1"          # loopback only: the fake camera never appears on a real network
GVCP_PORT = 3956


def gvcp_answers(address: str = ADDRESS, timeout_s: float = 0.2) -> bool:
    """True when a GigE Vision device answers a discovery command sent straight to address."""
    # GVCP header: key 0x42, flag "acknowledge", DISCOVERY_CMD 0x0002, no payload, request id 1
    cmd = bytes([0x42, 0x01, 0x00, 0x02, 0x00, 0x00, 0x00, 0x01])
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(timeout_s)
        try:
            s.sendto(cmd, (address, GVCP_PORT))
            data, _ = s.recvfrom(1024)
        except OSError:
            return False
    return len(data) >= 8 and data[2:4] == b"\x00\x03"     # DISCOVERY_ACK


def unavailable_reason() -> str | None:
    """Why the fake camera cannot run here, in plain words; None when it can."""
    from .genicam_camera import aravis_missing_reason

    reason = aravis_missing_reason()
    if reason:
        return reason
    if shutil.which(PROGRAM) is None:
        return f"the fake GigE Vision camera {PROGRAM} is not installed (Debian/Ubuntu package aravis-tools)"
    if gvcp_answers():
        return f"a GigE Vision device already answers on {ADDRESS}:{GVCP_PORT} (another fake camera running?)"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((ADDRESS, GVCP_PORT))
        except OSError as exc:
            return f"UDP port {ADDRESS}:{GVCP_PORT} is taken by another program ({exc.strerror or exc})"
    return None


class FakeGvCamera:
    """Start, stop and restart the fake camera; every wait is bounded."""

    def __init__(self, serial: str = "GV01", start_timeout_s: float = 10.0):
        self.serial = serial
        self.start_timeout_s = start_timeout_s
        self._proc: subprocess.Popen | None = None
        self._log = Path(tempfile.gettempdir()) / f"ledloc-fake-gv-{serial}.log"

    @property
    def address(self) -> str:
        return ADDRESS

    @property
    def device_id(self) -> str:
        return f"Aravis-Fake-{self.serial}"

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def start(self) -> None:
        """Start it; it ends with the process that started it, even if that one crashes."""
        if self.running:
            return
        with open(self._log, "wb") as log:
            self._proc = subprocess.Popen([PROGRAM, "-i", ADDRESS, "-s", self.serial],
                                          stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                          preexec_fn=_die_with_parent)
        deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                break
            if gvcp_answers():
                return
            time.sleep(0.05)
        tail = self._log.read_text(errors="replace")[-400:].strip()
        self.stop()
        raise RuntimeError(f"the fake GigE Vision camera did not start on {ADDRESS}:{GVCP_PORT}"
                           + (f": {tail}" if tail else ""))

    def stop(self) -> None:
        """Kill it at once (as if the cable were pulled) and wait for it to be gone."""
        p, self._proc = self._proc, None
        if p is None:
            return
        if p.poll() is None:
            p.kill()
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            pass

    def __enter__(self) -> "FakeGvCamera":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _die_with_parent() -> None:
    """In the child before exec: have Linux end it when its parent dies (no stray camera holding
    the GigE Vision port after a crashed test run)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGTERM))   # PR_SET_PDEATHSIG
    except Exception:   # not Linux: the camera is stopped by stop() as before
        pass
