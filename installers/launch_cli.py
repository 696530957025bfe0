"""Entry of the bundled ``ledloc`` command (PyInstaller runs this file)."""

import multiprocessing
import sys

from ledloc_gui.cli import main

if __name__ == "__main__":
    multiprocessing.freeze_support()
    sys.exit(main())
