"""Training corpora: a folder of ``<utt>.wav`` with ``<utt>.npz`` beside each.

The npz holds either ``landmarks`` (T, 68, 2) (a landmarks corpus, image pixels) or
``features`` (T, D) with optional ``names`` (D,) (a features corpus, e.g. rig weights), plus
``fps``. An optional ``<utt>.align`` (GRID word alignment, ``start end word`` in 1/25000 s)
marks silent segments (``sil``), which give the speaker's neutral rest shape; without one (or
with ``alignments=False``) silence is found from the audio itself (``core.vad``).
"""

from __future__ import annotations

import dataclasses
import logging
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lipsync_studio.config import FeatureConfig
from lipsync_studio.core.augment import augment
from lipsync_studio.core.features import MFCCExtractor
from lipsync_studio.core.timing import mfcc_frame_times
from lipsync_studio.core.vad import silent_frames
from lipsync_studio.errors import AudioFileError, CorpusError
from lipsync_studio.io.audio import load_audio

logger = logging.getLogger(__name__)

ALIGN_UNITS_PER_SECOND = 25000.0
MAX_DURATION_MISMATCH = 0.25
AUGMENT_TALKERS = 12
"""How many earlier utterances make the other-speech pool of multi-condition copies."""

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class Utterance:
    """One utterance of a corpus.

    Attributes
    ----------
    name : str
    audio_path : Path
    mfcc : np.ndarray [shape=(Ta, 13)], raw (unstandardised) MFCCs at 100 fps
    visual : np.ndarray [shape=(Tv, 68, 2)] or [shape=(Tv, D)], the raw track (NaN rows kept)
    valid : np.ndarray [shape=(Tv,), bool], finite visual frames
    fps : float, of ``visual``
    silent : np.ndarray [shape=(Ta,), bool], audio frames in silence
    condition : str, "" as recorded, else which multi-condition copy this is (its MFCCs are of
        altered audio; its visual track is the recording's)
    speaker : str, whose utterance it is: the corpus's speaker (``corpus_speaker``)
    """

    name: str
    audio_path: Path
    mfcc: np.ndarray
    visual: np.ndarray
    valid: np.ndarray
    fps: float
    silent: np.ndarray
    condition: str = ""
    speaker: str = ""


def corpus_speaker(root: str | Path) -> str:
    """The name a corpus's speaker goes by: its folder's name, or, for a folder named ``utts``
    (as in ``grid_s1/utts``), its parent's."""
    path = Path(root).resolve()
    return path.parent.name if path.name == "utts" and path.parent.name else path.name


@dataclass
class CorpusReport:
    """What was read and what was dropped."""

    utterances: int = 0
    skipped: list[str] = field(default_factory=list)
    audio_frames: int = 0
    visual_frames: int = 0
    nan_visual_frames: int = 0

    def summary(self) -> str:
        text = (
            f"{self.utterances} utterances, {self.audio_frames} audio frames, "
            f"{self.visual_frames} visual frames ({self.nan_visual_frames} NaN frames dropped)"
        )
        if self.skipped:
            text += f"; skipped {len(self.skipped)}: " + "; ".join(self.skipped[:5])
        return text


@dataclass(frozen=True)
class Corpus:
    """A read corpus. ``kind`` is "landmarks" or "features"."""

    root: Path
    kind: str
    utterances: tuple[Utterance, ...]
    feature_names: tuple[str, ...]
    report: CorpusReport


def _read_align(path: Path, times: np.ndarray) -> np.ndarray | None:
    if not path.is_file():
        return None
    silent = np.zeros(len(times), dtype=bool)
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) >= 3 and parts[2] == "sil":
            start, end = float(parts[0]), float(parts[1])
            silent |= (times >= start / ALIGN_UNITS_PER_SECOND) & (times < end / ALIGN_UNITS_PER_SECOND)
    return silent


_ZIP_MAGICS = (b"PK\x03\x04", b"PK\x05\x06")


