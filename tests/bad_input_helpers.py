"""What the bad-input tests share. Each case gives a correct result, or one actionable line and
exit 2; the CLI runs in-process through ``lipsync_studio.cli.main`` (the same code as ``python -m
lipsync_studio.cli``; a few cases also run it as a real process), its output read by ``Run``
(the ``cli`` fixture). Every bad file is made in ``tmp_path``; real speech and real tracks come
from the shared GRID corpus. "No partial output" is checked by listing the output folder before
and after: nothing new, not even a temporary file."""

from __future__ import annotations

import functools
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf

from lipsync_studio.resources import default_model_path

CLIP_UTT = "bbaf2n"
"""The GRID utterance whose audio the format cases re-encode (3 s of speech, 16 kHz mono)."""


_PROGRESS_BAR = re.compile(r"\d+%\|.*\| *\d+/\d+")
"""A tqdm bar (train and evaluate draw them on stderr while reading the corpus)."""


class Run:
    """Exit code and output of one in-process CLI run."""

    def __init__(self, code: int, out: str, err: str) -> None:
        self.code, self.out, self.err = code, out, err

    def error_line(self, command: str) -> str:
        """The single ``lipsync <command>: error: ...`` message; fails unless exit 2, no traceback.

        A progress bar left open may share the message's line (see
        ``test_the_error_starts_its_own_line``); here only the message itself is checked.
        """
        assert "Traceback" not in self.err, self.err
        assert self.code == 2, f"exit {self.code}, expected 2:\n{self.err}"
        tag = f"lipsync {command}: error: "
        pieces = [p for p in re.split(r"[\r\n]", self.err) if p.strip()]
        lines = [p[p.index(tag) :] for p in pieces if tag in p]
        assert len(lines) == 1, self.err
        others = [p for p in pieces if tag not in p and not _PROGRESS_BAR.search(p)]
        assert not others, f"stderr holds more than the error line:\n{self.err}"
        return lines[0]

    def lines(self) -> list[str]:
        """stderr as a terminal shows it: each carriage return rewrites the line."""
        return [ln.rsplit("\r", 1)[-1] for ln in self.err.splitlines() if ln.rsplit("\r", 1)[-1].strip()]


def listing(folder: Path) -> set[str]:
    """Every name in ``folder``, hidden temporaries included."""
    return {p.name for p in folder.iterdir()}


def track_weights(track_path: Path) -> np.ndarray:
    """The weights [shape=(T, J)] of a JSON weight track."""
    doc = json.loads(track_path.read_text())
    return np.asarray(doc["weights"], dtype=np.float64)


def track_names(track_path: Path) -> list[str]:
    """The channel names of a JSON weight track."""
    return list(json.loads(track_path.read_text())["names"])


@functools.cache
def clip_speech(grid_utts: Path) -> tuple[np.ndarray, int]:
    """Real speech: 1 s of a GRID utterance (from its first word on), float64 at its own rate."""
    y, sr = sf.read(grid_utts / f"{CLIP_UTT}.wav", dtype="float64")
    return y[int(0.3 * sr) : int(1.3 * sr)], int(sr)


@functools.cache
def npz_arrays(path: Path) -> dict[str, Any]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def bundled_arrays() -> dict[str, Any]:
    """A fresh dict of the bundled model's arrays (edits replace entries, never write into them)."""
    return dict(npz_arrays(default_model_path()))


class Payload:
    """Unpickling this creates the file named in ``MARKER``: the proof that code ran."""

    def __reduce__(self) -> tuple[object, tuple[Path]]:
        return (Path.touch, (Path(MARKER[0]),))


MARKER: list[str] = []
