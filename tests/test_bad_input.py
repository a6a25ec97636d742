"""Bad and odd input: each case gives a correct result, or one actionable line and exit 2.

Every bad file is made here, in ``tmp_path``; real speech and real tracks come from the shared
GRID corpus. The CLI runs in-process through ``lipsync_studio.cli.main`` (the same code as
``python -m lipsync_studio.cli``; a few cases also run it as a real process). "No partial output"
is checked by listing the output folder before and after: nothing new, not even a temporary file.
"""

from __future__ import annotations

import errno
import functools
import json
import os
import pickle
import re
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import soundfile as sf

from lipsync_studio.cli import main
from lipsync_studio.config import ConvertConfig, SolverConfig, TrainConfig
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.data.heads import load_head
from lipsync_studio.errors import HeadError, ModelFileError, ParameterError
from lipsync_studio.io.model_file import load_model
from lipsync_studio.pipeline import Pipeline
from lipsync_studio.resources import default_head_path, default_model_path

CLIP_UTT = "bbaf2n"
"""The GRID utterance whose audio the format cases re-encode (3 s of speech, 16 kHz mono)."""

CORPUS_UTTS = ("bbaf2n", "bbaf3s", "bbal6n")

TINY_TRAIN = (
    "--mixtures", "2", "--aux-mixtures", "2", "--history", "1", "--histories", "1",
    "--max-iter", "3", "--em-subsample", "2", "--jobs", "1",
)  # fmt: skip


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


_PROGRESS_BAR = re.compile(r"\d+%\|.*\| *\d+/\d+")
"""A tqdm bar (train and evaluate draw them on stderr while reading the corpus)."""


class Run:
    """Exit code and output of one in-process CLI run."""

    def __init__(self, code: int, out: str, err: str) -> None:
        self.code, self.out, self.err = code, out, err

    def error_line(self, command: str) -> str:
        """The single ``lipsync <command>: error: ...`` message; fails unless exit 2, no traceback.

        A progress bar left open may share the message's line (see
        ``test_the_error_starts_its_own_line``); here only the message itself is checked.
        """
        assert "Traceback" not in self.err, self.err
        assert self.code == 2, f"exit {self.code}, expected 2:\n{self.err}"
        tag = f"lipsync {command}: error: "
        pieces = [p for p in re.split(r"[\r\n]", self.err) if p.strip()]
        lines = [p[p.index(tag) :] for p in pieces if tag in p]
        assert len(lines) == 1, self.err
        others = [p for p in pieces if tag not in p and not _PROGRESS_BAR.search(p)]
        assert not others, f"stderr holds more than the error line:\n{self.err}"
        return lines[0]

    def lines(self) -> list[str]:
        """stderr as a terminal shows it: each carriage return rewrites the line."""
        return [ln.rsplit("\r", 1)[-1] for ln in self.err.splitlines() if ln.rsplit("\r", 1)[-1].strip()]


@pytest.fixture
def cli(capfd: pytest.CaptureFixture[str]) -> Callable[..., Run]:
    """Run the CLI in-process; capfd (not capsys) so that C libraries writing to fd 2 count too."""

    def run(*args: object) -> Run:
        capfd.readouterr()
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse exits on its own after printing its one line
            code = int(exc.code or 0)
        out, err = capfd.readouterr()
        return Run(code, out, err)

    return run


@pytest.fixture(autouse=True, scope="module")
def _bundled_model_read_once() -> Iterator[None]:
    """Read the bundled model once for the module: ~150 conversions would otherwise spend most
    of their time re-reading the same unchanged file. Every other model file, good or bad, still
    goes through the real ``load_model``."""
    import lipsync_studio.io.model_file as model_file

    real = model_file.load_model
    bundled = default_model_path().resolve()
    cache: dict[Path, AudioVisualModel] = {}

    def load(path: str | Path) -> AudioVisualModel:
        if Path(path).resolve() != bundled:
            return real(path)
        if bundled not in cache:
            cache[bundled] = real(path)
        return cache[bundled]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(model_file, "load_model", load)
        yield


