"""The Stage interface every X-Y table plugin implements. Lengths in µm, speeds in µm/s."""

from __future__ import annotations

import abc
import contextlib
import enum
import math
import threading
from dataclasses import dataclass, field


def move_time(length_um: float, vmax_um_s: float, accel_um_s2: float) -> float:
    """Duration of a rest-to-rest trapezoidal (or, if short, triangular) move, settle not included."""
    if length_um <= 0:
        return 0.0
    if length_um >= vmax_um_s ** 2 / accel_um_s2:
        return length_um / vmax_um_s + vmax_um_s / accel_um_s2
    return 2.0 * math.sqrt(length_um / accel_um_s2)


class StageState(enum.Enum):
    IDLE = "idle"
    MOVING = "moving"
    JOG = "jog"
    HOLD = "hold"
    HOMING = "homing"
    ALARM = "alarm"
    DISCONNECTED = "disconnected"


@dataclass(frozen=True)
class StageStatus:
    state: StageState
    x_um: float
    y_um: float
    feed_um_s: float = 0.0
    message: str = ""
    # the moment (time.monotonic) the position was read, when the stage knows it: a report
    # shared by several readers is older than the call that returned it
    at: float | None = field(default=None, compare=False)


@dataclass(frozen=True)
class Travel:
    """Allowed table positions, inclusive, in µm."""

    x_min: float = 0.0
    x_max: float = 300_000.0
    y_min: float = 0.0
    y_max: float = 300_000.0

    def contains(self, x: float, y: float, tol: float = 1e-6) -> bool:
        return (self.x_min - tol <= x <= self.x_max + tol) and (self.y_min - tol <= y <= self.y_max + tol)

    def describe(self) -> str:
        return (f"X {self.x_min / 1000:.3f}..{self.x_max / 1000:.3f} mm, "
                f"Y {self.y_min / 1000:.3f}..{self.y_max / 1000:.3f} mm")


class Stage(abc.ABC):
    """An X-Y table. Moves block until arrival unless ``wait=False``."""

    name: str = "stage"

    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def close(self) -> None: ...

    @property
    @abc.abstractmethod
    def travel(self) -> Travel: ...

    @abc.abstractmethod
    def status(self) -> StageStatus: ...

    def position(self) -> tuple[float, float]:
        """Encoder position in µm."""
        st = self.status()
        return st.x_um, st.y_um

    @abc.abstractmethod
    def home(self) -> None: ...

    @abc.abstractmethod
    def unlock(self) -> None: ...

    @abc.abstractmethod
    def move_to(self, x_um: float, y_um: float, speed_um_s: float | None = None, wait: bool = True) -> None: ...

    def move_by(self, dx_um: float, dy_um: float, speed_um_s: float | None = None, wait: bool = True) -> None:
        x, y = self.position()
        self.move_to(x + dx_um, y + dy_um, speed_um_s, wait)

    @abc.abstractmethod
    def jog(self, dx_um: float, dy_um: float, speed_um_s: float) -> None:
        """Start a relative jog and return at once; jog_cancel() stops it."""

    @abc.abstractmethod
    def jog_cancel(self) -> None: ...

    @abc.abstractmethod
    def wait_idle(self, timeout_s: float | None = None) -> None: ...

    @abc.abstractmethod
    def stop(self) -> None:
        """Halt the table at once (decelerate to rest); the remaining move is dropped."""

    # A command queued to run later (stage_worker) is asked for when it is queued: a STOP in
    # between must drop it, even a STOP that comes after the queue let it through and before
    # the command itself looked. The stage counts its stops; the queue takes the count with
    # the command and runs it inside asked_at(count).
    def halt_marks(self):
        """The stage's count of stops and jog cancels so far (None: it keeps none; a stage
        that counts them keeps them in _stops and _jog_cancels)."""
        stops = getattr(self, "_stops", None)
        return None if stops is None else (stops, self._jog_cancels)

    @contextlib.contextmanager
    def asked_at(self, marks):
        """Run the commands of this block (on this thread) as asked for when halt_marks() gave
        marks: a stop or jog cancel since then drops them as the stage drops any command."""
        tl = self.__dict__.setdefault("_asked_tl", threading.local())
        tl.marks = marks
        try:
            yield
        finally:
            tl.marks = None

    def asked_marks(self):
        """The marks the command running on this thread was asked for at, else the count now."""
        tl = self.__dict__.get("_asked_tl")
        m = getattr(tl, "marks", None) if tl is not None else None
        return m if m is not None else self.halt_marks()

    def feed_hold(self) -> None:
        """Pause the motion (decelerate to rest, keep the rest of the move for resume())."""
        from .errors import StageError

        raise StageError(f"The {self.name} has no feed hold.")

    def resume(self) -> None:
        from .errors import StageError

        raise StageError(f"The {self.name} cannot resume.")

    def check_travel(self, x_um: float, y_um: float) -> None:
        from .errors import TravelLimitError

        if not self.travel.contains(x_um, y_um):
            raise TravelLimitError(
                f"Move to X {x_um / 1000:.3f} mm, Y {y_um / 1000:.3f} mm refused: outside the table's travel "
                f"({self.travel.describe()}).",
                hint="Choose a target inside the travel.")

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.close()