def _read_visual(npz_path: Path) -> tuple[str, np.ndarray, float, tuple[str, ...]]:
    # numpy falls back to unpickling anything that is neither npz nor npy; check the bytes first
    # so a damaged file is reported as damaged rather than as "pickled data".
    try:
        with npz_path.open("rb") as fh:
            magic = fh.read(4)
    except OSError as exc:
        raise CorpusError(f"{npz_path}: cannot read it ({exc.strerror or exc})") from exc
    if magic not in _ZIP_MAGICS:
        raise CorpusError(
            f"{npz_path}: not an npz archive ({'empty' if not magic else 'damaged or another format'}); "
            "write it with numpy.savez"
        )
    try:
        with np.load(npz_path, allow_pickle=False) as data:
            keys = set(data.files)
            if "fps" not in keys:
                raise CorpusError(f"{npz_path}: no 'fps' entry; add the visual frame rate")
            fps = float(np.asarray(data["fps"]).reshape(-1)[0])
            names: tuple[str, ...] = ()
            if "landmarks" in keys:
                kind, track = "landmarks", np.asarray(data["landmarks"], dtype=np.float64)
                if track.ndim != 3 or track.shape[1:] != (68, 2):
                    raise CorpusError(f"{npz_path}: 'landmarks' must be (T, 68, 2), got {track.shape}")
            elif "features" in keys:
                kind, track = "features", np.asarray(data["features"], dtype=np.float64)
                if track.ndim != 2 or track.shape[1] < 1:
                    raise CorpusError(f"{npz_path}: 'features' must be (T, D), got {track.shape}")
                if "names" in keys:
                    names = tuple(str(n) for n in data["names"])
                    if len(names) != track.shape[1]:
                        raise CorpusError(
                            f"{npz_path}: {len(names)} names for {track.shape[1]} feature columns"
                        )
            else:
                raise CorpusError(f"{npz_path}: needs a 'landmarks' (T, 68, 2) or 'features' (T, D) array")
    except CorpusError:
        raise
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise CorpusError(
                f"{npz_path}: holds pickled Python objects, which are never loaded; "
                "store plain numeric arrays"
            ) from exc
        raise CorpusError(f"{npz_path}: not a readable npz file ({exc})") from exc
    except Exception as exc:
        raise CorpusError(f"{npz_path}: not a readable npz file ({exc})") from exc
    if not (np.isfinite(fps) and fps > 0):
        raise CorpusError(f"{npz_path}: fps must be positive, got {fps}")
    return kind, track, fps, names


def list_utterances(root: Path) -> list[tuple[Path, Path]]:
    """Pairs (wav, npz) of a corpus folder; a file without its partner is a ``CorpusError``."""
    if not root.is_dir():
        raise CorpusError(f"{root}: no such corpus folder")
    wavs = {p.stem: p for p in root.glob("*.wav")}
    npzs = {p.stem: p for p in root.glob("*.npz")}
    if not wavs and not npzs:
        raise CorpusError(f"{root}: the corpus is empty; it needs <utt>.wav files with <utt>.npz beside each")
    for stem in sorted(set(wavs) ^ set(npzs)):
        have, missing = (wavs[stem], ".npz") if stem in wavs else (npzs[stem], ".wav")
        raise CorpusError(f"{have}: its partner {stem}{missing} is missing; add it or remove this file")
    return [(wavs[s], npzs[s]) for s in sorted(wavs)]


