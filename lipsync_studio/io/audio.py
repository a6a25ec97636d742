"""Reading audio files: WAV, FLAC and OGG through soundfile, MP3 through librosa.

Whatever the rate, channel count or sample width, the result is mono float32 at the requested
rate (16 kHz by default), resampled with soxr (librosa's default high-quality resampler).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lipsync_studio.errors import AudioFileError

logger = logging.getLogger(__name__)

MIN_SAMPLE_RATE = 8000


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


def load_audio(path: str | Path, sample_rate: int = 16000) -> Audio:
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
    readers = [_read_librosa] if path.suffix.lower() == ".mp3" else [_read_soundfile, _read_librosa]
    data: np.ndarray | None = None
    rate = 0
    errors: list[str] = []
    for reader in readers:
        try:
            data, rate = reader(path)
            break
        except Exception as exc:  # each reader has its own error types; the last one is reported
            errors.append(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    if data is None:
        raise AudioFileError(f"{path}: not a readable audio file ({errors[0]}); use WAV, FLAC, OGG or MP3")
    if data.shape[0] == 0:
        raise AudioFileError(f"{path}: the file holds no samples")
    if rate < MIN_SAMPLE_RATE:
        raise AudioFileError(f"{path}: sample rate {rate} Hz is below {MIN_SAMPLE_RATE} Hz")
    if not np.all(np.isfinite(data)):
        raise AudioFileError(f"{path}: the file holds NaN or infinite samples; re-export it")
    mono = to_mono(data)
    samples = resample(mono, rate, sample_rate)
    logger.info("read %s: %d Hz, %d channels, %.2f s", path, rate, data.shape[1], len(mono) / rate)
    return Audio(samples, sample_rate, rate, int(data.shape[1]), str(path))
