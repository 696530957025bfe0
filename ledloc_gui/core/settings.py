"""The station's settings: one versioned JSON file in the user's config folder.

A damaged or unreadable file never stops the station from starting: it is kept aside
(renamed with a timestamp) and the defaults are used, with a message saying so.
Writes are atomic, so a crash mid-save leaves the previous good file.
"""

from __future__ import annotations

import copy
import json
import math
import os
import shutil
from pathlib import Path
from typing import Any

from .files import aside_path, write_json_atomic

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


# What the window's controls hold (they take these ranges from here): a value beyond them (a hand
# edit, a damaged file) is not taken, for a control would silently clamp it to an extreme (a jog
# speed of 2000 mm/s came up as the table's top speed)
JOG_STEPS_UM = (1, 5, 10, 50, 100, 500, 1000, 5000)    # the Stage panel's step choices
WIZARD_COUNT_RANGE = (2, 100)      # the wizard's still frames and out-and-back moves
RANGES: dict[tuple[str, str], tuple[float, float]] = {
    ("ui", "jog_speed_um_s"): (100.0, 500_000.0),
    ("ui", "record_interval_s"): (0.0, 3600.0),
    ("ui", "record_frames"): (0, 1_000_000),
    ("ui", "wizard_frames"): WIZARD_COUNT_RANGE,
    ("ui", "wizard_returns"): WIZARD_COUNT_RANGE,
    ("hardware", "seed"): (0, 2 ** 31 - 1),
}
CHOICES = {("ui", "jog_step_um"): JOG_STEPS_UM}
_ZERO_UNSET = {("ui", "wizard_frames"), ("ui", "wizard_returns")}    # 0: the wizard's own defaults
TOLD_PROBLEMS = 6             # a start names this many of a file's unusable values, and counts the rest
_ASCII_ONLY = {("ui", "geometry"), ("ui", "window_state")}     # Qt's saved states, in base64


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_option(v) -> bool:
    return isinstance(v, (str, bool)) or _is_number(v)


def _is_swaps(v) -> bool:
    return (isinstance(v, int) and not isinstance(v, bool)) or (isinstance(v, list) and all(isinstance(c, str) for c in v))


def _is_camera_settings(v) -> bool:
    return isinstance(v, dict) and all(_is_number(x) for x in v.values())


# the groups whose keys are free (options, one entry per camera or station): what each entry must be
_ENTRIES = {("hardware", "camera_options"): (_is_option, "a number, a word or yes/no"),
            ("hardware", "stage_options"): (_is_option, "a number, a word or yes/no"),
            ("hardware", "camera_settings"): (_is_camera_settings, "a group of numbers"),
            ("hardware", "sim_swaps"): (_is_swaps, "a count or a list of chip types")}


def _type_name(v) -> str:
    return {bool: "yes/no", int: "whole number", float: "number", str: "text", dict: "group"}.get(type(v), "value")


def _merge(defaults: dict, found: dict, problems: list[str] | None = None, where: tuple = ()) -> dict:
    """Defaults overlaid with what the file has, keeping only known sections and value types
    (and the ranges of RANGES); each entry left out for its value is added to problems."""
    problems = [] if problems is None else problems
    out = copy.deepcopy(defaults)
    for k, v in found.items():
        if k not in out:                  # another version's setting, or none of ours: left out
            continue
        at, name = where + (k,), ".".join(where + (k,))
        d = out[k]
        if isinstance(d, dict):
            if not isinstance(v, dict):
                problems.append(f"{name} is not a group of settings")
            elif d:
                out[k] = _merge(d, v, problems, at)
            else:
                ok, what = _ENTRIES.get(at, (lambda _: True, ""))
                out[k] = {e: x for e, x in v.items() if ok(x)}
                problems.extend(f"{name}.{e} = {x!r} is not {what}" for e, x in v.items() if not ok(x))
            continue
        if not (isinstance(d, bool) is isinstance(v, bool)
                and (type(d) is type(v) or (isinstance(d, float) and isinstance(v, int)))):
            problems.append(f"{name} = {v!r} is not a {_type_name(d)}")
        elif isinstance(v, float) and not math.isfinite(v):
            problems.append(f"{name} = {v!r} is not a number")
        elif at in RANGES and not RANGES[at][0] <= v <= RANGES[at][1] and not (at in _ZERO_UNSET and v == 0):
            lo, hi = RANGES[at]
            problems.append(f"{name} = {v!r} is outside {lo:g} to {hi:g}")
        elif at in CHOICES and v not in CHOICES[at]:
            problems.append(f"{name} = {v!r} is none of {', '.join(f'{c:g}' for c in CHOICES[at])}")
        elif at in _ASCII_ONLY and not v.isascii():
            problems.append(f"{name} is not a saved window state")
        else:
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
        problems: list[str] = []
        s.data = _merge(DEFAULTS, raw, problems)
        if problems:
            kept = s._copy_aside()
            copy_text = f"the file as it was is kept as {kept.name}" if kept else "the file could not be copied aside"
            told = "; ".join(problems[:TOLD_PROBLEMS]) + \
                (f"; and {len(problems) - TOLD_PROBLEMS} more" if len(problems) > TOLD_PROBLEMS else "")
            s.messages.append(f"The settings file {s.path} holds values that cannot be used: {told}. Their "
                              f"defaults are in use, and the other settings as saved; {copy_text}.")
        return s

    def _copy_aside(self) -> Path | None:
        """A copy of the file under a name of _aside_name's (the file itself stays in use)."""
        target = self._aside_name()
        try:
            shutil.copy2(self.path, target)
        except OSError:
            return None
        return target

    def _keep_aside(self) -> Path:
        target = self._aside_name()
        try:
            os.replace(self.path, target)
        except OSError:
            pass
        return target

    def _aside_name(self) -> Path:
        return aside_path(self.path)

    def cannot_save(self) -> str | None:
        """Why the settings could not be saved where they live (None: they can), found by making
        the folder and a file in it, as a save does: told at the start, not when the window
        that would tell it is closing."""
        import tempfile

        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=self.path.parent, prefix=".probe-"):
                pass
        except OSError as exc:
            return exc.strerror or str(exc)
        return None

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
