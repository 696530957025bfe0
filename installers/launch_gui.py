"""Entry of the bundled ``ledloc-gui`` executable (PyInstaller runs this file)."""

import multiprocessing
import sys

from ledloc_gui.app import main

if __name__ == "__main__":
    multiprocessing.freeze_support()
    sys.exit(main())
