"""Rig captures: the feature model's scaling on channels that barely move, on synthetic data and
on the FACEGOOD capture; and Live Link Face takes imported to a features corpus with ARKit
names, from takes made in tmp_path out of GRID utterances and weights written from known curves."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from shared_data import require_shared

from lipsync_studio.cli import main as cli_main
from lipsync_studio.core.shape_model import FeatureModel, inner_lip_gap, mouth_channels
from lipsync_studio.core.timing import frame_times, resample
from lipsync_studio.errors import ParameterError
from lipsync_studio.io.export.csv_arkit import read_take
from lipsync_studio.io.export.name_map import ARKIT_52

DROPPED = 7
"""Row k of every 50 missing from the CSVs (a take that dropped frames)."""
POSE = ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll")


def test_common_scaling_keeps_rounding_noise_small(rng: np.random.Generator) -> None:
    """Two channels that move and one of rounding noise: with one common scale PCA's first two
    components are the moving channels; standardised per channel, the noise takes a component."""
    t = np.linspace(0, 20, 2000)
    data = np.stack(
        [0.5 + 0.4 * np.sin(t), 0.3 + 0.2 * np.cos(1.7 * t), 1e-7 * rng.standard_normal(t.size)], axis=1
    )
    common = FeatureModel(2).fit(data)
    assert np.all(np.abs(common.components_[:, 2]) < 1e-3)
    np.testing.assert_allclose(common.inverse_transform(common.transform(data)), data, atol=1e-6)
    channel = FeatureModel(2, scaling="channel").fit(data)
    assert np.max(np.abs(channel.components_[:, 2])) > 0.5
    with pytest.raises(ParameterError, match="scaling"):
        FeatureModel(2, scaling="unit").fit(data)


def test_pca_over_the_mouth_holds_the_rest_at_rest(rng: np.random.Generator) -> None:
    """A whole-face rig's PCA spans its jaw and mouth channels; a blinking eye is held at its
    median (open) whatever the coefficients."""
    names = ["jawOpen", "mouthSmileLeft", "eyeBlinkLeft", "browInnerUp"]
    mask = mouth_channels(names)
    assert mask is not None and mask.tolist() == [True, True, False, False]
    assert mouth_channels(["open", "wide", "jaw"]) is None  # a few speech features: all kept
    assert mouth_channels(names, "all") is None
    with pytest.raises(ParameterError, match="jaw or mouth"):
        mouth_channels(["open", "wide"], "mouth")
    t = np.linspace(0, 30, 3000)
    blink = (rng.random(t.size) < 0.03).astype(float)
    data = np.stack([0.4 + 0.3 * np.sin(t), 0.2 + 0.1 * np.cos(t), blink, 0.05 * rng.random(t.size)], 1)
    model = FeatureModel(2, channels=mask).fit(data)
    back = model.inverse_transform(model.transform(data))
    np.testing.assert_allclose(back[:, :2], data[:, :2], atol=1e-9)
    np.testing.assert_allclose(back[:, 2], 0.0)
    np.testing.assert_allclose(back[:, 3], np.median(data[:, 3]))
    assert np.all(model.components_[:, 2:] == 0)


def test_facegood_pca_spends_its_components_on_what_moves() -> None:
    """On the captured rig weights, 10 components of the common-scale PCA keep nearly all of the
    weights' own variance; the per-channel standardised PCA keeps much less of it."""
    root = require_shared("facegood", "utts")
    frames = np.concatenate([np.load(p)["features"] for p in sorted(root.glob("*.npz"))])
    centred = frames - frames.mean(axis=0)

    def kept(model: FeatureModel) -> float:
        back = model.inverse_transform(model.transform(frames)) - frames.mean(axis=0)
        return 1.0 - float(np.sum((back - centred) ** 2) / np.sum(centred**2))

    common, channel = FeatureModel(10).fit(frames), FeatureModel(10, scaling="channel").fit(frames)
    assert kept(common) > 0.97
    assert kept(channel) < kept(common) - 0.05


# -- Live Link Face takes -------------------------------------------------------------------------


