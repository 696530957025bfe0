"""Sub-commands of ``ledloc``; one module each (see ledloc_gui/cli.py)."""


class UserError(Exception):
    """Bad input from the person at the command line: printed as one line, exit code 2."""

    exit_code = 2
