"""Running the user's ``lipsync convert`` as a child process and reading its JSON track (no ``bpy``).

The command is the one set in the add-on's preferences, else ``lipsync`` on PATH, else the
one of the installation that wrote the add-on (``product.json``). Whatever goes wrong (no
command, a command that cannot start, fails, or writes no track) is a :class:`CommandError`
whose text is one line a user can act on.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

TRACK_FORMAT = "lipsync-studio.weights"
SETTINGS_HINT = "Edit > Preferences > Add-ons > Lipsync Studio"


class CommandError(RuntimeError):
    """The ``lipsync`` command is missing or failed; the text says why and what to do."""


def find_command(configured: str, recorded: str | None) -> str:
    """The ``lipsync`` executable to run.

    Parameters
    ----------
    configured : the path set in the add-on's preferences, or "" for none
    recorded : the installation's own command, from ``product.json``, or None

    Raises
    ------
    CommandError
        when the configured path is not an executable file, or there is no command at all.
    """
    if configured.strip():
        path = Path(configured.strip()).expanduser()
        if not path.is_file():
            raise CommandError(
                f"the lipsync command set in the add-on's preferences, {path}, does not exist; "
                f"fix the path ({SETTINGS_HINT}) or clear it to use the one on PATH"
            )
        if not os.access(path, os.X_OK):
            raise CommandError(
                f"{path} is not executable; set the path of Lipsync Studio's `lipsync` command"
            )
        return str(path)
    on_path = shutil.which("lipsync")
    if on_path:
        return on_path
    if recorded and Path(recorded).is_file() and os.access(recorded, os.X_OK):
        return recorded
    where = f"on PATH or at {recorded}" if recorded else "on PATH"
    raise CommandError(
        f"the `lipsync` command was not found {where}: install Lipsync Studio, or set the path of "
        f"its `lipsync` command in {SETTINGS_HINT}"
    )


@dataclass(frozen=True)
class Track:
    """A weight track as ``lipsync convert`` writes it (``docs/weights-format.md``).

    Attributes
    ----------
    fps : frames per second
    names : channel names [len C]
    weights : T rows of C weights in [0, 1]
    """

    fps: float
    names: tuple[str, ...]
    weights: tuple[tuple[float, ...], ...]

    @property
    def n_frames(self) -> int:
        return len(self.weights)


def read_track(path: Path, *, fps: float) -> Track:
    """Read and check a ``lipsync-studio.weights`` JSON track written at ``fps``.

    Raises
    ------
    CommandError
        when the file is missing, not JSON, not a weight track, at another frame rate, or has a
        row of the wrong length or a weight outside [0, 1].
    """
    bad = f"the lipsync command wrote {path.name}, but"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as e:
        raise CommandError(f"the lipsync command exited without writing {path.name}") from e
    except (OSError, ValueError) as e:
        raise CommandError(f"{bad} it cannot be read as JSON ({e})") from e
    if not isinstance(doc, dict) or doc.get("format") != TRACK_FORMAT or doc.get("version") != 1:
        raise CommandError(
            f"{bad} it is not a {TRACK_FORMAT} version 1 track; is the command Lipsync Studio's?"
        )
    names, rows, got_fps = doc.get("names"), doc.get("weights"), doc.get("fps")
    if not isinstance(got_fps, (int, float)) or not math.isclose(got_fps, fps, rel_tol=1e-9):
        raise CommandError(f"{bad} at {got_fps} fps instead of the scene's {fps:g}")
    if (
        not isinstance(names, list)
        or not all(isinstance(n, str) for n in names)
        or len(set(names)) != len(names)
    ):
        raise CommandError(f"{bad} its channel names are not a list of distinct names")
    if not isinstance(rows, list):
        raise CommandError(f"{bad} it has no list of weights")
    weights = []
    for k, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != len(names):
            raise CommandError(f"{bad} frame {k} does not have {len(names)} weights")
        for j, w in enumerate(row):
            if not isinstance(w, (int, float)) or isinstance(w, bool) or not 0.0 <= w <= 1.0:
                raise CommandError(f"{bad} frame {k}, channel {names[j]}: {w!r} is not a weight in [0, 1]")
        weights.append(tuple(float(w) for w in row))
    return Track(fps=float(got_fps), names=tuple(names), weights=tuple(weights))


@dataclass(frozen=True)
class ConvertOptions:
    """The ``lipsync convert`` options a bake passes (None or "" leaves the command's default).

    Attributes
    ----------
    fps : the scene's frame rate
    method, solver, shapes : ``--method``, ``--solver``, ``--shapes``
    history : ``--history`` (L), or None for the model's
    articulation, beta : ``--articulation``, ``--beta``
    head : ``--head``: "default", "ict", or a head file or folder
    model : ``--model`` file, or ""
    voice : ``--voice``: "", "auto", or a calibration file
    name_map : ``--name-map`` JSON file, or ""
    """

    fps: float
    method: str
    solver: str
    shapes: str
    history: int | None
    articulation: float
    beta: float
    head: str = "default"
    model: str = ""
    voice: str = ""
    name_map: str = ""

    def arguments(self, audio: str, output: str) -> list[str]:
        """The command line after the executable: ``convert AUDIO -o OUTPUT --fps ...``."""
        args = ["convert", audio, "-o", output, "--fps", f"{self.fps:g}", "--method", self.method]
        args += ["--solver", self.solver, "--shapes", self.shapes]
        # Blender keeps floats in single precision: 7 digits give its number back, not 0.30000001.
        args += ["--articulation", f"{self.articulation:.7g}", "--beta", f"{self.beta:.7g}"]
        if self.history is not None:
            args += ["--history", str(self.history)]
        if self.head and self.head != "default":
            args += ["--head", self.head]
        for flag, value in (("--model", self.model), ("--voice", self.voice), ("--name-map", self.name_map)):
            if value:
                args += [flag, value]
        return args


def _last_words(log: str) -> str:
    """The line of a child's stderr that says what went wrong: the CLI's one-line error, else the
    last line (a traceback's last line names the exception)."""
    lines = [ln.strip() for ln in log.splitlines() if ln.strip()]
    for line in reversed(lines):
        if line.startswith("lipsync convert:"):
            return line
    return lines[-1] if lines else ""


class ConvertJob:
    """One ``lipsync convert`` run in the background: start, poll, cancel, read the track.

    Parameters
    ----------
    command : the ``lipsync`` executable (:func:`find_command`)
    audio : the audio file
    options : the conversion's options
    """

    def __init__(self, command: str, audio: str, options: ConvertOptions) -> None:
        self.command = command
        self.audio = audio
        self.options = options
        self.folder = Path(tempfile.mkdtemp(prefix="lipsync-bake-"))
        self.output = self.folder / "track.json"
        self._process: subprocess.Popen[bytes] | None = None
        self._log: IO[bytes] | None = None
        self.cancelled = False

    @property
    def argv(self) -> list[str]:
        return [self.command, *self.options.arguments(self.audio, str(self.output))]

    def start(self) -> None:
        """Start the child; raise CommandError if it cannot start."""
        env = dict(os.environ)
        env.pop("PYTHONHOME", None)  # Blender's own Python must not leak into the command's
        flags = getattr(subprocess, "CREATE_NO_WINDOW", 0) if sys.platform == "win32" else 0
        self._log = (self.folder / "stderr.txt").open("wb")
        try:
            self._process = subprocess.Popen(
                self.argv,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=self._log,
                env=env,
                creationflags=flags,
            )
        except OSError as e:
            self.cleanup()
            raise CommandError(
                f"cannot run {self.command} ({e.strerror or e}); set the path of Lipsync Studio's "
                f"`lipsync` command in {SETTINGS_HINT}"
            ) from e

    def done(self) -> bool:
        """Whether the child has ended."""
        return self._process is None or self._process.poll() is not None

    def wait(self) -> None:
        if self._process is not None:
            self._process.wait()

    def cancel(self) -> None:
        """Stop the child and remove its files."""
        self.cancelled = True
        if self._process is not None and self._process.poll() is None:
            self._process.terminate()
            try:
                self._process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
        self.cleanup()

    def result(self) -> Track:
        """The track, once :meth:`done`; raise CommandError saying why there is none."""
        if self._process is None:
            raise CommandError("the conversion was never started")
        code = self._process.wait()
        if self._log is not None:
            self._log.close()
        log = (self.folder / "stderr.txt").read_text(encoding="utf-8", errors="replace")
        try:
            if code != 0:
                words = _last_words(log)
                if words.startswith("lipsync convert:"):
                    raise CommandError(words)
                raise CommandError(
                    f"{self.command} convert failed (exit {code}): {words or 'it printed nothing'}"
                )
            return read_track(self.output, fps=self.options.fps)
        finally:
            self.cleanup()

    def cleanup(self) -> None:
        if self._log is not None and not self._log.closed:
            self._log.close()
        shutil.rmtree(self.folder, ignore_errors=True)


def run_convert(command: str, audio: str, options: ConvertOptions) -> Track:
    """Convert in the foreground (scripts, tests): start, wait, read."""
    job = ConvertJob(command, audio, options)
    job.start()
    job.wait()
    return job.result()


def check_frame_rate(fps: float, offered: Sequence[float]) -> None:
    """Raise CommandError unless ``lipsync convert`` writes ``fps`` frames a second."""
    if not any(math.isclose(fps, f, rel_tol=1e-9) for f in offered):
        rates = ", ".join(f"{f:g}" for f in offered)
        raise CommandError(
            f"the scene runs at {fps:.6g} fps and lipsync convert writes {rates}: set Output "
            "Properties > Format > Frame Rate to one of them"
        )
