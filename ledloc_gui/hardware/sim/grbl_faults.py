"""Fault injection for the simulated GRBL controller, and its host-bound byte buffer.

Faults act where real links fail: bytes to the host dropped or garbled, acks arriving late,
a spontaneous alarm or a cable pulled while the table moves. Random faults draw from a
seeded generator so a failing test replays exactly.
"""

from __future__ import annotations

import collections
import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Faults:
    drop_rate: float = 0.0           # probability that each host-bound byte is lost
    rx_drop_rate: float = 0.0        # probability that each byte sent to the board is lost
    garble_rate: float = 0.0         # probability that each host-bound byte is replaced
    ack_delay_s: float = 0.0         # every ok/error reaches the host this much later (real time)
    drop_next_acks: int = 0          # the next N acks are lost whole
    garble_next_acks: int = 0        # the next N acks arrive mangled
    stray_ok_after_reset: bool = False
    silent: bool = False             # the board answers nothing (a dead or foreign device)
    alarm_after_s: float | None = None       # ALARM once the next motion has run this long (clock time)
    alarm_code: int = 1
    disconnect_after_s: float | None = None  # cable pulled once the next motion has run this long
    seed: int = 0
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self):
        self._rng = np.random.default_rng(self.seed)

    def reseed(self, seed: int) -> None:
        self.seed = seed
        self._rng = np.random.default_rng(seed)

    def inbound(self, data: bytes) -> bytes:
        if self.rx_drop_rate <= 0:
            return data
        keep = self._rng.random(len(data)) >= self.rx_drop_rate
        return bytes(b for b, k in zip(data, keep) if k)

    def mangle(self, data: bytes, is_ack: bool) -> bytes:
        if self.silent:
            return b""
        if is_ack and self.drop_next_acks > 0:
            self.drop_next_acks -= 1
            return b""
        out = bytearray(data)
        if is_ack and self.garble_next_acks > 0:
            self.garble_next_acks -= 1
            out[0] = ord("#")
        if self.drop_rate > 0 or self.garble_rate > 0:
            r = self._rng
            kept = bytearray()
            for b in out:
                if r.random() < self.drop_rate:
                    continue
                if r.random() < self.garble_rate:
                    b = int(r.integers(0, 256))
                kept.append(b)
            out = kept
        return bytes(out)


class OutputBuffer:
    """Host-bound bytes; each chunk is released at a real time (late acks). Not locked:
    the controller guards it."""

    def __init__(self, faults: Faults):
        self.faults = faults
        self._items: collections.deque[tuple[float, bytes]] = collections.deque()

    def put(self, line: str, is_ack: bool = False) -> None:
        data = self.faults.mangle((line + "\r\n").encode("latin-1"), is_ack)
        if data:
            delay = self.faults.ack_delay_s if is_ack else 0.0
            # keep order: a chunk is never released before the one ahead of it
            last = self._items[-1][0] if self._items else 0.0
            self._items.append((max(time.monotonic() + delay, last), data))

    def next_release(self) -> float | None:
        return self._items[0][0] if self._items else None

    def ready(self) -> int:
        now = time.monotonic()
        return sum(len(d) for t, d in self._items if t <= now)

    def take(self, n: int) -> bytes:
        now = time.monotonic()
        out = bytearray()
        while self._items and len(out) < n and self._items[0][0] <= now:
            t, d = self._items.popleft()
            room = n - len(out)
            out += d[:room]
            if len(d) > room:
                self._items.appendleft((t, d[room:]))
        return bytes(out)

    def clear(self) -> None:
        self._items.clear()