def _listing(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


def _frames(track_path: Path) -> np.ndarray:
    doc = json.loads(track_path.read_text())
    return np.asarray(doc["weights"], dtype=np.float64)


def _names(track_path: Path) -> list[str]:
    return list(json.loads(track_path.read_text())["names"])


@pytest.fixture(scope="session")
def speech(grid_utts: Path) -> tuple[np.ndarray, int]:
    """Real speech: 1 s of a GRID utterance (from its first word on), float64 at its own rate."""
    y, sr = sf.read(grid_utts / f"{CLIP_UTT}.wav", dtype="float64")
    return y[int(0.3 * sr) : int(1.3 * sr)], int(sr)


@pytest.fixture
def short_wav(tmp_path: Path, speech: tuple[np.ndarray, int]) -> Path:
    """0.3 s of real speech, 16-bit mono WAV."""
    y, sr = speech
    path = tmp_path / "short.wav"
    sf.write(path, y[int(0.2 * sr) : int(0.5 * sr)], sr, subtype="PCM_16")
    return path


# ---------------------------------------------------------------------------------------------
# audio: unreadable files
# ---------------------------------------------------------------------------------------------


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
    assert _listing(out_dir) == set()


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
    weights = _frames(tmp_path / "w.json")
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
        n = _frames(tmp_path / "w.json").shape[0]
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
    w = _frames(out)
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
    w = _frames(tmp_path / "w.json")
    assert w.shape == (max(round(samples / sr * 100), 1), 39)
    assert np.all(np.isfinite(w)) and w.min() >= 0.0 and w.max() <= 1.0


def test_20_s_of_digital_silence_rests_at_neutral(tmp_path: Path, cli: Callable[..., Run]) -> None:
    sf.write(tmp_path / "silence.wav", np.zeros(20 * 16000), 16000, subtype="PCM_16")
    run = cli("convert", tmp_path / "silence.wav", "-o", tmp_path / "w.json", "--fps", 30)
    assert run.code == 0, run.err
    w = _frames(tmp_path / "w.json")
    names = _names(tmp_path / "w.json")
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
    w = _frames(tmp_path / "w.json")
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
    return _frames(folder / "ref.json")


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
    w = _frames(out)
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
    assert _frames(tmp_path / "w.json").shape[0] == expected


# ---------------------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------------------

BAD_PARAMETERS: list[tuple[list[str], str]] = [
    (["--beta", "-1"], "beta"),
    (["--beta", "-0.001"], "beta"),
    (["--beta", "nan"], "beta"),
    (["--beta", "inf"], "beta"),
    (["--beta", "ten"], "--beta"),
    (["--r", "0"], "r must"),
    (["--r", "-0.2"], "r must"),
    (["--r", "nan"], "r must"),
    (["--r", "inf"], "r must"),
    (["--history", "0"], "history"),
    (["--history", "-3"], "history"),
    (["--history", "2"], "L=2"),
    (["--history", "1.5"], "--history"),
    (["--method", "bogus"], "--method"),
    (["--method", ""], "--method"),
    (["--solver", "magic"], "--solver"),
    (["--max-iter", "0"], "max_iter"),
    (["--fps", "29.97"], "--fps"),
    (["--fps", "0"], "--fps"),
    (["--fps", "-30"], "--fps"),
    (["--fps", "nan"], "--fps"),
    (["--fps", "inf"], "--fps"),
    (["--fps", "1000"], "--fps"),
]


@pytest.mark.parametrize(("args", "fragment"), BAD_PARAMETERS, ids=[" ".join(a) for a, _ in BAD_PARAMETERS])
def test_bad_convert_parameters(
    args: list[str], fragment: str, short_wav: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    line = cli("convert", short_wav, "-o", out_dir / "w.json", *args).error_line("convert")
    assert fragment in line
    assert _listing(out_dir) == set()


@pytest.mark.parametrize(
    ("make", "fragment"),
    [
        (lambda: SolverConfig(beta=-1.0), "beta"),
        (lambda: SolverConfig(beta=float("nan")), "beta"),
        (lambda: SolverConfig(r=0.0), "r must"),
        (lambda: SolverConfig(r=-1.0), "r must"),
        (lambda: SolverConfig(max_iter=0), "max_iter"),
        (lambda: ConvertConfig(method="mmse"), "unknown method"),
        (lambda: ConvertConfig(history=0), "history"),
        (lambda: ConvertConfig(fps=float("nan")), "fps"),
        (lambda: ConvertConfig(fps=0.0), "fps"),
        (lambda: TrainConfig(history=0), "--history"),
        (lambda: TrainConfig(histories=(1, 0)), "history L"),
        (lambda: TrainConfig(methods=("proposed", "bogus")), "unknown method"),
        (lambda: TrainConfig(mixtures=0), "--mixtures"),
    ],
)
def test_configs_refuse_bad_values(make: Callable[[], object], fragment: str) -> None:
    with pytest.raises(ParameterError, match=fragment):
        make()


def test_pipeline_refuses_a_history_it_has_no_gmm_for(short_wav: Path, default_pipeline: Pipeline) -> None:
    with pytest.raises(ParameterError, match="L=4"):
        default_pipeline.convert_file(short_wav, ConvertConfig(history=4))


# ---------------------------------------------------------------------------------------------
# models
# ---------------------------------------------------------------------------------------------


@functools.cache
def _npz_arrays(path: Path) -> dict[str, Any]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _bundled_arrays() -> dict[str, Any]:
    """A fresh dict of the bundled model's arrays (edits replace entries, never write into them)."""
    return dict(_npz_arrays(default_model_path()))


def _with_header(**changes: object) -> Callable[[Path], None]:
    def make(path: Path) -> None:
        arrays = _bundled_arrays()
        header = json.loads(str(arrays["header"]))
        header.update(changes)
        arrays["header"] = np.array(json.dumps(header))
        np.savez(path, **arrays)

    return make


def _with_arrays(edit: Callable[[dict[str, Any]], None]) -> Callable[[Path], None]:
    def make(path: Path) -> None:
        arrays = _bundled_arrays()
        edit(arrays)
        np.savez(path, **arrays)

    return make


def _truncated(fraction: float) -> Callable[[Path], None]:
    def make(path: Path) -> None:
        data = default_model_path().read_bytes()
        path.write_bytes(data[: int(len(data) * fraction)])

    return make


def _nan_means(arrays: dict[str, Any]) -> None:
    key = next(k for k in arrays if k.endswith("/means"))
    arrays[key] = np.full_like(arrays[key], np.nan)


def _wrong_dims(arrays: dict[str, Any]) -> None:
    arrays["x_norm/mean"] = arrays["x_norm/mean"][:-3]
    arrays["x_norm/scale"] = arrays["x_norm/scale"][:-3]


def _drop(key: str) -> Callable[[dict[str, Any]], None]:
    def edit(arrays: dict[str, Any]) -> None:
        del arrays[key]

    return edit


def _zip_of_garbage(path: Path) -> None:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("header.npy", b"\x93NUMPY garbage that is not an array")


BAD_MODELS: dict[str, tuple[Callable[[Path], object], str]] = {
    "random bytes": (lambda p: p.write_bytes(np.random.default_rng(5).bytes(50_000)), "not a model file"),
    "text": (lambda p: p.write_text("model = 'very good'\n" * 100), "not a model file"),
    "empty": (lambda p: p.write_bytes(b""), "m.npz"),
    "a plain .npy array": (lambda p: np.save(open(p, "wb"), np.zeros(4)), "not a model file"),
    "truncated to 50%": (_truncated(0.5), "corrupt or truncated"),
    "truncated to 99%": (_truncated(0.99), "corrupt or truncated"),
    "truncated to 100 bytes": (_truncated(100 / 1e6), "m.npz"),
    "a zip of garbage": (_zip_of_garbage, "m.npz"),
    "version 2": (_with_header(version=2), "version 2 is not supported"),
    "version 0": (_with_header(version=0), "version 0 is not supported"),
    "another format": (_with_header(format="someone-else.model"), "not a Lipsync Studio model"),
    "unknown corpus kind": (_with_header(kind="pointclouds"), "unknown corpus kind"),
    "no header": (_with_arrays(_drop("header")), "no readable header"),
    "missing neutral": (_with_arrays(_drop("neutral")), "incomplete or inconsistent"),
    "NaN GMM means": (_with_arrays(_nan_means), "non-finite"),
    "inconsistent input size": (_with_arrays(_wrong_dims), "m.npz"),
}


@pytest.mark.parametrize("case", list(BAD_MODELS))
def test_bad_model_files(case: str, tmp_path: Path, short_wav: Path, cli: Callable[..., Run]) -> None:
    make, fragment = BAD_MODELS[case]
    model = tmp_path / "m.npz"
    make(model)
    with pytest.raises(ModelFileError, match=fragment):
        load_model(model)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    line = cli("convert", short_wav, "-o", out_dir / "w.json", "--model", model).error_line("convert")
    assert "m.npz" in line and fragment.lower() in line.lower()
    assert _listing(out_dir) == set()


def test_missing_model_and_a_folder_as_model(
    tmp_path: Path, short_wav: Path, cli: Callable[..., Run]
) -> None:
    for model in (tmp_path / "nowhere.npz", tmp_path):
        line = cli("convert", short_wav, "-o", tmp_path / "w.json", "--model", model).error_line("convert")
        assert str(model) in line
    assert not (tmp_path / "w.json").exists()


class _Payload:
    """Unpickling this creates the file named in ``_MARKER``: the proof that code ran."""

    def __reduce__(self) -> tuple[object, tuple[Path]]:
        return (Path.touch, (Path(_MARKER[0]),))


_MARKER: list[str] = []


@pytest.mark.parametrize("where", ["an extra entry", "the header", "a GMM's means"])
def test_a_pickle_payload_is_refused_and_never_runs(
    where: str, tmp_path: Path, short_wav: Path, cli: Callable[..., Run]
) -> None:
    marker = tmp_path / "payload-ran"
    _MARKER[:] = [str(marker)]
    arrays = _bundled_arrays()
    key = {
        "an extra entry": "payload",
        "the header": "header",
        "a GMM's means": next(k for k in arrays if k.endswith("/means")),
    }[where]
    arrays[key] = np.array([_Payload()], dtype=object)
    path = tmp_path / "evil.npz"
    np.savez(path, **arrays)  # object arrays are pickled into the npz
    assert not marker.exists()
    with pytest.raises(ModelFileError, match="pickled"):
        load_model(path)
    line = cli("convert", short_wav, "-o", tmp_path / "w.json", "--model", path).error_line("convert")
    assert "pickled" in line and "evil.npz" in line
    line = cli("evaluate", tmp_path, "--model", path).error_line("evaluate")
    assert "pickled" in line and "evil.npz" in line
    assert not marker.exists(), "loading the model ran code from the file"
    assert not (tmp_path / "w.json").exists()
    # The test can fail: unpickling the stored entry does run it.
    with zipfile.ZipFile(path) as zf, zf.open(f"{key}.npy") as fh:
        np.lib.format.read_array(fh, allow_pickle=True)
    assert marker.exists()
    marker.unlink()
    pickle.loads(pickle.dumps(_Payload()))
    assert marker.exists()


# ---------------------------------------------------------------------------------------------
# corpora, through `lipsync train` and `lipsync evaluate`
# ---------------------------------------------------------------------------------------------


def _copy_corpus(grid_utts: Path, root: Path, names: tuple[str, ...] = CORPUS_UTTS) -> Path:
    root.mkdir(exist_ok=True)
    for n in names:
        for ext in (".wav", ".npz", ".align"):
            shutil.copyfile(grid_utts / f"{n}{ext}", root / f"{n}{ext}")
    return root


def _edit_npz(path: Path, **changes: object) -> None:
    with np.load(path, allow_pickle=False) as z:
        arrays: dict[str, Any] = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            arrays.pop(k, None)
        else:
            arrays[k] = v(arrays[k]) if callable(v) else v
    path.unlink()
    np.savez(path, **arrays)


def _features_npz(path: Path) -> None:
    with np.load(path, allow_pickle=False) as z:
        n = len(z["landmarks"])
    path.unlink()
    np.savez(path, features=np.full((n, 3), 0.5), fps=25.0, names=np.array(["a", "b", "c"]))


def _remove(root: Path, pattern: str) -> None:
    for p in root.glob(pattern):
        p.unlink()


def _only_align(root: Path) -> None:
    _remove(root, "*.wav")
    _remove(root, "*.npz")


def _all_nan(root: Path) -> None:
    for p in root.glob("*.npz"):
        _edit_npz(p, landmarks=lambda a: np.full_like(a, np.nan))


def _pickled_npz(path: Path) -> None:
    with np.load(path, allow_pickle=False) as z:
        arrays: dict[str, Any] = {k: z[k] for k in z.files}
    arrays["landmarks"] = np.array([_Payload()], dtype=object)
    _MARKER[:] = [str(path.with_name("payload-ran"))]
    np.savez(path, **arrays)


CorpusEdit = Callable[[Path], object]
U0, U1 = CORPUS_UTTS[0], CORPUS_UTTS[1]

BAD_CORPORA: dict[str, tuple[CorpusEdit, str]] = {
    "empty folder": (lambda r: _remove(r, "*"), "empty"),
    "only .align files": (_only_align, "empty"),
    "wav without its npz": (lambda r: (r / f"{U1}.npz").unlink(), f"{U1}.npz is missing"),
    "npz without its wav": (lambda r: (r / f"{U1}.wav").unlink(), f"{U1}.wav is missing"),
    "track twice as long (fps wrong)": (lambda r: _edit_npz(r / f"{U1}.npz", fps=12.5), "check the fps"),
    "track of half the audio": (
        lambda r: _edit_npz(r / f"{U1}.npz", landmarks=lambda a: a[: len(a) // 2]),
        "lasts",
    ),
    "every track all NaN": (_all_nan, "no usable utterances"),
    "67 landmarks": (lambda r: _edit_npz(r / f"{U1}.npz", landmarks=lambda a: a[:, :67]), "(T, 68, 2)"),
    "3-D landmarks": (
        lambda r: _edit_npz(r / f"{U1}.npz", landmarks=lambda a: np.concatenate([a, a[..., :1]], axis=2)),
        "(T, 68, 2)",
    ),
    "no fps": (lambda r: _edit_npz(r / f"{U1}.npz", fps=None), "fps"),
    "fps zero": (lambda r: _edit_npz(r / f"{U1}.npz", fps=0.0), "fps must be positive"),
    "fps NaN": (lambda r: _edit_npz(r / f"{U1}.npz", fps=float("nan")), "fps must be positive"),
    "no track at all": (lambda r: _edit_npz(r / f"{U1}.npz", landmarks=None), "needs a 'landmarks'"),
    "npz of random bytes": (
        lambda r: (r / f"{U1}.npz").write_bytes(np.random.default_rng(6).bytes(5000)),
        f"{U1}.npz",
    ),
    "wav of random bytes": (
        lambda r: (r / f"{U1}.wav").write_bytes(np.random.default_rng(7).bytes(5000)),
        f"{U1}.wav",
    ),
    "empty wav": (lambda r: (r / f"{U1}.wav").write_bytes(b""), f"{U1}.wav"),
    "npz with a pickle payload": (lambda r: _pickled_npz(r / f"{U1}.npz"), "pickled"),
    "landmarks and features mixed": (lambda r: _features_npz(r / f"{U1}.npz"), "but the corpus so far holds"),
}


@pytest.mark.parametrize("command", ["train", "evaluate"])
def test_the_error_starts_its_own_line(
    command: str, grid_utts: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    root = _copy_corpus(grid_utts, tmp_path / "corpus")
    _edit_npz(root / f"{U1}.npz", fps=12.5)
    args = ["-o", tmp_path / "m.npz", *TINY_TRAIN] if command == "train" else []
    run = cli(command, root, *args)
    run.error_line(command)
    assert any(ln.startswith(f"lipsync {command}: error: ") for ln in run.lines()), run.err


@pytest.mark.parametrize("command", ["train", "evaluate"])
@pytest.mark.parametrize("case", list(BAD_CORPORA))
def test_bad_corpora(
    case: str, command: str, grid_utts: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    edit, fragment = BAD_CORPORA[case]
    root = _copy_corpus(grid_utts, tmp_path / "corpus")
    edit(root)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    args = ["-o", out_dir / "m.npz", *TINY_TRAIN] if command == "train" else []
    line = cli(command, root, *args).error_line(command)
    assert fragment in line
    assert _listing(out_dir) == set()
    assert not (root / "payload-ran").exists()


def test_missing_corpus_folder(tmp_path: Path, cli: Callable[..., Run]) -> None:
    for command, extra in (("train", ["-o", tmp_path / "m.npz"]), ("evaluate", [])):
        line = cli(command, tmp_path / "no-corpus", *extra).error_line(command)
        assert "no-corpus" in line and "no such corpus folder" in line
    assert not (tmp_path / "m.npz").exists()


def test_one_all_nan_track_is_skipped_and_reported(
    grid_utts: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    root = _copy_corpus(grid_utts, tmp_path / "corpus")
    _edit_npz(root / f"{U1}.npz", landmarks=lambda a: np.full_like(a, np.nan))
    run = cli("train", root, "-o", tmp_path / "m.npz", *TINY_TRAIN)
    assert run.code == 0, run.err
    assert f"{U1}.npz: every visual frame is NaN" in run.err
    model = load_model(tmp_path / "m.npz")
    assert model.meta["frames"] > 0 and f"skipped 1: {U1}.npz" in model.meta["report"]
    run = cli("evaluate", root, "--json", "--methods", "conventional,proposed")
    assert run.code == 0, run.err
    result = json.loads(run.out)
    assert result["utterances"] == len(CORPUS_UTTS) - 1
    assert all(np.isfinite(m["rmse"]) for m in result["methods"].values())


def test_unknown_evaluate_method(grid_utts: Path, tmp_path: Path, cli: Callable[..., Run]) -> None:
    root = _copy_corpus(grid_utts, tmp_path / "corpus", names=(U0,))
    line = cli("evaluate", root, "--methods", "proposed,psychic").error_line("evaluate")
    assert "psychic" in line


@pytest.fixture(scope="session")
def features_model(grid_utts: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A model trained through the CLI on a features corpus (rig-like weights, 25 fps)."""
    root = tmp_path_factory.mktemp("features")
    corpus = _copy_corpus(grid_utts, root / "corpus")
    for npz in corpus.glob("*.npz"):
        with np.load(npz, allow_pickle=False) as z:
            lm = np.asarray(z["landmarks"], dtype=np.float64)
        ok = np.all(np.isfinite(lm), axis=(1, 2))
        lm[~ok] = lm[ok].mean(axis=0)
        gap = (lm[:, 66, 1] - lm[:, 62, 1]) / np.linalg.norm(lm[:, 45] - lm[:, 36], axis=1)
        feats = np.clip(np.stack([gap * 3, 0.5 + 0 * gap, 1 - gap * 3], axis=1), 0, 1)
        npz.unlink()
        np.savez(npz, features=feats, fps=25.0, names=np.array(["open", "mid", "closed"]))
    path = root / "features_model.npz"
    code = main(["train", str(corpus), "-o", str(path), *TINY_TRAIN])
    assert code == 0
    return path


def test_a_features_model_on_a_landmarks_corpus(
    features_model: Path, grid_utts: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    assert load_model(features_model).kind == "features"
    root = _copy_corpus(grid_utts, tmp_path / "corpus", names=(U0,))
    line = cli("evaluate", root, "--model", features_model).error_line("evaluate")
    assert "landmarks corpus" in line and "features corpus" in line


def test_the_landmarks_model_on_a_features_corpus(
    grid_utts: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    root = _copy_corpus(grid_utts, tmp_path / "corpus", names=(U0,))
    _features_npz(root / f"{U0}.npz")
    line = cli("evaluate", root).error_line("evaluate")
    assert "features corpus" in line and "landmarks corpus" in line


def test_a_features_model_converts_to_its_own_channels(
    features_model: Path, short_wav: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    run = cli("convert", short_wav, "-o", tmp_path / "w.json", "--model", features_model)
    assert run.code == 0, run.err
    assert _names(tmp_path / "w.json") == ["open", "mid", "closed"]
    w = _frames(tmp_path / "w.json")
    assert w.shape == (30, 3) and w.min() >= 0.0 and w.max() <= 1.0


def test_a_features_model_with_a_head_export_says_what_is_wrong(
    features_model: Path, short_wav: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    line = cli(
        "convert", short_wav, "-o", out_dir / "w.json", "--model", features_model,
        "--head", "default", "--fbx", out_dir / "w.fbx",
    ).error_line("convert")  # fmt: skip
    assert "give a head" not in line
    assert _listing(out_dir) == set()


# ---------------------------------------------------------------------------------------------
# heads, through load_head and `lipsync convert --head`
# ---------------------------------------------------------------------------------------------


def _head_arrays() -> dict[str, Any]:
    """A fresh dict of the default head's arrays (edits replace entries, never write into them)."""
    return dict(_npz_arrays(default_head_path()))


def _dense(arrays: dict[str, Any]) -> np.ndarray:
    from lipsync_studio.data.heads import expand_sparse_deltas

    return expand_sparse_deltas(
        arrays["delta_offsets"], arrays["delta_vertices"], arrays["delta_values"], len(arrays["neutral"])
    )


def _head_edit(edit: Callable[[dict[str, Any]], None]) -> Callable[[Path], None]:
    def make(path: Path) -> None:
        arrays = _head_arrays()
        edit(arrays)
        np.savez(path, **arrays)

    return make


def _set(key: str, value: Callable[[dict[str, Any]], object]) -> Callable[[dict[str, Any]], None]:
    def edit(arrays: dict[str, Any]) -> None:
        arrays[key] = np.asarray(value(arrays))

    return edit


def _dense_deltas(transform: Callable[[np.ndarray], np.ndarray]) -> Callable[[dict[str, Any]], None]:
    def edit(arrays: dict[str, Any]) -> None:
        deltas = transform(_dense(arrays))
        for k in ("delta_offsets", "delta_vertices", "delta_values"):
            arrays.pop(k)
        arrays["deltas"] = deltas

    return edit


def _nan_at(value: float) -> Callable[[np.ndarray], np.ndarray]:
    def put(d: np.ndarray) -> np.ndarray:
        d = d.copy()
        d[0, 100, 1] = value
        return d

    return put


def _nan_value(arrays: dict[str, Any]) -> None:
    v = arrays["delta_values"].copy()
    v[len(v) // 2, 0] = np.nan
    arrays["delta_values"] = v


BAD_HEADS: dict[str, tuple[Callable[[dict[str, Any]], None], str]] = {
    "dense deltas for fewer vertices": (_dense_deltas(lambda d: d[:, :-10]), "blendshape deltas must be"),
    "dense deltas for one blendshape fewer": (_dense_deltas(lambda d: d[:-1]), "blendshape deltas must be"),
    "sparse delta vertex beyond the mesh": (
        _set(
            "delta_vertices",
            lambda a: np.where(
                np.arange(len(a["delta_vertices"])) == 5, len(a["neutral"]), a["delta_vertices"]
            ),
        ),
        "delta vertex indices",
    ),
    "offsets for more blendshapes than names": (
        _set("blendshape_names", lambda a: a["blendshape_names"][:-1]),
        "deltas",
    ),
    "NaN dense delta": (_dense_deltas(_nan_at(np.nan)), "non-finite deltas in blendshapes jawOpen"),
    "inf dense delta": (_dense_deltas(_nan_at(np.inf)), "non-finite deltas in blendshapes jawOpen"),
    "NaN sparse delta": (_nan_value, "non-finite deltas"),
    "NaN neutral vertex": (
        _set("neutral", lambda a: np.where(np.arange(len(a["neutral"]))[:, None] == 3, np.nan, a["neutral"])),
        "non-finite vertex",
    ),
    "landmark index = N": (
        _set("landmark_vertices", lambda a: np.r_[a["landmark_vertices"][:-1], len(a["neutral"])]),
        "landmark vertex indices must lie",
    ),
    "landmark index -1": (
        _set("landmark_vertices", lambda a: np.r_[-1, a["landmark_vertices"][1:]]),
        "landmark vertex indices must lie",
    ),
    "landmark index 10**9": (
        _set("landmark_vertices", lambda a: np.r_[a["landmark_vertices"][:-1], 10**9]),
        "landmark vertex indices must lie",
    ),
    "67 landmarks": (_set("landmark_vertices", lambda a: a["landmark_vertices"][:67]), "need 68 landmark"),
    "triangle beyond the mesh": (
        _set("triangles", lambda a: np.r_[a["triangles"], [[0, 1, len(a["neutral"])]]]),
        "triangle",
    ),
    "uv for fewer vertices": (
        _set("uv", lambda a: np.zeros((len(a["neutral"]) - 1, 2), np.float32)),
        "uv must be",
    ),
    "another format version": (_set("version", lambda a: 7), "version 7"),
    "pickled names": (
        _set("blendshape_names", lambda a: np.array(list(a["blendshape_names"]), dtype=object)),
        "pickled",
    ),
}


@pytest.mark.parametrize("case", list(BAD_HEADS))
def test_bad_heads(case: str, tmp_path: Path, short_wav: Path, cli: Callable[..., Run]) -> None:
    edit, fragment = BAD_HEADS[case]
    head = tmp_path / "bad_head.npz"
    _head_edit(edit)(head)
    with pytest.raises(HeadError, match=None) as info:
        load_head(head)
    assert fragment in str(info.value) and "bad_head.npz" in str(info.value)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    line = cli(
        "convert", short_wav, "-o", out_dir / "w.json", "--head", head, "--fbx", out_dir / "w.fbx"
    ).error_line("convert")
    assert fragment in line and "bad_head.npz" in line
    assert _listing(out_dir) == set()


def _obj(path: Path, vertices: np.ndarray, faces: np.ndarray | None) -> None:
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    if faces is not None:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def _grid_head_folder(root: Path, shape_vertices: int, bad_value: float | None = None) -> Path:
    """A 10 x 10 sheet with landmarks on its first 68 vertices and one blendshape."""
    root.mkdir()
    xs, ys = np.meshgrid(np.arange(10.0), np.arange(10.0))
    v = np.stack([xs.ravel(), ys.ravel(), np.zeros(100)], axis=1)
    quads = [(r * 10 + c, r * 10 + c + 1, (r + 1) * 10 + c) for r in range(9) for c in range(9)]
    _obj(root / "neutral.obj", v, np.array(quads))
    moved = v[:shape_vertices].copy()
    moved[:, 2] += 0.5
    if bad_value is not None:
        moved[7, 1] = bad_value
    _obj(root / "jawOpen.obj", moved, np.array(quads) if shape_vertices == 100 else None)
    (root / "landmarks.json").write_text(json.dumps({"landmarks": list(range(68))}))
    return root


@pytest.mark.parametrize(
    ("shape_vertices", "bad_value", "fragment"),
    [(97, None, "jawOpen"), (100, float("nan"), "jawOpen")],
    ids=["blendshape OBJ with fewer vertices", "blendshape OBJ with a NaN vertex"],
)
def test_bad_obj_folder_heads(
    shape_vertices: int,
    bad_value: float | None,
    fragment: str,
    tmp_path: Path,
    short_wav: Path,
    cli: Callable[..., Run],
) -> None:
    folder = _grid_head_folder(tmp_path / "sheet", shape_vertices, bad_value)
    with pytest.raises(HeadError) as info:
        load_head(folder)
    assert fragment in str(info.value)
    line = cli("convert", short_wav, "-o", tmp_path / "w.json", "--head", folder).error_line("convert")
    assert fragment in line and "sheet" in line
    assert not (tmp_path / "w.json").exists()


def test_the_sheet_head_itself_is_valid(tmp_path: Path) -> None:
    """The OBJ builder above makes a loadable head when nothing is wrong with it."""
    head = load_head(_grid_head_folder(tmp_path / "sheet", 100))
    assert head.n_vertices == 100 and head.blendshape_names == ("jawOpen",)
    np.testing.assert_allclose(head.deltas[0, :, 2], 0.5, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# disk: read-only or full output folder
# ---------------------------------------------------------------------------------------------


def _read_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """A read-only folder: creating any file in it fails with EROFS (tests run as root, so a
    chmod would not stop the writes)."""
    import lipsync_studio.io.atomic as atomic

    def refuse(*args: object, **kwargs: object) -> tuple[int, str]:
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(atomic.tempfile, "mkstemp", refuse)


def _disk_full_on(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    """The disk fills up halfway through writing the file called ``name``, after some of its
    bytes are really on disk."""
    import lipsync_studio.io.atomic as atomic

    real_write, real_mkstemp = atomic._write_all, atomic.tempfile.mkstemp
    opened: list[str] = []

    def mkstemp(*args: object, **kwargs: object) -> tuple[int, str]:
        fd, tmp = real_mkstemp(*args, **kwargs)  # type: ignore[call-overload]
        opened.append(Path(tmp).name)
        return int(fd), str(tmp)

    def write(fh: Any, data: bytes) -> None:
        if opened and opened[-1].startswith(f".{name}."):
            real_write(fh, bytes(data)[: len(data) // 2])
            fh.flush()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_write(fh, data)

    monkeypatch.setattr(atomic.tempfile, "mkstemp", mkstemp)
    monkeypatch.setattr(atomic, "_write_all", write)


def _convert_all(out_dir: Path, audio: Path) -> list[object]:
    return [
        "convert", audio, "-o", out_dir / "w.json", "--fbx", out_dir / "w.fbx",
        "--gltf", out_dir / "w.glb", "--csv", out_dir / "w.csv",
    ]  # fmt: skip


@pytest.fixture
def track_json(short_wav: Path, tmp_path: Path) -> Path:
    path = tmp_path / "track" / "w.json"
    path.parent.mkdir()
    assert main(["convert", str(short_wav), "-o", str(path)]) == 0
    return path


@pytest.mark.parametrize("command", ["convert", "export"])
def test_read_only_output_folder(
    command: str,
    short_wav: Path,
    tmp_path: Path,
    cli: Callable[..., Run],
    monkeypatch: pytest.MonkeyPatch,
    request: pytest.FixtureRequest,
) -> None:
    track_json = request.getfixturevalue("track_json") if command == "export" else None
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    _read_only(monkeypatch)
    if command == "convert":
        run = cli(*_convert_all(out_dir, short_wav))
    else:
        run = cli(
            "export",
            track_json,
            "--json",
            out_dir / "w.json",
            "--fbx",
            out_dir / "w.fbx",
            "--csv",
            out_dir / "w.csv",
        )
    line = run.error_line(command)
    assert "not writable" in line and str(out_dir) in line
    assert _listing(out_dir) == set()


@pytest.mark.parametrize(
    ("command", "failing"),
    [("convert", "json"), ("convert", "csv"), ("export", "fbx"), ("export", "glb")],
)
def test_full_disk_leaves_no_partial_file(
    command: str,
    failing: str,
    short_wav: Path,
    tmp_path: Path,
    cli: Callable[..., Run],
    monkeypatch: pytest.MonkeyPatch,
    request: pytest.FixtureRequest,
) -> None:
    """Whichever export hits the full disk, none of the set is left behind: a set of exports
    with one missing would pass for a complete run."""
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    track_json = request.getfixturevalue("track_json") if command == "export" else None
    _disk_full_on(monkeypatch, f"w.{failing}")
    if command == "convert":
        run = cli(*_convert_all(out_dir, short_wav))
    else:
        run = cli(
            "export", track_json, "--json", out_dir / "w.json", "--fbx", out_dir / "w.fbx",
            "--gltf", out_dir / "w.glb", "--csv", out_dir / "w.csv",
        )  # fmt: skip
    line = run.error_line(command)
    assert "disk is full" in line and f"w.{failing}" in line
    assert _listing(out_dir) == set()


def test_full_disk_keeps_the_previous_exports(
    short_wav: Path, tmp_path: Path, cli: Callable[..., Run], monkeypatch: pytest.MonkeyPatch
) -> None:
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    assert cli(*_convert_all(out_dir, short_wav)).code == 0
    before = {p.name: p.read_bytes() for p in out_dir.iterdir()}
    assert set(before) == {"w.json", "w.fbx", "w.glb", "w.csv"}
    _disk_full_on(monkeypatch, "w.csv")
    sf.write(tmp_path / "other.wav", np.zeros(16000), 16000)
    cli(*_convert_all(out_dir, tmp_path / "other.wav")).error_line("convert")
    after = {p.name: p.read_bytes() for p in out_dir.iterdir()}
    assert after == before, "a failed run changed the earlier exports"


def test_output_folder_missing_or_output_is_a_folder(
    short_wav: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    line = cli("convert", short_wav, "-o", tmp_path / "nope" / "w.json").error_line("convert")
    assert "does not exist" in line
    (tmp_path / "w.json").mkdir()
    line = cli("convert", short_wav, "-o", tmp_path / "w.json").error_line("convert")
    assert "is a folder" in line


# ---------------------------------------------------------------------------------------------
# the real command line, as a process
# ---------------------------------------------------------------------------------------------


def _process(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, PYTHONWARNINGS="ignore"),
    )


@pytest.fixture
def bad_files(tmp_path: Path) -> Iterator[dict[str, Path]]:
    (tmp_path / "random.wav").write_bytes(np.random.default_rng(8).bytes(4096))
    model = tmp_path / "evil.npz"
    _MARKER[:] = [str(tmp_path / "payload-ran")]
    arrays = _bundled_arrays()
    arrays["payload"] = np.array([_Payload()], dtype=object)
    np.savez(model, **arrays)
    yield {"audio": tmp_path / "random.wav", "model": model}


def test_as_a_process_bad_input_is_one_line_and_exit_2(
    bad_files: dict[str, Path], short_wav: Path, tmp_path: Path
) -> None:
    for args in (
        ("convert", bad_files["audio"], "-o", tmp_path / "w.json"),
        ("convert", short_wav, "-o", tmp_path / "w.json", "--model", bad_files["model"]),
        ("convert", short_wav, "-o", tmp_path / "w.json", "--beta", "nan"),
    ):
        proc = _process(*args)
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert proc.stderr.startswith("lipsync convert: error: ")
    assert not (tmp_path / "w.json").exists()
    assert not (tmp_path / "payload-ran").exists()
