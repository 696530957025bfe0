"""The station's settings: one versioned JSON file in the user's config folder.

A damaged or unreadable file never stops the station from starting: it is kept aside
(renamed with a timestamp) and the defaults are used, with a message saying so.
Writes are atomic, so a crash mid-save leaves the previous good file.
"""

from __future__ import annotations

import copy
import json
import os
import time
from pathlib import Path
from typing import Any

from .files import write_json_atomic

SETTINGS_VERSION = 1
FILE_NAME = "settings.json"

DEFAULTS: dict[str, Any] = {
    "hardware": {
        "camera": "sim",
        "camera_options": {},
        "stage": "sim",
        "stage_options": {},
        "preset": "default",
        "seed": 0,
        "recipe": "",
        "camera_settings": {},      # per camera plugin: the exposure and gain last set in the window
        "sim_swaps": {},            # the simulated stations' wafer swaps made so far, by "preset/seed"
    },
    "ui": {
        "geometry": "",
        "window_state": "",
        "jog_step_um": 100.0,
        "jog_speed_um_s": 10_000.0,
        "report_folder": "",
        "record_folder": "",        # where new recordings go (each in a folder of its own)
        "record_interval_s": 0.0,   # 0: every frame
        "record_frames": 0,         # 0: until stopped
        "overlay": True,            # the chip overlay (and the live detection behind it) shown
        "wizard_frames": 0,         # the wizard's still frames and out-and-back moves last chosen
        "wizard_returns": 0,        # (0: its defaults)
    },
}


def config_dir() -> Path:
    """The user's config folder for ledloc (LEDLOC_CONFIG_DIR overrides it)."""
    env = os.environ.get("LEDLOC_CONFIG_DIR")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_config_dir("ledloc", appauthor=False))


def data_dir() -> Path:
    """The user's data folder for ledloc (LEDLOC_DATA_DIR overrides it)."""
    env = os.environ.get("LEDLOC_DATA_DIR")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_data_dir("ledloc", appauthor=False))


def _merge(defaults: dict, found: dict) -> dict:
    """Defaults overlaid with what the file has, keeping only known sections and value types."""
    out = copy.deepcopy(defaults)
    for k, v in found.items():
        if k not in out:
            continue
        if isinstance(out[k], dict) and isinstance(v, dict):
            out[k] = _merge(out[k], v) if out[k] else dict(v)
        elif isinstance(out[k], bool) is isinstance(v, bool) and (
                type(out[k]) is type(v) or (isinstance(out[k], float) and isinstance(v, int))):
            out[k] = v
    return out


class Settings:
    def __init__(self, path: Path | None = None):
        self.path = path or (config_dir() / FILE_NAME)
        self.data: dict[str, Any] = copy.deepcopy(DEFAULTS)
        self.messages: list[str] = []

    @classmethod
    def load(cls, path: Path | None = None) -> "Settings":
        s = cls(path)
        if not s.path.exists():
            return s
        try:
            raw = json.loads(s.path.read_text(encoding="utf-8"))
            if not isinstance(raw, dict):
                raise ValueError("the file does not hold a settings object")
            version = raw.get("version")
            if not isinstance(version, int) or version > SETTINGS_VERSION or version < 1:
                raise ValueError(f"unknown settings version {version!r}")
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            kept = s._keep_aside()
            s.messages.append(f"The settings file {s.path} could not be read ({exc}); it was kept as "
                              f"{kept.name} and the defaults are in use.")
            return s
        s.data = _merge(DEFAULTS, raw)
        return s

    def _keep_aside(self) -> Path:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        target = self.path.with_name(f"{self.path.name}.damaged-{stamp}")
        n = 1
        while target.exists():
            target = self.path.with_name(f"{self.path.name}.damaged-{stamp}-{n}")
            n += 1
        try:
            os.replace(self.path, target)
        except OSError:
            pass
        return target

    def save(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(self.path, {"version": SETTINGS_VERSION, **self.data})

    def get(self, section: str, key: str) -> Any:
        return self.data[section][key]

    def set(self, section: str, key: str, value: Any) -> None:
        self.data.setdefault(section, {})[key] = value


def parse_options(text: str) -> dict[str, Any]:
    """'index=0, width=1280, path=/dev/video0' → {'index': 0, 'width': 1280, 'path': '/dev/video0'}.

    Raises ValueError naming the piece that is not key=value."""
    out: dict[str, Any] = {}
    for piece in (p.strip() for p in text.split(",")):
        if not piece:
            continue
        key, sep, val = piece.partition("=")
        key, val = key.strip(), val.strip()
        if not sep or not key.isidentifier():
            raise ValueError(f"{piece!r} is not of the form name=value")
        out[key] = _value(val)
    return out


def _value(text: str) -> Any:
    low = text.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def format_options(options: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in options.items())
