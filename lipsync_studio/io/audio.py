"""Reading audio files: WAV, FLAC and OGG through soundfile, MP3 through librosa.

Whatever the rate, channel count or sample width, the result is mono float32 at the requested
rate (``config.SAMPLE_RATE``, 16 kHz, by default), resampled with soxr (librosa's default
high-quality resampler). A WAV holding less audio than its header promises is read as far as it
goes, with a warning.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lipsync_studio.config import SAMPLE_RATE
from lipsync_studio.errors import AudioFileError

logger = logging.getLogger(__name__)

MIN_SAMPLE_RATE = 8000

_UNKNOWN_DATA_SIZES = (0, 0xFFFFFFFF)
"""data-chunk sizes that streaming writers leave when the length was not known yet; readers
then take the data to the end of the file, so such a header promises nothing."""


@dataclass(frozen=True)
class Audio:
    """Mono audio.

    Attributes
    ----------
    samples : np.ndarray [shape=(n,), float32]
    sample_rate : int, of ``samples``
    source_rate : int, of the file as read
    source_channels : int
    path : str
    """

    samples: np.ndarray
    sample_rate: int
    source_rate: int
    source_channels: int
    path: str

    @property
    def seconds(self) -> float:
        return len(self.samples) / self.sample_rate


def _read_soundfile(path: Path) -> tuple[np.ndarray, int]:
    import soundfile as sf

    data, rate = sf.read(str(path), dtype="float32", always_2d=True)
    return data, int(rate)


def _read_librosa(path: Path) -> tuple[np.ndarray, int]:
    import warnings

    import librosa

    with warnings.catch_warnings():
        # librosa warns as it falls back to audioread for MP3; the result is what matters.
        warnings.simplefilter("ignore")
        data, rate = librosa.load(str(path), sr=None, mono=False)
    data = np.atleast_2d(data).T.astype(np.float32)
    return data, int(rate)


def to_mono(data: np.ndarray) -> np.ndarray:
    """Average channels: [shape=(n, channels)] -> [shape=(n,)]."""
    return data.mean(axis=1) if data.shape[1] > 1 else data[:, 0]


def resample(y: np.ndarray, source_rate: int, target_rate: int) -> np.ndarray:
    """Band-limited resampling (soxr, very high quality) of a mono signal."""
    if source_rate == target_rate:
        return y.astype(np.float32, copy=False)
    import soxr

    return np.asarray(soxr.resample(y, source_rate, target_rate, quality="VHQ"), dtype=np.float32)


_MAGIC = (b"RIFF", b"RIFX", b"RF64", b"BW64", b"riff", b"fLaC", b"OggS", b"FORM", b"caff", b"ID3")


def looks_like_audio(head: bytes, suffix: str = "") -> bool:
    """Whether a file's first bytes start a container we can read (WAV/W64/RF64, FLAC, OGG,
    AIFF, CAF, MP3 with an ID3 tag, or, for a file named .mp3, a bare MPEG frame sync).
    Checked before decoding, because a decoder handed arbitrary bytes may print its
    complaints on the terminal."""
    if head.startswith(_MAGIC):
        return True
    is_mpeg_sync = len(head) >= 2 and head[0] == 0xFF and (head[1] & 0xE0) == 0xE0
    return is_mpeg_sync and suffix.lower() in (".mp3", ".mp2", ".mpga")


def wav_promised_frames(path: str | Path) -> int | None:
    """Sample frames a WAV file's header promises: its data-chunk size over the frame size.

    Reads the RIFF (or RIFX, RF64, BW64) chunk headers only. None for any other file, a header
    cut short, or a data size left open (``_UNKNOWN_DATA_SIZES``).
    """
    import struct

    try:
        with open(path, "rb") as fh:
            head = fh.read(12)
            if head[:4] not in (b"RIFF", b"RIFX", b"RF64", b"BW64") or head[8:12] != b"WAVE":
                return None
            order = ">" if head[:4] == b"RIFX" else "<"
            frame_bytes, long_data_size = 0, None
            for _ in range(64):  # a real header has a handful of chunks before its data
                chunk = fh.read(8)
                if len(chunk) < 8:
                    return None
                name, size = chunk[:4], struct.unpack(order + "I", chunk[4:])[0]
                body_start = fh.tell()
                if name == b"ds64":  # RF64 / BW64 keep the 64-bit data size here
                    long_data_size = struct.unpack("<Q", fh.read(16)[8:16])[0]
                elif name == b"fmt ":
                    frame_bytes = struct.unpack(order + "H", fh.read(14)[12:14])[0]
                elif name == b"data":
                    if size == 0xFFFFFFFF and long_data_size is not None:
                        size = long_data_size
                    if size in _UNKNOWN_DATA_SIZES or frame_bytes == 0:
                        return None
                    return int(size // frame_bytes)
                fh.seek(body_start + size + (size & 1))  # chunks are padded to even sizes
    except (OSError, struct.error):
        return None
    return None


def _warn_if_cut_short(path: Path, promised_frames: int | None, found_frames: int, rate: int) -> None:
    """One warning line, as sox gives, when the file holds less audio than its header promises."""
    if promised_frames is None or found_frames >= promised_frames:
        return
    logger.warning(
        "%s: premature end of file: its header promises %.2f s of audio but the file holds %.2f s; "
        "using what is there",
        path,
        promised_frames / rate,
        found_frames / rate,
    )


def load_audio(path: str | Path, sample_rate: int = SAMPLE_RATE) -> Audio:
    """Read an audio file as mono float32 at ``sample_rate``.

    Raises
    ------
    AudioFileError
        For a missing, unreadable or empty file, a rate below 8 kHz, or NaN/inf samples.
    """
    path = Path(path)
    if not path.is_file():
        raise AudioFileError(f"{path}: no such audio file")
    if path.stat().st_size == 0:
        raise AudioFileError(f"{path}: the file is empty (0 bytes)")
    with open(path, "rb") as fh:
        if not looks_like_audio(fh.read(4), path.suffix):
            raise AudioFileError(
                f"{path}: not a readable audio file (its first bytes are not WAV, FLAC, OGG, AIFF "
                "or MP3); use WAV, FLAC, OGG or MP3"
            )
    readers = [_read_librosa] if path.suffix.lower() == ".mp3" else [_read_soundfile, _read_librosa]
    data: np.ndarray | None = None
    rate = 0
    errors: list[str] = []
    for reader in readers:
        try:
            data, rate = reader(path)
            break
        except Exception as exc:  # each reader has its own error types; the first one is reported
            errors.append(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    if data is None:
        raise AudioFileError(f"{path}: not a readable audio file ({errors[0]}); use WAV, FLAC, OGG or MP3")
    if data.shape[0] == 0:
        raise AudioFileError(f"{path}: the file holds no samples")
    if rate < MIN_SAMPLE_RATE:
        raise AudioFileError(f"{path}: sample rate {rate} Hz is below {MIN_SAMPLE_RATE} Hz")
    if not np.all(np.isfinite(data)):
        raise AudioFileError(f"{path}: the file holds NaN or infinite samples; re-export it")
    _warn_if_cut_short(path, wav_promised_frames(path), int(data.shape[0]), rate)
    mono = to_mono(data)
    samples = resample(mono, rate, sample_rate)
    logger.info("read %s: %d Hz, %d channels, %.2f s", path, rate, data.shape[1], len(mono) / rate)
    return Audio(samples, sample_rate, rate, int(data.shape[1]), str(path))


@dataclass(frozen=True)
class AudioInfo:
    """What a file holds, without its samples."""

    path: str
    source_rate: int
    source_channels: int
    source_frames: int

    @property
    def seconds(self) -> float:
        return self.source_frames / self.source_rate


def audio_info(path: str | Path) -> AudioInfo | None:
    """Header facts of a file soundfile can read in blocks (WAV, FLAC, OGG), else None."""
    import soundfile as sf

    try:
        with open(path, "rb") as fh:
            if not looks_like_audio(fh.read(4), Path(path).suffix):
                return None
        info = sf.info(str(path))
    except Exception:  # not a soundfile format (MP3, or not audio at all): the caller decides
        return None
    return AudioInfo(str(path), int(info.samplerate), int(info.channels), int(info.frames))


def iter_audio_blocks(
    path: str | Path, sample_rate: int = SAMPLE_RATE, *, block_seconds: float = 10.0
) -> tuple[AudioInfo, Iterator[np.ndarray]]:
    """Read a long file block by block as mono float32 at ``sample_rate``, in bounded memory.

    Resampling uses soxr's streaming resampler, so the blocks join up exactly as one signal.

    Returns
    -------
    info : AudioInfo
    blocks : iterator of np.ndarray [shape=(n,), float32]

    Raises
    ------
    AudioFileError
        If the file cannot be read in blocks, or a block holds NaN or infinite samples.
    """
    import soundfile as sf
    import soxr

    path = Path(path)
    info = audio_info(path)
    if info is None or info.source_frames == 0:
        raise AudioFileError(f"{path}: cannot be read in blocks; use WAV, FLAC or OGG for long files")
    if info.source_rate < MIN_SAMPLE_RATE:
        raise AudioFileError(f"{path}: sample rate {info.source_rate} Hz is below {MIN_SAMPLE_RATE} Hz")
    # libsndfile counts the frames actually present, so the header alone tells a cut file.
    _warn_if_cut_short(path, wav_promised_frames(path), info.source_frames, info.source_rate)

    def blocks() -> Iterator[np.ndarray]:
        block = max(int(block_seconds * info.source_rate), 1)
        stream = None
        if info.source_rate != sample_rate:
            stream = soxr.ResampleStream(info.source_rate, sample_rate, 1, dtype="float32", quality="VHQ")
        with sf.SoundFile(str(path)) as fh:
            while True:
                data = fh.read(block, dtype="float32", always_2d=True)
                last = len(data) < block
                if len(data) and not np.all(np.isfinite(data)):
                    raise AudioFileError(f"{path}: the file holds NaN or infinite samples; re-export it")
                mono = to_mono(data) if len(data) else np.zeros(0, dtype=np.float32)
                out = mono if stream is None else stream.resample_chunk(mono, last=last)
                if len(out):
                    yield np.asarray(out, dtype=np.float32)
                if last:
                    break

    return info, blocks()
