"""A private X server (Xvfb) for the GUI on a machine without a display (CI, servers).

Xvfb picks a free display number itself (``-displayfd``) and writes it once it accepts
connections, so two of them started at once (parallel CI jobs, a chroot beside the host)
never race for the same number.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from lipsync_studio.errors import LipsyncError

START_SECONDS = 20.0


def start_xvfb(size: str = "1600x1000x24", log: Path | None = None) -> tuple[subprocess.Popen[bytes], str]:
    """Start Xvfb with one screen of ``size`` (WxHxDepth); returns (process, DISPLAY value).

    Raises
    ------
    LipsyncError
        when Xvfb is not installed, exits, or does not come up within ``START_SECONDS``.
    """
    program = shutil.which("Xvfb")
    if program is None:
        raise LipsyncError("Xvfb is not installed (Debian: apt-get install xvfb); it gives the GUI a display")
    # A file, not a pipe: Xvfb may write to the fd again later, and a closed pipe would kill it.
    number_file = tempfile.TemporaryFile()
    out = open(log, "wb") if log is not None else subprocess.DEVNULL  # noqa: SIM115 - closed below
    try:
        proc = subprocess.Popen(
            [program, "-displayfd", str(number_file.fileno()), "-screen", "0", size, "-nolisten", "tcp"],
            stdout=out,
            stderr=subprocess.STDOUT,
            pass_fds=(number_file.fileno(),),
        )
    finally:
        if log is not None:
            out.close()  # type: ignore[union-attr]
    number = ""
    deadline = time.monotonic() + START_SECONDS
    with number_file:
        while time.monotonic() < deadline and proc.poll() is None:
            number_file.seek(0)
            number = number_file.read().decode().strip()
            if number:
                break
            time.sleep(0.02)
    if not number.isdigit():
        proc.kill()
        proc.wait(5)
        tail = log.read_text(errors="replace")[-1500:] if log is not None and log.exists() else ""
        raise LipsyncError(f"Xvfb did not start within {START_SECONDS:.0f} s: {tail.strip() or 'no output'}")
    return proc, f":{number}"
