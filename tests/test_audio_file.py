"""Audio files cut short: read as far as they go, with one warning naming the seconds promised and found."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from lipsync_studio.config import SAMPLE_RATE, FeatureConfig
from lipsync_studio.io.audio import iter_audio_blocks, load_audio, wav_promised_frames

WRITTEN_SECONDS = 2.0
KEPT_SECONDS = 0.75

# (container, subtype, endian, channels, rate): plain PCM, float, stereo at 44.1 kHz (so resampled),
# big-endian RIFX, and RF64 (whose data size lives in its ds64 chunk).
FORMATS = {
    "pcm16 mono": ("WAV", "PCM_16", "FILE", 1, 16000),
    "float stereo 44.1k": ("WAV", "FLOAT", "FILE", 2, 44100),
    "rifx pcm24": ("WAV", "PCM_24", "BIG", 1, 22050),
    "rf64 pcm16": ("RF64", "PCM_16", "FILE", 1, 16000),
}


def _write_cut_wav(path: Path, rng: np.random.Generator, fmt: str) -> Path:
    """A WAV of WRITTEN_SECONDS whose bytes stop after KEPT_SECONDS of whole frames."""
    container, subtype, endian, channels, rate = FORMATS[fmt]
    y = 0.1 * rng.standard_normal((int(WRITTEN_SECONDS * rate), channels))
    full = path.with_name("full_" + path.name)
    sf.write(full, y, rate, format=container, subtype=subtype, endian=endian)
    data = full.read_bytes()
    data_start = data.index(b"data") + 8
    frame_bytes = channels * {"PCM_16": 2, "PCM_24": 3, "FLOAT": 4}[subtype]
    path.write_bytes(data[: data_start + int(KEPT_SECONDS * rate) * frame_bytes])
    return path


def _cut_warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [
        r.getMessage() for r in caplog.records if r.levelno == logging.WARNING and "premature" in r.message
    ]


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_header_size_is_read_from_the_chunks(fmt: str, tmp_path: Path, rng: np.random.Generator) -> None:
    _, _, _, _, rate = FORMATS[fmt]
    cut = _write_cut_wav(tmp_path / "cut.wav", rng, fmt)
    assert wav_promised_frames(tmp_path / "full_cut.wav") == int(WRITTEN_SECONDS * rate)
    assert wav_promised_frames(cut) == int(WRITTEN_SECONDS * rate)
    assert sf.info(str(cut)).frames == int(KEPT_SECONDS * rate)  # libsndfile counts what is there


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_a_cut_wav_is_read_up_to_the_cut_with_one_warning(
    fmt: str, tmp_path: Path, rng: np.random.Generator, caplog: pytest.LogCaptureFixture
) -> None:
    cut = _write_cut_wav(tmp_path / "cut.wav", rng, fmt)
    expected = f"{cut}: premature end of file: its header promises 2.00 s of audio but the file holds 0.75 s"
    with caplog.at_level(logging.WARNING, logger="lipsync_studio.io.audio"):
        audio = load_audio(cut)
    assert audio.seconds == pytest.approx(KEPT_SECONDS, abs=1e-9)
    [message] = _cut_warnings(caplog)
    assert message.startswith(expected)

    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="lipsync_studio.io.audio"):
        info, blocks = iter_audio_blocks(cut, block_seconds=0.3)
        n = sum(len(b) for b in blocks)
    assert info.source_frames == int(KEPT_SECONDS * info.source_rate)
    assert n == pytest.approx(KEPT_SECONDS * SAMPLE_RATE, abs=1)
    [message] = _cut_warnings(caplog)
    assert message.startswith(expected)


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_a_complete_file_gives_no_warning(
    fmt: str, tmp_path: Path, rng: np.random.Generator, caplog: pytest.LogCaptureFixture
) -> None:
    _write_cut_wav(tmp_path / "cut.wav", rng, fmt)
    full = tmp_path / "full_cut.wav"
    with caplog.at_level(logging.WARNING, logger="lipsync_studio.io.audio"):
        assert load_audio(full).seconds == pytest.approx(WRITTEN_SECONDS, abs=1e-9)
        _, blocks = iter_audio_blocks(full)
        list(blocks)
    assert _cut_warnings(caplog) == []


def test_a_header_that_leaves_the_length_open_promises_nothing(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    """Streaming writers leave a data size of 0 or 0xFFFFFFFF until they finish: no promise, no warning."""
    full = _write_cut_wav(tmp_path / "cut.wav", rng, "pcm16 mono").with_name("full_cut.wav")
    data = bytearray(full.read_bytes())
    size_at = data.index(b"data") + 4
    for open_size in (b"\x00\x00\x00\x00", b"\xff\xff\xff\xff"):
        data[size_at : size_at + 4] = open_size
        (tmp_path / "open.wav").write_bytes(bytes(data))
        assert wav_promised_frames(tmp_path / "open.wav") is None
    assert wav_promised_frames(tmp_path / "missing.wav") is None
    (tmp_path / "stub.wav").write_bytes(full.read_bytes()[:30])
    assert wav_promised_frames(tmp_path / "stub.wav") is None


def test_lipsync_convert_prints_the_warning_and_converts_what_is_there(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    cut = _write_cut_wav(tmp_path / "truncated.wav", rng, "pcm16 mono")
    out = tmp_path / "out.json"
    proc = subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", "convert", str(cut), "-o", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = [ln for ln in proc.stderr.splitlines() if "premature end of file" in ln]
    assert len(lines) == 1, proc.stderr
    assert "promises 2.00 s of audio but the file holds 0.75 s" in lines[0]
    assert str(cut) in lines[0]
    weights = np.asarray(json.loads(out.read_text())["weights"])
    assert weights.shape[0] == round(KEPT_SECONDS * 100)  # the default 100 fps track
    assert np.all(np.isfinite(weights))


def test_one_rate_for_files_devices_and_features() -> None:
    from lipsync_studio.io import audio_device

    assert FeatureConfig().sample_rate == audio_device.SAMPLE_RATE == SAMPLE_RATE == 16000
