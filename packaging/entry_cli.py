"""Frozen entry point of the `lipsync` executable (PyInstaller runs this file as __main__)."""

import multiprocessing
import sys

from lipsync_studio.cli import main

if __name__ == "__main__":
    # joblib/loky workers of a frozen app re-run this executable; this lets them start as workers.
    multiprocessing.freeze_support()
    sys.exit(main())
