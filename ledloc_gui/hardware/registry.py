"""Hardware plugins, found through entry points, with a visible fallback to the simulator.

A camera plugin is registered under the group ``ledloc.cameras``, a stage plugin under
``ledloc.stages``; the value names a class (or factory) that accepts keyword options.
ledloc registers its own devices the same way (see pyproject.toml).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from importlib.metadata import EntryPoint, entry_points
from typing import Any, Callable

from .errors import DeviceError, PluginError

log = logging.getLogger(__name__)

GROUPS = {"camera": "ledloc.cameras", "stage": "ledloc.stages"}
FALLBACK = "sim"
_NOUN = {"camera": "camera", "stage": "stage"}

# entry points added at run time (tests, scripts) beside the installed ones
_extra: dict[str, dict[str, EntryPoint]] = {g: {} for g in GROUPS.values()}


def _group(kind: str) -> str:
    try:
        return GROUPS[kind]
    except KeyError:
        raise PluginError(f"unknown device kind {kind!r}; expected one of: {', '.join(GROUPS)}") from None


def add_entry_point(kind: str, name: str, value: str) -> None:
    """Register a plugin for this process only, as if it were installed."""
    g = _group(kind)
    _extra[g][name] = EntryPoint(name, value, g)


def remove_entry_point(kind: str, name: str) -> None:
    _extra[_group(kind)].pop(name, None)


def discover(kind: str) -> dict[str, EntryPoint]:
    """All registered plugins of a kind, by name (installed ones first, run-time ones override)."""
    g = _group(kind)
    found = {ep.name: ep for ep in entry_points(group=g)}
    found.update(_extra[g])
    return dict(sorted(found.items()))


def load_factory(kind: str, name: str) -> Callable[..., Any]:
    plugins = discover(kind)
    if name not in plugins:
        raise PluginError(f"No {_NOUN[kind]} plugin named {name!r} is installed.",
                          hint=f"Installed: {', '.join(plugins) or 'none'}.")
    ep = plugins[name]
    try:
        return ep.load()
    except Exception as exc:  # any import-time failure of third-party code is reported, not raised raw
        raise PluginError(f"The {_NOUN[kind]} plugin {name!r} ({ep.value}) could not be loaded: "
                          f"{type(exc).__name__}: {exc}") from exc


@dataclass
class OpenResult:
    device: Any
    name: str
    fell_back: bool = False
    messages: list[str] = field(default_factory=list)


def _start(kind: str, device: Any) -> None:
    (device.open if kind == "camera" else device.connect)()


def open_device(kind: str, name: str, options: dict[str, Any] | None = None,
                fallback_options: dict[str, Any] | None = None, fallback: bool = True) -> OpenResult:
    """Create and open (camera) or connect (stage) a device; on any failure report it and
    fall back to the simulated device. The messages say what happened in plain words.
    fallback=False: a failure raises PluginError with that message instead (for someone who
    has just chosen the device and can correct the choice)."""
    options = options or {}
    try:
        factory = load_factory(kind, name)
        dev = factory(**options)
        _start(kind, dev)
        return OpenResult(dev, name)
    except Exception as exc:
        # a DeviceError is worded for the operator; anything else is named by its kind too
        msg = str(exc) if isinstance(exc, PluginError) else \
            f"The {_NOUN[kind]} {name!r} could not be opened: " \
            + (str(exc) if isinstance(exc, DeviceError) else f"{type(exc).__name__}: {exc}")
        if name == FALLBACK or not fallback:
            raise PluginError(msg) from exc
        msg = msg.rstrip() + ("" if msg.rstrip().endswith(".") else ".") + f" Using the simulated {_NOUN[kind]} instead."
        log.warning(msg)
        dev = load_factory(kind, FALLBACK)(**(fallback_options or {}))
        _start(kind, dev)
        return OpenResult(dev, FALLBACK, True, [msg])
