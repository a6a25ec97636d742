"""The test rigs: a private X server (Xvfb) for the GUI on a machine without a display (CI,
servers), and a private PulseAudio whose default sink is a null sink, so that what is played can
be recorded from its monitor. The benchmarks start them, and so do the tests
(``tests/desktop_env.py``); nothing in the app does.

Xvfb picks a free display number itself (``-displayfd``) and writes it once it accepts
connections, so two of them started at once (parallel CI jobs, a chroot beside the host) never
race for the same number.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from lipsync_studio.errors import LipsyncError

NULL_SINK = "lipsync_bench"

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


def start_pulseaudio(folder: Path, *, program: str, sink: str) -> tuple[subprocess.Popen[bytes], Path, Path]:
    """Start a private PulseAudio in ``folder`` whose default sink is the null sink ``sink`` and
    default source its monitor; PortAudio's ALSA ``pulse`` device then plays into the sink and
    records from its monitor. Returns the process, its socket (for ``PULSE_SERVER=unix:...``;
    it appears once the server is up) and its log file. The caller waits and stops it."""
    folder.mkdir(parents=True, exist_ok=True)
    socket = folder / "native"
    config = folder / "lipsync.pa"
    config.write_text(
        f"load-module module-native-protocol-unix auth-anonymous=1 socket={socket}\n"
        f"load-module module-null-sink sink_name={sink} rate=48000\n"
        f"set-default-sink {sink}\n"
        f"set-default-source {sink}.monitor\n"
    )
    env = dict(
        os.environ,
        HOME=str(folder),
        XDG_RUNTIME_DIR=str(folder),
        PULSE_RUNTIME_PATH=str(folder / "rt"),
        XDG_CONFIG_HOME=str(folder / "config"),
    )
    log = folder / "pulseaudio.log"
    with open(log, "wb") as out:
        # -n: no system default.pa; -F: only our modules. Works as root without --system.
        proc = subprocess.Popen(
            [
                program,
                "-n",
                "-F",
                str(config),
                "--exit-idle-time=-1",
                "--daemonize=no",
                "--disallow-exit",
                "--disable-shm=yes",
                "--log-target=stderr",
            ],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
        )
    return proc, socket, log


@contextmanager
def null_sink() -> Iterator[str]:
    """A private PulseAudio whose default sink is a null sink and default source its monitor;
    PULSE_SERVER points at it while the block runs. Raises a one-line LipsyncError when
    PulseAudio is not installed or does not start."""
    program = shutil.which("pulseaudio")
    if program is None:
        raise LipsyncError(
            "the live benchmark needs PulseAudio for its null sink (Debian: apt-get install pulseaudio)"
        )
    with tempfile.TemporaryDirectory(prefix="lipsync-pulse-") as tmp:
        folder = Path(tmp)
        proc, socket, log = start_pulseaudio(folder, program=program, sink=NULL_SINK)
        deadline = time.monotonic() + 15
        while not socket.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        old = os.environ.get("PULSE_SERVER")
        try:
            if not socket.exists():
                tail = log.read_text(errors="replace").strip().splitlines()[-1:] or ["no output"]
                raise LipsyncError(f"PulseAudio did not start for the live benchmark: {tail[0]}")
            os.environ["PULSE_SERVER"] = f"unix:{socket}"
            yield os.environ["PULSE_SERVER"]
        finally:
            if old is None:
                os.environ.pop("PULSE_SERVER", None)
            else:
                os.environ["PULSE_SERVER"] = old
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()


@contextmanager
def private_display(env: dict[str, str]) -> Iterator[dict[str, str]]:
    """``env`` for a child process that opens windows: on Linux without a display, with the
    DISPLAY of an Xvfb started here for as long as the block runs; always with the xcb platform
    (``QOpenGLWidget`` and GL windows do not work on the offscreen one)."""
    env = dict(env)
    env.setdefault("QT_QPA_PLATFORM", "xcb")
    xvfb = None
    if sys.platform.startswith("linux") and not (env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")):
        xvfb, env["DISPLAY"] = start_xvfb()
    try:
        yield env
    finally:
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait(5)