def _known_curves(landmarks: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Times and ARKit weights [shape=(T, 52)]: jawOpen from the tracked lip gap, a slow smile
    and a constant blink, so each column's value is known."""
    ok = np.all(np.isfinite(landmarks), axis=(1, 2))
    gap = np.interp(np.arange(len(landmarks)), np.flatnonzero(ok), inner_lip_gap(landmarks[ok]))
    times = np.arange(len(landmarks)) / fps
    weights = np.zeros((len(landmarks), 52))
    weights[:, ARKIT_52.index("jawOpen")] = np.clip(gap * 3.0, 0, 1)
    weights[:, ARKIT_52.index("mouthSmileLeft")] = 0.25 + 0.2 * np.sin(2 * np.pi * 0.5 * times)
    weights[:, ARKIT_52.index("eyeBlinkLeft")] = 0.1
    return times, weights


def _write_take_csv(path: Path, times: np.ndarray, weights: np.ndarray, *, start: float) -> None:
    """Live Link Face's layout: Timecode (HH:MM:SS:FF.sss at 30 fps timecode), BlendShapeCount,
    the 52 weights in the app's order and capitalisation, then head and eye rotations."""
    header = ["Timecode", "BlendShapeCount", *(n[0].upper() + n[1:] for n in ARKIT_52), *POSE]
    lines = [",".join(header)]
    for t, row in zip(times, weights, strict=True):
        whole, frac = divmod((start + t) * 30.0, 1.0)
        frame = int(whole)
        h, rest = divmod(frame, 30 * 3600)
        m, rest = divmod(rest, 30 * 60)
        s, f = divmod(rest, 30)
        stamp = f"{h:02d}:{m:02d}:{s:02d}:{f:02d}.{int(round(frac * 1000)):03d}"
        lines.append(",".join([stamp, "61", *(f"{v:.6f}" for v in row), *("0.01",) * len(POSE)]))
    path.write_text("\n".join(lines) + "\n")


def _take(grid_utts: Path, name: str, root: Path, *, media: Path | None = None) -> tuple[Path, np.ndarray]:
    """A take folder: the utterance's audio (or ``media``) and a CSV at 60 rows a second, one
    row in 50 dropped, starting at 23:59:58 so the timecode crosses midnight."""
    take = root / name
    take.mkdir(parents=True)
    if media is None:
        shutil.copy(grid_utts / f"{name}.wav", take / f"{name}.wav")
    else:
        shutil.copy(media, take / f"{name}{media.suffix}")
    lm = np.load(grid_utts / f"{name}.npz")["landmarks"].astype(np.float64)
    t25, w25 = _known_curves(lm, 25.0)
    t60 = np.arange(int(t25[-1] * 60) + 1) / 60.0
    w60 = np.stack([np.interp(t60, t25, w25[:, j]) for j in range(52)], axis=1)
    keep = np.arange(len(t60)) % 50 != DROPPED
    _write_take_csv(take / f"{name}.csv", t60[keep], w60[keep], start=23 * 3600 + 59 * 60 + 58.0)
    return take, w60


def test_take_csv_times_and_weights(grid_utts: Path, grid_names: list[str], tmp_path: Path) -> None:
    take, w60 = _take(grid_utts, grid_names[0], tmp_path)
    curves = read_take(take / f"{grid_names[0]}.csv")
    # Rows at 1/60 s apart, the dropped ones leaving 2/60 s gaps, across midnight.
    steps = np.diff(curves.times)
    np.testing.assert_allclose(np.unique(np.round(steps * 60)), [1, 2])
    assert curves.weights.shape[1] == 52
    resampled = resample(curves.weights, curves.times, frame_times(curves.times[-1], 60.0))
    _assert_take_weights(resampled, w60)


def _assert_take_weights(written: np.ndarray, w60: np.ndarray) -> None:
    """The rows written in the CSV come back to its six decimals; a dropped row is interpolated
    from its neighbours."""
    n = min(len(written), len(w60)) - 1
    kept = np.arange(n) % 50 != DROPPED
    np.testing.assert_allclose(written[:n][kept], w60[:n][kept], atol=2e-6)
    np.testing.assert_allclose(written[:n][~kept], w60[:n][~kept], atol=0.03)


@pytest.mark.slow
def test_import_take_then_train_and_convert(grid_utts: Path, grid_names: list[str], tmp_path: Path) -> None:
    """Three takes (one with the GRID video as the take's video) to a corpus with ARKit names;
    a model trained on it converts speech to the 52 ARKit weights directly."""
    videos = require_shared("grid_s1", "video")
    with_video = next(n for n in grid_names if (videos / f"{n}.mpg").is_file())
    names = [with_video, *[n for n in grid_names[:3] if n != with_video][:2]]
    takes = []
    for n in names:
        media = videos / f"{n}.mpg" if n == with_video else None
        takes.append(_take(grid_utts, n, tmp_path / "takes", media=media))
    corpus = tmp_path / "corpus"
    assert cli_main(["import-take", *(str(t) for t, _ in takes), "-o", str(corpus)]) == 0
    for (_, w60), n in zip(takes, names, strict=True):
        with np.load(corpus / f"{n}.npz") as data:
            assert list(data["names"]) == list(ARKIT_52) and float(data["fps"]) == 60.0
            features = data["features"]
        _assert_take_weights(features, w60)
        audio, rate = sf.read(corpus / f"{n}.wav")
        grid_audio, grid_rate = sf.read(grid_utts / f"{n}.wav")
        assert audio.ndim == 1 and abs(len(audio) / rate - len(grid_audio) / grid_rate) < 0.1
    model = tmp_path / "arkit.npz"
    train = ["train", str(corpus), "-o", str(model), "--mixtures", "2", "--aux-mixtures", "2"]
    assert cli_main([*train, "--history", "3", "--histories", "3", "--max-iter", "10", "--jobs", "1"]) == 0
    out = tmp_path / "w.json"
    wav = str(corpus / f"{names[0]}.wav")
    assert cli_main(["convert", wav, "-o", str(out), "--model", str(model), "--fps", "60"]) == 0
    doc = json.loads(out.read_text())
    assert doc["names"] == list(ARKIT_52)
    weights = np.array(doc["weights"])
    assert weights.shape[1] == 52 and 0 <= weights.min() and weights.max() <= 1
    # The jaw opens and closes with the speech, as in the takes it learned from; the eyes are
    # outside the mouth's PCA and stay at their rest value.
    assert np.ptp(weights[:, ARKIT_52.index("jawOpen")]) > 0.05
    np.testing.assert_allclose(weights[:, ARKIT_52.index("eyeBlinkLeft")], 0.1, atol=1e-6)


def test_bad_takes(
    grid_utts: Path, grid_names: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good, _ = _take(grid_utts, grid_names[0], tmp_path / "takes")
    not_a_take = tmp_path / "takes" / "notes"
    not_a_take.mkdir()
    (not_a_take / "notes.csv").write_text("frame,jaw\n0,0.5\n")
    shutil.copy(grid_utts / f"{grid_names[1]}.wav", not_a_take / "notes.wav")
    missing = tmp_path / "takes" / "few"
    missing.mkdir()
    (missing / "few.csv").write_text("Timecode,BlendShapeCount,JawOpen\n00:00:00:00.000,1,0.2\n")
    out = tmp_path / "corpus"
    assert cli_main(["import-take", str(not_a_take), "-o", str(out)]) == 2
    assert "must start with Timecode,BlendShapeCount" in capsys.readouterr().err.strip().splitlines()[-1]
    assert cli_main(["import-take", str(missing), "-o", str(out)]) == 2
    assert "of the 52 ARKit blendshape columns are missing" in capsys.readouterr().err
    # In a batch the bad takes are skipped with their reason, and leave nothing behind.
    assert cli_main(["import-take", str(not_a_take), str(good), str(missing), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert err.count("skipped") == 2
    assert sorted(p.name for p in out.iterdir()) == [f"{grid_names[0]}.npz", f"{grid_names[0]}.wav"]
    no_media = tmp_path / "takes" / "silent"
    no_media.mkdir()
    shutil.copy(good / f"{grid_names[0]}.csv", no_media / "silent.csv")
    assert cli_main(["import-take", str(no_media), "-o", str(out)]) == 2
    assert "--video" in capsys.readouterr().err
