"""Content keys: what a line's outputs depend on, hashed, and the record kept beside them.

The key of a line is the SHA-256 of its audio bytes, model file, head files, voice calibration,
name map, conversion settings, output formats and the package version. Each finished line
leaves a record ``OUT_DIR/.lipsync-batch/<name>.key`` holding the key; a rerun skips a line
whose record has the same key and whose outputs are all there, and redoes any other.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

from lipsync_studio import __version__
from lipsync_studio.errors import ParameterError
from lipsync_studio.pipeline.batch.manifest import BatchLine
from lipsync_studio.resources import default_head_path, default_model_path, shared_data_dir

KEY_SCHEME = 1
"""Bumped when what goes into a key changes, so older records are redone rather than trusted."""

RECORD_FOLDER = ".lipsync-batch"

_CHUNK = 1 << 20


class Digests:
    """SHA-256 digests of files, each read once per batch (200 lines on one model hash it once)."""

    def __init__(self) -> None:
        self._files: dict[tuple[str, int, int], str] = {}

    def file(self, path: Path, *, what: str = "file") -> str:
        """Digest of a file's bytes.

        Raises
        ------
        ParameterError
            naming ``what`` and the path, when it is missing or unreadable.
        """
        try:
            st = path.stat()
        except OSError as exc:
            raise ParameterError(f"{path}: no such {what} ({exc.strerror or exc})") from None
        if path.is_dir():
            return self.tree(path)
        stamp = (str(path.resolve()), st.st_mtime_ns, st.st_size)
        known = self._files.get(stamp)
        if known is not None:
            return known
        h = hashlib.sha256()
        try:
            with path.open("rb") as fh:
                while chunk := fh.read(_CHUNK):
                    h.update(chunk)
        except OSError as exc:
            raise ParameterError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
        self._files[stamp] = h.hexdigest()
        return self._files[stamp]

    def tree(self, folder: Path) -> str:
        """Digest of every file under ``folder`` (names and bytes), for a head given as a folder."""
        h = hashlib.sha256()
        for p in sorted(q for q in folder.rglob("*") if q.is_file()):
            h.update(p.relative_to(folder).as_posix().encode())
            h.update(self.file(p).encode())
        return h.hexdigest()

    def head(self, source: str | None) -> str:
        """Digest of the files a head source loads (``data.heads.load_head``'s resolution)."""
        from lipsync_studio.data.heads.ict import ICT_NPZ_NAME

        if source is None or source == "default":
            return self.file(default_head_path(), what="head")
        if source == "ict":
            return self.file(shared_data_dir() / "ict_facekit" / ICT_NPZ_NAME, what="head")
        path = Path(source)
        digest = self.file(path, what="head")
        landmarks = path.with_name(path.stem + ".landmarks.json")
        if path.suffix.lower() in (".glb", ".gltf") and landmarks.is_file():
            digest += self.file(landmarks)
        return digest

    def model(self, path: Path | None) -> str:
        return self.file(path or default_model_path(), what="model file")

    def read_model(self, path: Path | None) -> bytes:
        """The model file's bytes, to scatter to workers that cannot read its path."""
        p = path or default_model_path()
        try:
            return p.read_bytes()
        except OSError as exc:
            raise ParameterError(f"{p}: cannot read the model file ({exc.strerror or exc})") from None


def content_key(line: BatchLine, digests: Digests) -> tuple[str, str]:
    """(key, model digest) of ``line``.

    Raises
    ------
    ParameterError
        for an audio, model, head, voice or name-map file that is missing or unreadable.
    """
    s = line.settings
    model = digests.model(s.model)
    voice: str | None = s.voice
    if voice not in (None, "auto"):
        voice = digests.file(Path(voice), what="voice calibration")
    parts: dict[str, Any] = {
        "scheme": KEY_SCHEME,
        "version": __version__,
        "audio": digests.file(line.audio, what="audio file"),
        "model": model,
        "head": digests.head(s.head),
        "voice": voice,
        "name_map": digests.file(s.name_map, what="name map") if s.name_map else None,
        "config": asdict(s.config),
        "formats": sorted(s.formats),
    }
    text = json.dumps(parts, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest(), model


def record_path(out_dir: Path, name: str) -> Path:
    return out_dir / RECORD_FOLDER / f"{name}.key"


def read_record(out_dir: Path, name: str) -> dict[str, Any] | None:
    """The record a finished line left, or None (none yet, or unreadable: the line is redone)."""
    try:
        doc = json.loads(record_path(out_dir, name).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def is_current(record: dict[str, Any] | None, key: str, out_dir: Path) -> bool:
    """Whether a record says the line was made with ``key`` and all its outputs are still there."""
    if record is None or record.get("key") != key:
        return False
    outputs = record.get("outputs")
    return isinstance(outputs, list) and all((out_dir / o).is_file() for o in outputs)
