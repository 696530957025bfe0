"""``ledloc cameras``: the installed camera plugins and the devices each can see."""

from __future__ import annotations

import json
import sys
from typing import Any

from . import UserError


def register(sub) -> None:
    p = sub.add_parser(
        "cameras", help="list the camera plugins and the devices each can see",
        description="List the installed camera plugins (entry point group ledloc.cameras) with the devices "
                    "each can see: USB cameras for opencv, GigE Vision and USB3 Vision cameras for genicam. "
                    "A plugin that cannot look for devices says why.")
    p.add_argument("plugin", nargs="?", help="only this plugin")
    p.add_argument("--no-devices", action="store_true", help="list the plugins only, do not look for devices")
    p.add_argument("--options", action="store_true", help="also list each plugin's options")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=run)


def survey(only: str | None = None, devices: bool = True) -> list[dict[str, Any]]:
    """Each plugin with its description, options and devices (or why they are unknown)."""
    from ..hardware import registry
    from ..hardware.cameras import plugin_info

    names = list(registry.discover("camera"))
    if only is not None and only not in names:
        raise UserError(f"no camera plugin named {only!r}; installed: {', '.join(names) or 'none'}")
    out = []
    for info in plugin_info():
        if only is not None and info["name"] != only:
            continue
        info["devices"], info["devices_error"], info["looked"] = None, None, False
        if devices and info["error"] is None:
            cls = registry.load_factory("camera", info["name"])
            lister = getattr(cls, "list_devices", None)
            if lister is not None:
                info["looked"] = True
                try:
                    info["devices"] = [d.as_dict() for d in lister()]
                except Exception as exc:  # a plugin's discovery fault is shown, never raised
                    info["devices_error"] = str(exc)
        out.append(info)
    return out


def _text(info: dict[str, Any], with_options: bool) -> list[str]:
    lines = [f"{info['name']}: {info['description']}".rstrip(": ")]
    if info["error"]:
        return lines + [f"  cannot be loaded: {info['error']}"]
    if info["devices_error"]:
        lines.append(f"  cannot look for devices: {info['devices_error']}")
    elif info["devices_note"]:
        lines.append(f"  devices: {info['devices_note']}")
    elif not info["looked"]:
        pass
    elif not info["devices"]:
        lines.append("  no devices found")
    for d in info["devices"] or ():
        opts = " ".join(f"{k}={v}" for k, v in d["options"].items())
        lines.append(f"  {d['label']}    [{opts}]")
    if with_options:
        for o in info["options"]:
            lines.append(f"  option {o['name']} ({o['kind']}, default {o['default']!r}): {o['help']}")
    return lines


def run(args) -> int:
    found = survey(args.plugin, devices=not args.no_devices)
    if args.json:
        json.dump(found, sys.stdout, indent=1, default=str)
        print()
        return 0
    for info in found:
        print("\n".join(_text(info, args.options)))
    return 0