def read_corpus(
    root: str | Path,
    *,
    feature_config: FeatureConfig | None = None,
    names: list[str] | None = None,
    progress: Progress | None = None,
    augment_copies: int = 0,
    random_state: int = 0,
    alignments: bool = True,
    speaker: str | None = None,
) -> Corpus:
    """Read a corpus folder: audio to MFCCs, the visual track, and silence marks.

    Parameters
    ----------
    root : folder of ``<utt>.wav`` + ``<utt>.npz``
    names : only these utterance names (e.g. a cross-validation fold), in this order
    progress : called as progress(done, total)
    augment_copies : after each utterance, this many multi-condition copies
        (``core.augment.augment``), each with its own random voice and channel and the
        utterance's own visual track; the draws depend only on ``random_state``, the
        utterance's name and the copy's number, so a second read gives the same copies
    alignments : read ``<utt>.align`` silence marks where they exist; False ignores them and
        marks silence by the energy detector (``core.vad.silent_frames``), as for a corpus that
        has none
    speaker : whose corpus it is (default ``corpus_speaker(root)``): a corpus is one speaker's
    """
    if augment_copies < 0:
        raise CorpusError(f"augment_copies must be 0 or more, got {augment_copies}")
    root = Path(root)
    cfg = feature_config or FeatureConfig()
    pairs = list_utterances(root)
    if names is not None:
        by_name = {w.stem: (w, n) for w, n in pairs}
        missing = [n for n in names if n not in by_name]
        if missing:
            raise CorpusError(f"{root}: no utterance named {missing[0]}")
        pairs = [by_name[n] for n in names]
    extractor = MFCCExtractor(cfg)
    talkers: list[np.ndarray] = []
    report = CorpusReport()
    utterances: list[Utterance] = []
    kind: str | None = None
    feature_names: tuple[str, ...] = ()
    for i, (wav, npz) in enumerate(pairs):
        this_kind, track, fps, these_names = _read_visual(npz)
        if kind is None:
            kind, feature_names = this_kind, these_names
            dim = track.shape[1:]
        elif this_kind != kind or track.shape[1:] != dim:
            raise CorpusError(
                f"{npz}: holds {this_kind} {track.shape[1:]}, but the corpus so far holds {kind} {dim}"
            )
        try:
            audio = load_audio(wav, cfg.sample_rate)
        except AudioFileError as exc:
            raise CorpusError(str(exc)) from exc
        mfcc = extractor(audio.samples)
        valid = np.all(np.isfinite(track.reshape(len(track), -1)), axis=1)
        report.visual_frames += int(len(track))
        report.nan_visual_frames += int((~valid).sum())
        audio_seconds, visual_seconds = audio.seconds, len(track) / fps
        if abs(audio_seconds - visual_seconds) > MAX_DURATION_MISMATCH * audio_seconds + 0.2:
            raise CorpusError(
                f"{npz}: the visual track lasts {visual_seconds:.2f} s but {wav.name} lasts "
                f"{audio_seconds:.2f} s; check the fps or the pairing"
            )
        if not valid.any():
            report.skipped.append(f"{npz.name}: every visual frame is NaN")
            continue
        times = mfcc_frame_times(len(mfcc), cfg)
        silent = _read_align(wav.with_suffix(".align"), times) if alignments else None
        if silent is None:
            silent = silent_frames(mfcc, n_mels=cfg.n_mels, frame_rate=cfg.sample_rate / cfg.hop_length)
        recorded = Utterance(
            name=wav.stem,
            audio_path=wav,
            mfcc=mfcc,
            visual=track,
            valid=valid,
            fps=fps,
            silent=silent,
            speaker=speaker or corpus_speaker(root),
        )
        utterances.append(recorded)
        report.audio_frames += int(len(mfcc))
        for k in range(augment_copies):
            rng = np.random.default_rng([random_state, zlib.crc32(wav.stem.encode()), k])
            altered = augment(audio.samples, sample_rate=cfg.sample_rate, rng=rng, talkers=talkers)
            utterances.append(
                dataclasses.replace(recorded, mfcc=extractor(altered), condition=f"augmented {k + 1}")
            )
        if augment_copies:
            # The pool of other speech for the next utterances' copies: the last few read.
            talkers = [*talkers[-(AUGMENT_TALKERS - 1) :], np.asarray(audio.samples, dtype=np.float64)]
        if progress:
            progress(i + 1, len(pairs))
    report.utterances = sum(1 for u in utterances if not u.condition)
    if not utterances or kind is None:
        raise CorpusError(f"{root}: no usable utterances ({report.summary()})")
    logger.info("read corpus %s: %s", root, report.summary())
    return Corpus(root, kind, tuple(utterances), feature_names, report)
