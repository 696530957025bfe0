"""The headless ``ledloc`` command.

Each sub-command lives in ``ledloc_gui/commands/<name>.py`` and provides
``register(subparsers)``, which adds its parser and sets ``func`` to a function taking the
parsed arguments and returning an exit code. Bad input ends in one clear line on stderr
and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import pkgutil
import sys

from . import __version__, commands
from .commands import EXIT_BAD_INPUT, EXIT_CODES_HELP, EXIT_FAULT, EXIT_INTERRUPTED, UserError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, not the usage dump, then exit 2
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="ledloc", description="ledloc: LED-chip visual localization, headless.", epilog=EXIT_CODES_HELP)
    p.add_argument("--version", action="version", version=f"ledloc {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for mod in sorted(m.name for m in pkgutil.iter_modules(commands.__path__)):
        if not mod.startswith("_"):
            importlib.import_module(f"{commands.__name__}.{mod}").register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    _closed_streams_to_null()
    try:
        return _main(argv)
    except KeyboardInterrupt:       # before a command started (its own handler says which)
        print("ledloc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:         # the reader went away (`ledloc ... | head`): nothing left to say
        _drop_stdout()
        return EXIT_FAULT


def _closed_streams_to_null() -> None:
    """Started with stdout or stderr closed (`ledloc ... >&-`), Python has None for them: what
    would be written there goes to the null device, and the job still runs."""
    import os

    for name in ("stdout", "stderr"):
        if getattr(sys, name) is None:
            setattr(sys, name, open(os.devnull, "w", encoding="utf-8"))


def _drop_stdout() -> None:
    """stdout to the null device: output that can no longer be written is dropped quietly."""
    import os

    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):    # not a real file (a test's stand-in)
        pass


def _main(argv: list[str] | None) -> int:
    import logging

    # the commands say what happened themselves, once; no second copy from the log
    logging.getLogger("ledloc_gui").addHandler(logging.NullHandler())
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()           # here, not at exit: a full disk behind stdout is told below
        return code
    except UserError as exc:
        print(f"ledloc {args.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"ledloc {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        raise
    except Exception as exc:  # a device fault or a bug: still one line, never a traceback
        if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
            # the commands tell their own files' faults: one that gets here is the output's
            print(f"ledloc {args.command}: the output could not be written: {exc.strerror} "
                  "(free some space, or send the output elsewhere)", file=sys.stderr)
            _drop_stdout()       # what is left in its buffer would fail again at exit, in a traceback
            return EXIT_FAULT
        from .hardware.errors import DeviceError

        kind = "" if isinstance(exc, DeviceError) else f"{type(exc).__name__}: "
        print(f"ledloc {args.command}: {kind}{exc}", file=sys.stderr)
        return EXIT_FAULT


if __name__ == "__main__":
    sys.exit(main())
