"""Bad and odd audio through `lipsync convert`: unreadable files are one line and exit 2 and
write nothing; odd but valid content (a 0.3 s clip, a frame or less, 20 s of silence, clipped
noise) converts; every rate, channel layout, sample width and container gives nearly the
animation of the 16 kHz original, with seconds times fps frames."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from bad_input_helpers import Run, clip_speech, listing, track_names, track_weights

from lipsync_studio.cli import main

pytestmark = pytest.mark.usefixtures("bundled_model_read_once")


@pytest.fixture(scope="session")
def speech(grid_utts: Path) -> tuple[np.ndarray, int]:
    """Real speech: 1 s of a GRID utterance (from its first word on), float64 at its own rate."""
    return clip_speech(grid_utts)


def _valid_wav_bytes(tmp: Path, seconds: float = 1.0, sr: int = 16000) -> bytes:
    t = np.arange(int(seconds * sr)) / sr
    sf.write(tmp / "_valid.wav", 0.3 * np.sin(2 * np.pi * 220 * t), sr, subtype="PCM_16")
    data = (tmp / "_valid.wav").read_bytes()
    (tmp / "_valid.wav").unlink()
    return data


def _float_wav(values: np.ndarray, subtype: str) -> Callable[[Path], Path]:
    def make(path: Path) -> Path:
        sf.write(path, values, 16000, subtype=subtype)
        return path

    return make


def _bytes(data: Callable[[Path], bytes]) -> Callable[[Path], Path]:
    def make(path: Path) -> Path:
        path.write_bytes(data(path.parent))
        return path

    return make


_SPIKY = np.sin(np.arange(16000) / 7.0) * 0.2

BAD_AUDIO: dict[str, tuple[str, Callable[[Path], Path], str]] = {
    "empty": ("clip.wav", _bytes(lambda d: b""), "empty"),
    "text named .wav": (
        "clip.wav",
        _bytes(lambda d: b"this is a shopping list, not a recording\n" * 40),
        "not a readable audio file",
    ),
    "random bytes .wav": (
        "clip.wav",
        _bytes(lambda d: np.random.default_rng(1).bytes(20000)),
        "not a readable audio file",
    ),
    "random bytes .flac": (
        "clip.flac",
        _bytes(lambda d: np.random.default_rng(2).bytes(20000)),
        "not a readable audio file",
    ),
    "random bytes .ogg": (
        "clip.ogg",
        _bytes(lambda d: np.random.default_rng(3).bytes(20000)),
        "not a readable audio file",
    ),
    "random bytes .mp3": (
        "clip.mp3",
        _bytes(lambda d: np.random.default_rng(4).bytes(20000)),
        "not a readable audio file",
    ),
    "truncated inside the header": ("clip.wav", _bytes(lambda d: _valid_wav_bytes(d)[:30]), "clip.wav"),
    "RIFF header, no fmt chunk": ("clip.wav", _bytes(lambda d: b"RIFF\x24\x00\x00\x00WAVE"), "clip.wav"),
    "zero samples": ("clip.wav", _float_wav(np.zeros(0), "PCM_16"), "no samples"),
    "NaN in float32": (
        "clip.wav",
        _float_wav(np.where(np.arange(16000) == 8000, np.nan, _SPIKY), "FLOAT"),
        "NaN",
    ),
    "+inf in float32": (
        "clip.wav",
        _float_wav(np.where(np.arange(16000) == 10, np.inf, _SPIKY), "FLOAT"),
        "NaN or infinite",
    ),
    "-inf in float64": (
        "clip.wav",
        _float_wav(np.where(np.arange(16000) == 15999, -np.inf, _SPIKY), "DOUBLE"),
        "NaN or infinite",
    ),
    "all NaN float64": ("clip.wav", _float_wav(np.full(16000, np.nan), "DOUBLE"), "NaN"),
}


@pytest.mark.parametrize("case", list(BAD_AUDIO))
def test_unreadable_audio_is_one_line_and_writes_nothing(
    case: str, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    name, make, fragment = BAD_AUDIO[case]
    audio = make(tmp_path / name)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    line = cli("convert", audio, "-o", out_dir / "w.json", "--csv", out_dir / "w.csv").error_line("convert")
    assert fragment.lower() in line.lower()
    assert name in line, "the message names the file"
    assert listing(out_dir) == set()


def test_missing_audio_and_a_folder_named_like_audio(tmp_path: Path, cli: Callable[..., Run]) -> None:
    line = cli("convert", tmp_path / "nowhere.wav", "-o", tmp_path / "w.json").error_line("convert")
    assert "nowhere.wav" in line and "no such audio file" in line
    (tmp_path / "dir.wav").mkdir()
    line = cli("convert", tmp_path / "dir.wav", "-o", tmp_path / "w.json").error_line("convert")
    assert "dir.wav" in line
    assert not (tmp_path / "w.json").exists()


def test_rate_below_8_khz_is_refused(tmp_path: Path, cli: Callable[..., Run]) -> None:
    sf.write(tmp_path / "low.wav", np.zeros(4000), 4000, subtype="PCM_16")
    line = cli("convert", tmp_path / "low.wav", "-o", tmp_path / "w.json").error_line("convert")
    assert "4000 Hz" in line and "low.wav" in line
    assert not (tmp_path / "w.json").exists()


def test_wav_truncated_in_its_data_converts_what_is_there(tmp_path: Path, cli: Callable[..., Run]) -> None:
    """A WAV cut mid-data (a copy that stopped) holds a readable prefix: libsndfile reads the
    frames present, so the track covers exactly those (0.5 s of 1 s here)."""
    data = _valid_wav_bytes(tmp_path, seconds=1.0)
    header = 44
    kept = header + 2 * 8000
    (tmp_path / "cut.wav").write_bytes(data[:kept])
    run = cli("convert", tmp_path / "cut.wav", "-o", tmp_path / "w.json")
    assert run.code == 0, run.err
    weights = track_weights(tmp_path / "w.json")
    assert weights.shape[0] == 50
    assert np.all(np.isfinite(weights))


def test_truncated_flac_is_read_up_to_the_cut_or_refused(
    tmp_path: Path, speech: tuple[np.ndarray, int], cli: Callable[..., Run]
) -> None:
    y, sr = speech
    sf.write(tmp_path / "full.flac", y, sr, subtype="PCM_16")
    data = (tmp_path / "full.flac").read_bytes()
    (tmp_path / "cut.flac").write_bytes(data[: len(data) // 2])
    run = cli("convert", tmp_path / "cut.flac", "-o", tmp_path / "w.json")
    if run.code == 0:
        n = track_weights(tmp_path / "w.json").shape[0]
        assert 0 < n <= round(len(y) / sr * 100)
    else:
        assert "cut.flac" in run.error_line("convert")
        assert not (tmp_path / "w.json").exists()


# ---------------------------------------------------------------------------------------------
# audio: odd but valid content
# ---------------------------------------------------------------------------------------------

SHORT_FRAMES = {24.0: 7, 30.0: 9, 50.0: 15, 60.0: 18, 100.0: 30}
"""round(0.3 s * fps), worked out by hand (25 fps would be the tie 7.5)."""


@pytest.mark.parametrize("fps", list(SHORT_FRAMES))
def test_a_0_3_s_clip_converts_at_every_rate(
    fps: float, short_wav: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    out = tmp_path / "w.json"
    run = cli("convert", short_wav, "-o", out, "--fps", fps, "--csv", tmp_path / "w.csv")
    assert run.code == 0, run.err
    w = track_weights(out)
    assert w.shape == (SHORT_FRAMES[fps], 39)
    assert np.all(np.isfinite(w)) and w.min() >= 0.0 and w.max() <= 1.0
    rows = (tmp_path / "w.csv").read_text().strip().splitlines()
    assert len(rows) == SHORT_FRAMES[fps] + 1


@pytest.mark.parametrize("samples", [1, 100, 159, 160, 320])
def test_clips_of_a_frame_or_less_rest_at_neutral(
    samples: int, tmp_path: Path, speech: tuple[np.ndarray, int], cli: Callable[..., Run]
) -> None:
    y, sr = speech
    sf.write(tmp_path / "tiny.wav", y[8000 : 8000 + samples], sr, subtype="PCM_16")
    run = cli("convert", tmp_path / "tiny.wav", "-o", tmp_path / "w.json")
    assert run.code == 0, run.err
    w = track_weights(tmp_path / "w.json")
    assert w.shape == (max(round(samples / sr * 100), 1), 39)
    assert np.all(np.isfinite(w)) and w.min() >= 0.0 and w.max() <= 1.0


def test_20_s_of_digital_silence_rests_at_neutral(tmp_path: Path, cli: Callable[..., Run]) -> None:
    sf.write(tmp_path / "silence.wav", np.zeros(20 * 16000), 16000, subtype="PCM_16")
    run = cli("convert", tmp_path / "silence.wav", "-o", tmp_path / "w.json", "--fps", 30)
    assert run.code == 0, run.err
    w = track_weights(tmp_path / "w.json")
    names = track_names(tmp_path / "w.json")
    assert w.shape == (600, 39)
    jaw = w[:, names.index("jawOpen")]
    assert jaw.max() < 0.02, f"jawOpen reaches {jaw.max():.3f} in silence"
    assert np.abs(w).max() < 0.05, f"a channel reaches {np.abs(w).max():.3f} in silence"
    assert np.ptp(w, axis=0).max() < 0.01, "the face moves during silence"


@pytest.mark.parametrize("subtype", ["PCM_16", "FLOAT"])
def test_clipped_full_scale_noise_gives_weights_in_range(
    subtype: str, tmp_path: Path, rng: np.random.Generator, cli: Callable[..., Run]
) -> None:
    noise = np.clip(4.0 * rng.standard_normal(2 * 16000), -1.0, 1.0)
    assert np.mean(np.abs(noise) == 1.0) > 0.5, "most samples sit at full scale"
    sf.write(tmp_path / "noise.wav", noise, 16000, subtype=subtype)
    run = cli("convert", tmp_path / "noise.wav", "-o", tmp_path / "w.json", "--method", "proposed")
    assert run.code == 0, run.err
    w = track_weights(tmp_path / "w.json")
    assert w.shape == (200, 39)
    assert np.all(np.isfinite(w)) and w.min() >= 0.0 and w.max() <= 1.0


# ---------------------------------------------------------------------------------------------
# audio: rates, channels, sample formats and containers
# ---------------------------------------------------------------------------------------------

# (container, subtype, rate, channels); subtype "mp3" means encoded by ffmpeg's libmp3lame.
FORMATS: list[tuple[str, str, int, int]] = [
    *[("wav", "PCM_16", rate, 1) for rate in (8000, 11025, 22050, 44100, 48000, 96000)],
    ("wav", "PCM_16", 48000, 2),
    ("wav", "PCM_16", 48000, 6),
    *[("wav", st, 16000, 1) for st in ("PCM_U8", "PCM_24", "PCM_32", "FLOAT", "DOUBLE")],
    ("wav", "PCM_24", 44100, 2),
    ("wav", "FLOAT", 96000, 6),
    ("wav", "PCM_U8", 11025, 2),
    ("wav", "PCM_32", 22050, 6),
    ("flac", "PCM_S8", 8000, 1),
    ("flac", "PCM_16", 44100, 2),
    ("flac", "PCM_24", 96000, 6),
    ("flac", "PCM_16", 11025, 1),
    ("ogg", "VORBIS", 44100, 1),
    ("ogg", "VORBIS", 48000, 2),
    ("ogg", "VORBIS", 22050, 6),
    ("ogg", "OPUS", 48000, 1),
    ("mp3", "mp3", 44100, 1),
    ("mp3", "mp3", 48000, 2),
    ("mp3", "mp3", 22050, 2),
    ("mp3", "mp3", 8000, 1),
]


def _resampled(speech: tuple[np.ndarray, int], rate: int) -> np.ndarray:
    import soxr

    y, sr = speech
    return np.asarray(soxr.resample(y, sr, rate, quality="VHQ")) if rate != sr else y


def _encode(path: Path, y: np.ndarray, rate: int, subtype: str) -> None:
    if subtype != "mp3":
        sf.write(path, y, rate, subtype=subtype)
        return
    import imageio_ffmpeg

    wav = path.with_suffix(".src.wav")
    sf.write(wav, y, rate, subtype="FLOAT")
    subprocess.run(
        [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-i", str(wav),
         "-c:a", "libmp3lame", "-b:a", "128k", str(path)],
        check=True,
    )  # fmt: skip
    wav.unlink()


def _tolerance(subtype: str, rate: int) -> tuple[float, float]:
    """Bounds on (mean |w - w_ref|, jawOpen correlation) against the 16 kHz 16-bit original.

    Measured on this clip (mean |dw|, corr): full-band lossless 0.0014-0.0015, 0.999; Vorbis,
    Opus and MP3 at >= 22 kHz 0.0021-0.0030, >= 0.994; 8 and 11 kHz, which lose the mel bands
    above 4 or 5.5 kHz, 0.015-0.022, >= 0.899; 8-bit (48 dB SNR swamps the pauses) 0.019-0.034,
    >= 0.711 with the paper's front end; with the running-CMVN front end jawOpen correlation
    0.47-0.62 for a model trained without 8-bit copies, and 0.64-0.73 for the bundled model, whose
    training copies include 8-12 bit PCM (at a 1e-10 power floor, pauses quantised to exact zeros
    and single steps make the frame level jump by tens of dB). A
    mixdown that summed the channels instead of averaging them gives 0.0071-0.0180
    at full band, outside these bounds.
    """
    if subtype in ("PCM_U8", "PCM_S8"):
        return 0.05, 0.55
    if rate < 16000:
        return 0.03, 0.85
    if subtype in ("VORBIS", "OPUS", "mp3"):
        return 0.006, 0.98
    return 0.004, 0.99


@pytest.fixture(scope="session")
def reference_weights(speech: tuple[np.ndarray, int], tmp_path_factory: pytest.TempPathFactory) -> np.ndarray:
    """Weights of the 16 kHz mono 16-bit original, converted through the CLI."""
    y, sr = speech
    folder = tmp_path_factory.mktemp("reference")
    sf.write(folder / "ref.wav", y, sr, subtype="PCM_16")
    assert main(["convert", str(folder / "ref.wav"), "-o", str(folder / "ref.json")]) == 0
    return track_weights(folder / "ref.json")


@pytest.mark.parametrize(("container", "subtype", "rate", "channels"), FORMATS)
def test_every_rate_layout_width_and_container_converts(
    container: str,
    subtype: str,
    rate: int,
    channels: int,
    speech: tuple[np.ndarray, int],
    reference_weights: np.ndarray,
    tmp_path: Path,
    cli: Callable[..., Run],
) -> None:
    y = _resampled(speech, rate)
    # Channels carry the speech at different gains (their mean is the speech at 0.9), so a
    # mixdown that dropped or summed channels would change the level the model hears.
    gains = np.linspace(1.1, 0.7, channels) if channels > 1 else np.array([0.9])
    gains *= 0.9 / gains.mean()
    data = (y[:, None] * gains[None, :]) if channels > 1 else y * 0.9
    path = tmp_path / f"clip.{container}"
    _encode(path, data, rate, subtype)
    out = tmp_path / "w.json"
    run = cli("convert", path, "-o", out)
    assert run.code == 0, run.err
    doc = json.loads(out.read_text())
    assert doc["audio"]["sample_rate"] == rate
    seconds = len(y) / rate
    w = track_weights(out)
    assert w.shape == (round(seconds * 100), 39)
    assert np.all(np.isfinite(w)) and w.min() >= 0.0 and w.max() <= 1.0
    # The same speech through any container gives nearly the same animation as the original.
    max_mean_abs, min_jaw_corr = _tolerance(subtype, rate)
    mean_abs = float(np.abs(w - reference_weights).mean())
    assert mean_abs < max_mean_abs, f"mean |w - reference| = {mean_abs:.4f}"
    jaw = np.corrcoef(w[:, 0], reference_weights[:, 0])[0, 1]
    assert jaw > min_jaw_corr, f"jawOpen correlation {jaw:.3f}"


@pytest.mark.parametrize("fps", [24.0, 25.0, 30.0, 50.0, 60.0, 100.0])
def test_frame_count_is_seconds_times_fps(
    fps: float, speech: tuple[np.ndarray, int], tmp_path: Path, cli: Callable[..., Run]
) -> None:
    y, sr = speech
    n = 11_377  # 0.711 s: not a whole number of frames at any rate
    sf.write(tmp_path / "c.wav", y[:n], sr, subtype="PCM_16")
    run = cli("convert", tmp_path / "c.wav", "-o", tmp_path / "w.json", "--fps", fps)
    assert run.code == 0, run.err
    expected = {24.0: 17, 25.0: 18, 30.0: 21, 50.0: 36, 60.0: 43, 100.0: 71}[fps]
    assert track_weights(tmp_path / "w.json").shape[0] == expected
