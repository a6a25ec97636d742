"""Batch lines: what to convert, with which model, head and settings, and under which name.

A manifest is a CSV file with a ``path`` column (the audio file) and optional columns that
override the batch's settings for one line:

``name``      output name inside OUT_DIR, may hold folders (default: the audio path relative
              to the manifest's folder, without its suffix, so en/a.wav and fr/a.wav differ)
``model``     model file         ``head``      default, ict, or a head file/folder
``method``    conventional, proposed or trajectory
``fps``       output frame rate (one of config.EXPORT_FPS)
``name_map``  a ``--name-map`` JSON file
``formats``   output formats separated by spaces, commas or semicolons (json, fbx, gltf, csv)
``voice``     a voice calibration file, or auto

Relative paths are relative to the manifest's folder. An empty cell keeps the batch's setting.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath

from lipsync_studio.config import EXPORT_FPS, METHODS, ConvertConfig
from lipsync_studio.errors import LipsyncError, ParameterError
from lipsync_studio.io.export import check_export_formats

AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3")

MANIFEST_COLUMNS = ("path", "name", "model", "head", "method", "fps", "name_map", "formats", "voice")


@dataclass(frozen=True)
class LineSettings:
    """The batch's settings, which a manifest's columns may override line by line.

    Attributes
    ----------
    config : ConvertConfig of every line (method, L, solver, fps ...)
    formats : output formats, keys of ``io.export.EXPORT_SUFFIX``
    model : model file, None for the bundled model
    head : head source as ``data.heads.load_head`` takes it, None for the bundled head
    voice : a voice calibration file, "auto" (calibrate each line to itself), or None
    name_map : a ``--name-map`` JSON file, or None
    """

    config: ConvertConfig = field(default_factory=ConvertConfig)
    formats: tuple[str, ...] = ("json",)
    model: Path | None = None
    head: str | None = None
    voice: str | None = None
    name_map: Path | None = None

    def __post_init__(self) -> None:
        if not self.formats:
            raise ParameterError("a batch needs at least one output format (json, fbx, gltf, csv)")
        check_export_formats(self.formats)
        if self.config.fps not in EXPORT_FPS:
            raise ParameterError(
                f"fps must be one of {', '.join(f'{f:g}' for f in EXPORT_FPS)}, got {self.config.fps:g}"
            )


@dataclass(frozen=True)
class BatchLine:
    """One line of a batch: an audio file and everything its outputs depend on.

    Attributes
    ----------
    index : 1-based position in the manifest (its data row) or in the folder's sorted files
    name : output name inside OUT_DIR, a relative POSIX path without suffix
    audio : the audio file
    settings : LineSettings of this line
    """

    index: int
    name: str
    audio: Path
    settings: LineSettings


def lines_from_files(files: Iterable[Path], settings: LineSettings) -> list[BatchLine]:
    """One line per audio file, named by its stem (``lipsync convert FOLDER``).

    Raises
    ------
    ParameterError
        when two files share a stem (their outputs would overwrite each other).
    """
    lines = [
        BatchLine(index=i, name=Path(f).stem, audio=Path(f), settings=settings)
        for i, f in enumerate(files, start=1)
    ]
    _check_unique(lines, "input")
    return lines


def read_lines(source: str | Path, settings: LineSettings) -> list[BatchLine]:
    """The lines of a manifest CSV, or of every audio file in a folder (sorted, not recursive).

    Raises
    ------
    ParameterError
        for a missing source, a folder without audio, a manifest without a ``path`` column, an
        unknown column, a bad cell (naming the file, row and column), or two lines with one name.
    """
    src = Path(source)
    if src.is_dir():
        found = sorted(p for p in src.iterdir() if p.suffix.lower() in AUDIO_SUFFIXES)
        if not found:
            raise ParameterError(f"{src}: the folder holds no WAV, FLAC, OGG or MP3 files")
        return lines_from_files(found, settings)
    if not src.is_file():
        raise ParameterError(f"{src}: no such manifest or folder")
    try:
        with src.open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.DictReader(fh))
            columns = list(rows[0]) if rows else []
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ParameterError(f"{src}: cannot read the manifest ({exc})") from None
    if "path" not in columns:
        raise ParameterError(
            f"{src}: a manifest is a CSV file with a header row and a 'path' column "
            f"(optional: {', '.join(MANIFEST_COLUMNS[1:])})"
        )
    unknown = [c for c in columns if c not in MANIFEST_COLUMNS]
    if unknown:
        raise ParameterError(
            f"{src}: unknown column(s) {', '.join(map(repr, unknown))}; "
            f"the columns are {', '.join(MANIFEST_COLUMNS)}"
        )
    lines = [_line(src, row_no, row, settings) for row_no, row in enumerate(rows, start=1)]
    _check_unique(lines, f"{src} row")
    return lines


def _line(manifest: Path, row_no: int, row: Mapping[str, str | None], base: LineSettings) -> BatchLine:
    where = f"{manifest}: row {row_no}"
    folder = manifest.parent

    def cell(column: str) -> str:
        return (row.get(column) or "").strip()

    def local(text: str) -> Path:
        p = Path(text).expanduser()
        return p if p.is_absolute() else folder / p

    if not cell("path"):
        raise ParameterError(f"{where}: the 'path' cell is empty")
    audio = local(cell("path"))
    changes: dict[str, object] = {}
    config = base.config
    try:
        if cell("method"):
            if cell("method") not in METHODS:
                raise ParameterError(f"method must be one of {', '.join(METHODS)}, got {cell('method')!r}")
            config = replace(config, method=cell("method"))
        if cell("fps"):
            try:
                config = replace(config, fps=float(cell("fps")))
            except ValueError:
                raise ParameterError(f"fps must be a number, got {cell('fps')!r}") from None
        if cell("formats"):
            changes["formats"] = tuple(
                f for f in cell("formats").replace(",", " ").replace(";", " ").split() if f
            )
        if cell("model"):
            changes["model"] = local(cell("model"))
        if cell("head"):
            head = cell("head")
            changes["head"] = head if head in ("default", "ict") else str(local(head))
        if cell("voice"):
            voice = cell("voice")
            changes["voice"] = voice if voice == "auto" else str(local(voice))
        if cell("name_map"):
            changes["name_map"] = local(cell("name_map"))
        settings = replace(base, config=config, **changes)  # type: ignore[arg-type]
    except LipsyncError as exc:
        raise ParameterError(f"{where}: {exc}") from None
    name = cell("name") or _default_name(audio, folder)
    pure = PurePosixPath(name)
    if pure.is_absolute() or ".." in pure.parts or not pure.parts:
        raise ParameterError(f"{where}: the name {name!r} must be a relative path inside OUT_DIR")
    return BatchLine(index=row_no, name=str(pure), audio=audio, settings=settings)


def _default_name(audio: Path, folder: Path) -> str:
    try:
        rel = audio.resolve().relative_to(folder.resolve())
    except ValueError:
        return audio.stem
    return rel.with_suffix("").as_posix()


def _check_unique(lines: list[BatchLine], what: str) -> None:
    seen: dict[str, BatchLine] = {}
    for line in lines:
        first = seen.setdefault(line.name, line)
        if first is not line:
            raise ParameterError(
                f"{what} {first.index} and {line.index} would both write {line.name!r} "
                f"({first.audio}, {line.audio}); give them different names"
            )
