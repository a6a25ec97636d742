"""Training and evaluating through the CLI, on a landmarks corpus and on a features corpus."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from lipsync_studio.core.shape_model import ShapeModel, inner_lip_gap


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", *args], capture_output=True, text=True, env=env
    )


def _link_corpus(grid_utts: Path, names: list[str], root: Path) -> Path:
    root.mkdir()
    for n in names:
        for ext in (".wav", ".npz", ".align"):
            (root / f"{n}{ext}").symlink_to(grid_utts / f"{n}{ext}")
    return root


def _features_corpus(grid_utts: Path, names: list[str], root: Path) -> Path:
    """Rig-weight-like features at 30 fps made from the tracked landmarks: lip opening, mouth width
    and jaw drop, each scaled to [0, 1], with names; the audio is the utterance's own."""
    root.mkdir()
    for n in names:
        lm = np.load(grid_utts / f"{n}.npz")["landmarks"].astype(np.float64)
        ok = np.all(np.isfinite(lm), axis=(1, 2))
        lm = lm[ok] if ok.all() else lm[np.argmax(ok) :]
        t25 = np.arange(len(lm)) / 25.0
        iod = np.linalg.norm(lm[:, 45] - lm[:, 36], axis=1)
        feats = np.stack(
            [
                inner_lip_gap(lm) * 4.0,
                np.linalg.norm(lm[:, 54] - lm[:, 48], axis=1) / iod - 0.6,
                (lm[:, 8, 1] - lm[:, 33, 1]) / iod - 0.9,
            ],
            axis=1,
        )
        t30 = np.arange(int(t25[-1] * 30) + 1) / 30.0
        f30 = np.stack([np.interp(t30, t25, feats[:, j]) for j in range(3)], axis=1)
        y, sr = sf.read(grid_utts / f"{n}.wav")
        sf.write(root / f"{n}.wav", y[int(np.argmax(ok)) * sr // 25 :], sr)
        np.savez(
            root / f"{n}.npz", features=np.clip(f30, 0, 1), fps=30.0, names=np.array(["open", "wide", "jaw"])
        )
    return root


SMALL_TRAINING = (
    "--mixtures", "2", "--aux-mixtures", "4", "--history", "5", "--histories", "5",
    "--max-iter", "20", "--jobs", "1",
)  # fmt: skip
"""A quick model: enough mixtures and iterations to test the command end to end."""


@pytest.mark.slow
def test_landmarks_corpus_end_to_end(grid_utts: Path, grid_names: list[str], tmp_path: Path) -> None:
    train = _link_corpus(grid_utts, grid_names[:60], tmp_path / "train")
    test = _link_corpus(grid_utts, grid_names[-20:], tmp_path / "test")
    model = tmp_path / "m.npz"
    proc = _cli(
        "train",
        str(train),
        "-o",
        str(model),
        *SMALL_TRAINING,
    )
    assert proc.returncode == 0, proc.stderr
    assert "60 utterances" in proc.stderr
    proc = _cli("evaluate", str(test), "--model", str(model), "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["utterances"] == 20 and result["frames"] > 4000
    assert set(result["methods"]) == {"conventional", "proposed", "trajectory"}
    # The same speaker as the model's: every measure, RMSE first.
    assert result["own_speaker"] and result["face_distance_iod_pct"] < 1.0
    for r in result["methods"].values():
        assert 0 < r["mouth_rmse_iod_pct"] < 5 and r["corr"] > 0.1
        assert 0 < r["motion_error_iod_pct"] < 5 and r["lip_gap_r"] > 0.5
    methods = result["methods"]
    assert methods["proposed"]["smoothness_ratio"] < methods["conventional"]["smoothness_ratio"]
    # Beside the methods, the training-mean baseline that a model which learnt anything beats,
    # and the volume-driven mouth, whose lip-gap r it beats too.
    baseline = result["baselines"]["training mean"]
    assert baseline["smoothness_ratio"] == 0.0 and baseline["corr"] == 0.0 and baseline["lip_gap_r"] is None
    assert all(r["rmse"] < baseline["rmse"] for r in methods.values())
    assert all(r["motion_error_iod_pct"] < baseline["motion_error_iod_pct"] for r in methods.values())
    volume = result["baselines"]["volume-driven mouth"]
    assert result["below_volume"] == []
    assert all(r["lip_gap_r"] > volume["lip_gap_r"] for r in methods.values())
    assert len(result["per_utterance"]) >= 20


@pytest.mark.slow
def test_features_corpus_end_to_end(grid_utts: Path, grid_names: list[str], tmp_path: Path) -> None:
    train = _features_corpus(grid_utts, grid_names[:60], tmp_path / "train")
    test = _features_corpus(grid_utts, grid_names[-15:], tmp_path / "test")
    model = tmp_path / "f.npz"
    proc = _cli(
        "train",
        str(train),
        "-o",
        str(model),
        *SMALL_TRAINING,
    )
    assert proc.returncode == 0, proc.stderr
    assert "features model" in proc.stdout
    proc = _cli("evaluate", str(test), "--model", str(model), "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    for r in result["methods"].values():
        assert r["mouth_rmse_iod_pct"] is None and r["corr"] > 0.2
    out = tmp_path / "w.json"
    proc = _cli(
        "convert", str(test / f"{grid_names[-1]}.wav"), "-o", str(out), "--model", str(model), "--fps", "30"
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["names"] == ["open", "wide", "jaw"] and doc["fps"] == 30
    w = np.array(doc["weights"])
    assert w.shape[1] == 3 and 0 <= w.min() and w.max() <= 1
    # A landmarks corpus evaluated with the features model is refused with one line.
    proc = _cli("evaluate", str(grid_utts), "--model", str(model), "--limit", "3")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "landmarks corpus" in proc.stderr.strip().splitlines()[-1]


@pytest.mark.parametrize(
    "args", [["train"], ["evaluate", "/nonexistent"], ["convert", "/nonexistent.wav", "-o", "x.json"]]
)
def test_bad_arguments_exit_2_with_one_line(args: list[str]) -> None:
    proc = _cli(*args)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_two_speakers_train_one_model_of_their_motion(
    grid_utts: Path, grid_names: list[str], tmp_path: Path
) -> None:
    """GRID s1 and s4 in one model: each speaker's motion about their own face, s4 heard through
    a warp below 1 (her formants lie higher), s1 the model's own face; s4's clips that were not
    trained on are recognised as a speaker the model knows."""
    from shared_data import require_shared

    s4 = require_shared("grid_s4", "utts")
    s4_names = sorted(p.stem for p in s4.glob("*.wav"))
    train1 = _link_corpus(grid_utts, grid_names[:40], tmp_path / "grid_s1")
    train4 = tmp_path / "grid_s4"
    train4.mkdir()
    for n in s4_names:
        for ext in (".wav", ".npz"):
            (train4 / f"{n}{ext}").symlink_to(s4 / f"{n}{ext}")
    keep_out = tmp_path / "keep_out.txt"
    keep_out.write_text("\n".join(s4_names[12:]) + "\n")
    model_path = tmp_path / "two.npz"
    proc = _cli(
        "train", str(train1), str(train4), "-o", str(model_path), "--speaker-copies", "1",
        "--keep-out", str(keep_out), "--hold-out", "0.1", *SMALL_TRAINING,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "model of 2 speaker(s)" in proc.stdout
    from lipsync_studio.io.model_file import load_model

    model = load_model(model_path)
    speakers = model.meta["speakers"]
    assert [s["name"] for s in speakers] == ["grid_s1", "grid_s4"]
    assert speakers[0]["warp"] == 1.0 and speakers[1]["warp"] < 0.95
    assert speakers[1]["copies"] == 1 and speakers[1]["train_utterances"] == s4_names[:12]
    # The kept-out clips are listed with their speaker; the model's held-out list is its own
    # speaker's, one in ten of the first corpus.
    assert speakers[1]["held_out"] == s4_names[12:]
    assert model.meta["held_out"] == speakers[0]["held_out"] and len(model.meta["held_out"]) == 4
    assert not set(model.meta["held_out"]) & set(model.meta["train_utterances"])
    shape_model = model.visual_model
    assert isinstance(shape_model, ShapeModel)
    faces = shape_model.faces_
    assert faces.shape == (2, 68, 2)
    np.testing.assert_allclose(shape_model.face_, faces[0], atol=1e-9)
    test4 = tmp_path / "s4_rest"
    test4.mkdir()
    for n in s4_names[12:]:
        for ext in (".wav", ".npz"):
            (test4 / f"{n}{ext}").symlink_to(s4 / f"{n}{ext}")
    proc = _cli("evaluate", str(test4), "--model", str(model_path), "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["own_speaker"] and result["face_distance_iod_pct"] < 1.5
    assert (
        result["methods"]["proposed"]["lip_gap_r"] > result["baselines"]["volume-driven mouth"]["lip_gap_r"]
    )
    # Two corpora of one name are refused in one line.
    proc = _cli("train", str(train1), str(train1), "-o", str(tmp_path / "x.npz"), *SMALL_TRAINING)
    assert proc.returncode == 2 and "both named" in proc.stderr.strip().splitlines()[-1]
