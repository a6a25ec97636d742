"""`lipsync import-take TAKE... -o CORPUS_DIR [--video FILE] [--fps 60] [--offset S]`: Live Link
Face takes to a features corpus with ARKit names.

A take is what the Live Link Face app records: a folder with a CSV of the 52 ARKit blendshape
weights (about 60 rows a second) and a video of the face with its audio. TAKE is such a folder
or the CSV itself; the video is the one given with ``--video``, else the video (or audio file)
beside the CSV with the same stem, else the only one in its folder.

The CSV (read by ``io.export.csv_arkit.read_take``, which says what it accepts): a header
``Timecode,BlendShapeCount,EyeBlinkLeft,...,TongueOut`` and then head and eye rotations
(``HeadYaw`` ... ``RightEyeRoll``), which are dropped. The weights are resampled from the rows'
times onto a uniform grid at ``--fps`` covering the audio (``core.timing``), so a dropped row
leaves no step in time; the first row is taken to be the first instant of the video
(``--offset`` moves the weights later by S seconds when a take says otherwise).

Each take becomes ``<take>.wav`` (the audio, mono, at its own rate) and ``<take>.npz``
(``features`` (T, 52) in ARKit order, ``fps``, ``names``), written together or not at all.
``lipsync train CORPUS_DIR`` then trains a model whose outputs are ARKit weights, which drive an
ARKit rig by name with no solve.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import BinaryIO

import numpy as np

from lipsync_studio.commands.common import positive_float
from lipsync_studio.config import TAKE_FPS
from lipsync_studio.errors import CorpusError

MEDIA_SUFFIXES = (".mov", ".mp4", ".m4v", ".mkv", ".webm", ".avi", ".mpg", ".mpeg", ".wav", ".flac")
AUDIO_SUFFIXES = (".wav", ".flac")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "import-take", help="Live Link Face takes (CSV + video) to a features corpus with ARKit names"
    )
    p.add_argument("takes", nargs="+", help="take folders, or their CSV files")
    p.add_argument("-o", "--output", required=True, help="corpus folder to write (created if missing)")
    p.add_argument("--video", default=None, help="the take's video (or audio file), for a single CSV")
    p.add_argument(
        "--fps",
        type=positive_float,
        default=TAKE_FPS,
        help=f"frame rate of the written weights (default {TAKE_FPS:g})",
    )
    p.add_argument(
        "--offset", type=float, default=0.0, metavar="S", help="the weights start S seconds into the video"
    )
    p.set_defaults(run=run)


def _find_csv(take: Path) -> Path:
    if take.is_file():
        return take
    if not take.is_dir():
        raise CorpusError(f"{take}: no such take folder or CSV file")
    found = sorted(take.glob("*.csv"))
    if len(found) != 1:
        raise CorpusError(
            f"{take}: holds {len(found)} CSV files; a take folder holds one (give the CSV itself)"
        )
    return found[0]


def _find_media(csv_path: Path) -> Path:
    folder = csv_path.parent
    media = [p for p in sorted(folder.iterdir()) if p.suffix.lower() in MEDIA_SUFFIXES]
    same = [p for p in media if p.stem == csv_path.stem]
    if len(same) == 1:
        return same[0]
    if len(media) == 1:
        return media[0]
    raise CorpusError(
        f"{csv_path}: {'no' if not media else len(media)} videos beside it to take the audio from; "
        "give the take's video with --video"
    )


def _read_media_audio(path: Path) -> tuple[np.ndarray, int]:
    """Mono samples (int16 or float) and their rate, from a video's audio track or an audio file."""
    from lipsync_studio.errors import AudioFileError

    if path.suffix.lower() in AUDIO_SUFFIXES:
        import soundfile as sf

        try:
            data, rate = sf.read(path, dtype="float32", always_2d=True)
        except RuntimeError as exc:
            raise AudioFileError(f"{path}: not a readable audio file ({exc})") from exc
        return data.mean(axis=1), int(rate)
    from lipsync_studio.io.video import probe_video, read_audio_track

    return read_audio_track(probe_video(path))


def import_take(
    take: Path, output: Path, *, video: Path | None = None, fps: float = TAKE_FPS, offset: float = 0.0
) -> tuple[Path, Path]:
    """One take into ``output``: ``<name>.wav`` and ``<name>.npz``, written together.

    Returns
    -------
    (wav, npz) paths
    """
    import soundfile as sf

    from lipsync_studio.core.timing import frame_times, resample
    from lipsync_studio.io.atomic import all_or_nothing, atomic_write
    from lipsync_studio.io.export.csv_arkit import read_take
    from lipsync_studio.io.export.name_map import ARKIT_52

    csv_path = _find_csv(take)
    curves = read_take(csv_path)
    if len(curves.times) < 2:
        raise CorpusError(f"{csv_path}: holds one row of weights; a take needs at least two")
    media = video or _find_media(csv_path)
    samples, rate = _read_media_audio(media)
    seconds = len(samples) / rate
    if seconds < 0.5:
        raise CorpusError(f"{media}: its audio lasts {seconds:.2f} s; a take needs speech to train on")
    weights = resample(curves.weights, curves.times + offset, frame_times(seconds, fps))
    name = take.name if take.is_dir() else csv_path.stem
    wav, npz = output / f"{name}.wav", output / f"{name}.npz"

    def write_wav(fh: BinaryIO) -> None:
        sf.write(fh, samples, rate, format="WAV", subtype="PCM_16" if samples.dtype == np.int16 else "FLOAT")

    def write_npz(fh: BinaryIO) -> None:
        np.savez(fh, features=weights, fps=np.float64(fps), names=np.array(ARKIT_52))

    with all_or_nothing():
        atomic_write(wav, write_wav, error=CorpusError)
        atomic_write(npz, write_npz, error=CorpusError)
    return wav, npz


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.errors import LipsyncError, ParameterError

    takes = [Path(t) for t in args.takes]
    if args.video and len(takes) != 1:
        raise ParameterError("--video names the video of one take; give one take with it")
    output = Path(args.output)
    output.mkdir(parents=True, exist_ok=True)
    done = 0
    for take in takes:
        try:
            wav, npz = import_take(
                take,
                output,
                video=Path(args.video) if args.video else None,
                fps=args.fps,
                offset=args.offset,
            )
        except LipsyncError as exc:
            if len(takes) == 1:
                raise
            print(f"skipped {take}: {exc}", file=sys.stderr)
            continue
        done += 1
        print(f"{take} -> {npz.name} + {wav.name}", file=sys.stderr)
    if not done:
        raise CorpusError(f"none of the {len(takes)} takes could be imported")
    plural = "s" if done != 1 else ""
    print(f"wrote {done} take{plural} to {output}; train with: lipsync train {output} -o MODEL")
    return 0
