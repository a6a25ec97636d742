"""The ``lipsync-studio.weights`` JSON track: write, read, validate.

The layout is documented in docs/weights-format.md and as a JSON Schema shipped in
``lipsync_studio/io/schemas/weights.schema.json``. Reading checks the document against the
schema (on its header and the first rows of its arrays, since jsonschema walks millions of
numbers slowly) and then checks every number with numpy: rows as long as ``names``, weights
finite and in [0, 1], as many PCA rows as weight rows.

Weights are written with 6 decimals (1e-6 is far below anything a face shows) and PCA
coefficients at full double precision.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from lipsync_studio.core.track import TRACK_FORMAT, TRACK_VERSION, WeightTrack
from lipsync_studio.errors import ExportError
from lipsync_studio.io import atomic
from lipsync_studio.io.atomic import atomic_write

logger = logging.getLogger(__name__)

_SCHEMA_ROWS = 3
"""Rows of weights and pca that the JSON Schema check sees; numpy checks all of them."""


@lru_cache(maxsize=1)
def track_schema() -> dict[str, Any]:
    """The JSON Schema of the track format, as shipped in the package."""
    text = (
        resources.files("lipsync_studio.io")
        .joinpath("schemas", "weights.schema.json")
        .read_text(encoding="utf-8")
    )
    schema: dict[str, Any] = json.loads(text)
    return schema


def validate_track(track: WeightTrack, source: str = "track") -> None:
    """Raise ExportError if ``track`` cannot be written as a valid document.

    Checks: fps > 0, names unique and non-empty, weights (T, J) finite in [0, 1] with J names,
    pca (T, D) finite if present.
    """
    if not (np.isfinite(track.fps) and track.fps > 0):
        raise ExportError(f"{source}: fps must be a positive number, got {track.fps!r}")
    names = track.names
    if len(names) == 0 or any(not isinstance(n, str) or not n for n in names):
        raise ExportError(f"{source}: names must be a non-empty list of non-empty strings")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ExportError(f"{source}: channel names repeat: {', '.join(dup[:5])}")
    w = np.asarray(track.weights)
    if w.ndim != 2 or w.shape[1] != len(names):
        raise ExportError(
            f"{source}: weights must be frames x {len(names)} names, got shape {w.shape}"
        )
    _check_values(w, names, source, "weights", unit_range=True)
    if track.pca is not None:
        p = np.asarray(track.pca)
        if p.ndim != 2 or p.shape[0] != w.shape[0]:
            raise ExportError(
                f"{source}: pca must have one row per frame ({w.shape[0]}), got shape {p.shape}"
            )
        _check_values(p, None, source, "pca", unit_range=False)


def _check_values(
    a: np.ndarray, names: tuple[str, ...] | None, source: str, what: str, *, unit_range: bool
) -> None:
    bad = ~np.isfinite(a)
    if unit_range:
        with np.errstate(invalid="ignore"):
            bad |= (a < 0.0) | (a > 1.0)
    if bad.any():
        t, j = (int(x) for x in np.argwhere(bad)[0])
        col = names[j] if names is not None else f"dim {j}"
        rule = "finite and in [0, 1]" if unit_range else "finite"
        raise ExportError(
            f"{source}: {what} must be {rule}; frame {t}, {col} is {float(a[t, j])!r} "
            f"({int(bad.sum())} bad values in all)"
        )


def track_header(track: WeightTrack) -> dict[str, Any]:
    """Every field of the document except the ``weights`` and ``pca`` arrays."""
    return {
        "format": TRACK_FORMAT,
        "version": TRACK_VERSION,
        "fps": float(track.fps),
        "names": list(track.names),
        "audio": dict(track.audio),
        "model": dict(track.model),
        "head": dict(track.head),
        "params": dict(track.params),
    }


_ROW_CHUNK = 2048


def _row_lines(a: np.ndarray, decimals: int | None) -> Iterator[str]:
    """JSON rows of ``a``, one per frame, made a chunk of frames at a time (bounded memory)."""
    a = np.asarray(a, dtype=np.float64)
    for start in range(0, a.shape[0], _ROW_CHUNK):
        block = a[start : start + _ROW_CHUNK]
        if decimals is not None:
            block = np.round(block, decimals) + 0.0
        yield from (json.dumps(row) for row in block.tolist())


def _track_pieces(track: WeightTrack) -> Iterator[str]:
    """The document as text pieces: the header indented, then one line per frame."""
    validate_track(track)
    head = json.dumps(track_header(track), indent=1, ensure_ascii=False, default=_json_default)
    yield head[:-2] if head.endswith("\n}") else head[:-1]
    arrays: list[tuple[str, np.ndarray | None, int | None]] = [
        ("weights", track.weights, 6),
        ("pca", track.pca, None),
    ]
    for key, array, decimals in arrays:
        if array is None:
            yield f',\n "{key}": null'
            continue
        yield f',\n "{key}": [\n'
        for i, line in enumerate(_row_lines(array, decimals)):
            yield line if i == 0 else ",\n" + line
        yield "\n]"
    yield "\n}\n"


def _json_default(value: object) -> object:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def write_track(track: WeightTrack, path: str | Path) -> Path:
    """Write ``track`` as a ``lipsync-studio.weights`` document, atomically.

    The text is streamed to the file piece by piece, so an hour-long track never exists as one
    string in memory.
    """
    write_all = atomic._write_all  # looked up at call time, so tests can simulate a full disk
    pieces = _track_pieces(track)
    first = next(pieces)  # validates the track before any file is made

    def produce(fh: BinaryIO) -> None:
        write_all(fh, first.encode("utf-8"))
        for piece in pieces:
            write_all(fh, piece.encode("utf-8"))

    return atomic_write(path, produce)


def validate_document(doc: object, source: str = "track") -> None:
    """Raise ExportError naming ``source`` and the first fault if ``doc`` breaks the schema."""
    import jsonschema

    if not isinstance(doc, dict):
        raise ExportError(
            f"{source}: a weight track must be a JSON object, got {type(doc).__name__}"
        )
    if doc.get("format") != TRACK_FORMAT:
        raise ExportError(
            f"{source}: not a weight track (format is {doc.get('format')!r}, "
            f"expected {TRACK_FORMAT!r}); give a file written by `lipsync convert`"
        )
    if doc.get("version") != TRACK_VERSION:
        raise ExportError(
            f"{source}: track format version {doc.get('version')!r} is not supported "
            f"(this build reads version {TRACK_VERSION}); re-run `lipsync convert`"
        )
    sample = dict(doc)
    for key in ("weights", "pca"):
        if isinstance(sample.get(key), list):
            sample[key] = sample[key][:_SCHEMA_ROWS]
    validator = jsonschema.Draft202012Validator(track_schema())
    errors = sorted(validator.iter_errors(sample), key=lambda e: list(e.path))
    if errors:
        first = errors[0]
        where = "/".join(str(p) for p in first.path) or "(top level)"
        raise ExportError(f"{source}: invalid weight track at {where}: {first.message}")


def _matrix(rows: list[Any], width: int | None, source: str, what: str) -> np.ndarray:
    """Rows of numbers as a float64 (T, width) array, with the first faulty row named."""
    if len(rows) == 0:
        return np.zeros((0, width or 0), dtype=np.float64)
    if width is None:
        width = len(rows[0]) if isinstance(rows[0], list) else -1
    for t, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != width:
            n = len(row) if isinstance(row, list) else type(row).__name__
            raise ExportError(f"{source}: {what} frame {t} has {n} values, expected {width}")
    try:
        return np.asarray(rows, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ExportError(f"{source}: {what} must hold only numbers ({e})") from e


def track_from_document(doc: dict[str, Any], source: str = "track") -> WeightTrack:
    """Validate a parsed document and build its WeightTrack."""
    validate_document(doc, source)
    names = tuple(doc["names"])
    weights = _matrix(doc["weights"], len(names), source, "weights")
    pca = None
    if doc.get("pca") is not None:
        pca = _matrix(doc["pca"], None, source, "pca")
        if pca.shape[0] != weights.shape[0]:
            raise ExportError(
                f"{source}: pca has {pca.shape[0]} frames but weights has {weights.shape[0]}"
            )
    track = WeightTrack(
        fps=float(doc["fps"]),
        names=names,
        weights=weights,
        pca=pca,
        audio=dict(doc.get("audio") or {}),
        model=dict(doc.get("model") or {}),
        head=dict(doc.get("head") or {}),
        params=dict(doc.get("params") or {}),
    )
    validate_track(track, source)
    return track


def read_track(path: str | Path) -> WeightTrack:
    """Read and validate a ``lipsync-studio.weights`` file.

    Raises
    ------
    ExportError
        if the file is missing, not JSON, or not a valid track, naming the file and the fault.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError as e:
        raise ExportError(f"weight track {p} does not exist; check the path") from e
    except (OSError, UnicodeDecodeError) as e:
        raise ExportError(f"cannot read weight track {p}: {e}") from e
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise ExportError(
            f"{p} is not valid JSON (line {e.lineno}, column {e.colno}: {e.msg}); was it truncated?"
        ) from e
    return track_from_document(doc, str(p))
