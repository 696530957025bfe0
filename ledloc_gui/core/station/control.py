"""Cancel and progress for long station work."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any, Callable


class Cancelled(Exception):
    """The operator cancelled; the table has been stopped and nothing was saved."""


class CancelToken:
    def __init__(self):
        self._ev = threading.Event()
        self.on_cancel: list[Callable[[], None]] = []

    def cancel(self) -> None:
        self._ev.set()
        for fn in list(self.on_cancel):
            try:
                fn()
            except Exception:  # stopping must go on even if one stop hook fails
                pass

    @property
    def cancelled(self) -> bool:
        return self._ev.is_set()

    def check(self) -> None:
        if self._ev.is_set():
            raise Cancelled("cancelled by the operator")


@dataclass
class Progress:
    step: str          # what is being done, in plain words
    done: int
    total: int
    data: dict[str, Any] | None = None   # what a view may show: the planned chips, the one being visited

    @property
    def fraction(self) -> float:
        return self.done / self.total if self.total else 1.0


ProgressFn = Callable[[Progress], None]


def no_progress(_: Progress) -> None:
    pass
