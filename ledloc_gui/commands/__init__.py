"""Sub-commands of ``ledloc``; one module each (see ledloc_gui/cli.py).

Exit codes, the same for every command (scripts branch on them):
0 done; 1 a device fault, or something the job could not keep (its record, a file);
2 bad input (nothing was run, or the files named could not be read); 3 the job ran to its
end but missed its goal (chips not centred within the tolerance, a calibration that failed
its verification: nothing of it was saved; a budget of 0 µm, not used); 130 interrupted.
"""

EXIT_OK = 0
EXIT_FAULT = 1
EXIT_BAD_INPUT = 2
EXIT_MISSED = 3
EXIT_INTERRUPTED = 130

EXIT_CODES_HELP = ("Exit codes: 0 done; 1 a device fault or something not kept; 2 bad input; "
                   "3 ran but missed its goal (chips not centred, calibration failed); 130 interrupted.")


class UserError(Exception):
    """Bad input from the person at the command line: printed as one line, exit code 2."""

    exit_code = EXIT_BAD_INPUT


class NotKept(UserError):
    """The work was done but what it made could not be written (a full disk, a folder gone):
    printed as one line, exit code 1. The path itself was checked before the work began, where
    it was bad input."""

    exit_code = EXIT_FAULT


def why_not_written(exc: OSError) -> str:
    """An OSError's reason, with what to do where the disk is the cause."""
    import errno

    why = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        why += " (free some space, then run it again)"
    return why
