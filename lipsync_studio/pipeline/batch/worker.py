"""What runs on a worker: one line converted, its output files returned as bytes.

A worker never writes into OUT_DIR: the batch's own process writes every output and record
(atomically), so a worker killed at any moment leaves nothing half-written, and workers need
no shared file system for the outputs. Each worker process keeps the pipelines it has loaded,
keyed by the model's digest, so a model is loaded once per worker rather than once per line.
"""

from __future__ import annotations

import tempfile
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

from lipsync_studio.errors import LipsyncError
from lipsync_studio.io.export import NameMap, export_paths
from lipsync_studio.pipeline.batch.manifest import BatchLine
from lipsync_studio.pipeline.pipeline import Pipeline

CACHED_PIPELINES = 4
"""Pipelines a worker keeps (models x heads x voices in use by one batch, usually one)."""


@dataclass(frozen=True)
class ModelPayload:
    """A model file's bytes, scattered to the workers once when they do not share its path."""

    digest: str
    data: bytes


@dataclass(frozen=True)
class LineTask:
    """Everything a worker needs for one line.

    Attributes
    ----------
    line : BatchLine
    model_digest : SHA-256 of the model file (the worker's cache key)
    model : the model's bytes, or None to read ``line.settings.model`` by path
    audio : the audio's bytes, or None to read ``line.audio`` by path
    name_map : the line's name map, read once by the batch
    """

    line: BatchLine
    model_digest: str
    model: ModelPayload | None = None
    audio: bytes | None = None
    name_map: NameMap | None = None


@dataclass(frozen=True)
class LineOutcome:
    """A worker's answer: the files of each format, or the error that stopped the line."""

    index: int
    seconds: float | None
    files: dict[str, bytes]
    error: str | None = None


_pipelines: OrderedDict[tuple[str, str | None, str | None], Pipeline] = OrderedDict()
_lock = threading.Lock()


def _pipeline_for(task: LineTask) -> Pipeline:
    s = task.line.settings
    voice = None if s.voice in (None, "auto") else s.voice
    key = (task.model_digest, s.head, voice)
    with _lock:
        if key in _pipelines:
            _pipelines.move_to_end(key)
            return _pipelines[key]
        model_path: Path | None = s.model
        if task.model is not None:
            model_path = _materialise_model(task.model)
        pipeline = Pipeline.load(model_path, s.head, voice=voice)
        _pipelines[key] = pipeline
        while len(_pipelines) > CACHED_PIPELINES:
            _pipelines.popitem(last=False)
        return pipeline


def _materialise_model(payload: ModelPayload) -> Path:
    """The scattered model as a file in the worker's temporary folder (written once)."""
    from lipsync_studio.io.atomic import atomic_write_bytes

    folder = Path(tempfile.gettempdir()) / "lipsync-studio-models"
    folder.mkdir(exist_ok=True)
    path = folder / f"{payload.digest}.npz"
    if not path.is_file():
        atomic_write_bytes(path, payload.data)
    return path


def convert_line(task: LineTask) -> LineOutcome:
    """Convert one line and export it into a temporary folder; return the files' bytes.

    A bad line (unreadable audio, a model or head that does not load, a failed export) comes
    back as an outcome with ``error`` set, naming the line's audio file, as ``lipsync convert``
    would say it; an unexpected exception is reported the same way rather than ending the batch.
    """
    from lipsync_studio.pipeline.export import export_clip

    line = task.line
    with tempfile.TemporaryDirectory(prefix="lipsync-line-") as tmp:
        audio = line.audio
        if task.audio is not None:
            audio = Path(tmp) / f"audio{line.audio.suffix}"
            audio.write_bytes(task.audio)
        try:
            pipeline = _pipeline_for(task)
            if line.settings.voice == "auto":
                pipeline = pipeline.calibrated_to_file(audio)
            track = pipeline.convert_file(audio, line.settings.config)
            paths = export_paths(Path(tmp) / "out", line.settings.formats)
            export_clip(pipeline, track, None, paths, name_map=task.name_map)
            files = {fmt: path.read_bytes() for fmt, path in paths.items()}
        except LipsyncError as exc:
            return LineOutcome(line.index, None, {}, str(exc).replace(str(audio), str(line.audio)))
        except Exception as exc:
            message = f"internal error: {type(exc).__name__}: {exc}"
            return LineOutcome(line.index, None, {}, f"{line.audio}: {message}")
    return LineOutcome(line.index, track.seconds, files)
