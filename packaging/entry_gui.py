"""Frozen entry point of the `lipsync-studio` executable (PyInstaller runs this file as __main__)."""

import multiprocessing
import sys

from lipsync_studio.ui.app import main

if __name__ == "__main__":
    # Worker processes of a frozen app re-run this executable; this lets them start as workers.
    multiprocessing.freeze_support()
    sys.exit(main())
