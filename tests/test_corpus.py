"""Corpus reading: real GRID data, NaN handling, interpolation, and clear errors."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from lipsync_studio.config import FeatureConfig
from lipsync_studio.core.shape_model import ShapeModel
from lipsync_studio.core.training import make_segments
from lipsync_studio.data.corpus import read_corpus
from lipsync_studio.errors import CorpusError


def _nan_utterances(grid_utts: Path) -> list[str]:
    import csv

    manifest = grid_utts.parent / "manifest.csv"
    with open(manifest) as fh:
        return [row["utt"] for row in csv.DictReader(fh) if int(row["nan_frames"]) > 0]


def test_real_nan_frames_are_dropped_and_reported(grid_utts: Path) -> None:
    names = _nan_utterances(grid_utts)[:3]
    assert names, "the GRID manifest lists utterances with NaN frames"
    corpus = read_corpus(grid_utts, names=names)
    assert corpus.kind == "landmarks"
    assert corpus.report.nan_visual_frames > 0
    assert "NaN frames dropped" in corpus.report.summary()
    model = ShapeModel(10).fit(np.concatenate([u.visual[u.valid] for u in corpus.utterances]))
    segs = make_segments(corpus.utterances, model, FeatureConfig())
    for s in segs:
        assert s.shapes is not None
        assert np.all(np.isfinite(s.y)) and np.all(np.isfinite(s.x)) and np.all(np.isfinite(s.shapes))
    # The leading NaN frames cut the start: fewer frames kept than MFCC frames.
    first = corpus.utterances[0]
    kept = sum(len(s.x) for s in segs if s.utterance == first.name)
    assert kept < len(first.mfcc)


def _mini_corpus(grid_utts: Path, tmp_path: Path, n: int = 2) -> Path:
    root = tmp_path / "corpus"
    root.mkdir()
    for npz in sorted(grid_utts.glob("*.npz"))[:n]:
        shutil.copy(npz, root / npz.name)
        shutil.copy(npz.with_suffix(".wav"), root / npz.with_suffix(".wav").name)
    return root


def test_missing_partner_names_the_file(grid_utts: Path, tmp_path: Path) -> None:
    root = _mini_corpus(grid_utts, tmp_path)
    victim = sorted(root.glob("*.npz"))[0]
    victim.unlink()
    with pytest.raises(CorpusError, match=victim.stem + ".npz is missing"):
        read_corpus(root)


def test_missing_fps_and_wrong_shapes(grid_utts: Path, tmp_path: Path) -> None:
    root = _mini_corpus(grid_utts, tmp_path)
    npz = sorted(root.glob("*.npz"))[0]
    lm = np.load(npz)["landmarks"]
    np.savez(npz, landmarks=lm)
    with pytest.raises(CorpusError, match="no 'fps'"):
        read_corpus(root)
    np.savez(npz, landmarks=lm[:, :60], fps=25.0)
    with pytest.raises(CorpusError, match=r"\(T, 68, 2\)"):
        read_corpus(root)


def test_all_nan_track_is_skipped_and_reported(grid_utts: Path, tmp_path: Path) -> None:
    root = _mini_corpus(grid_utts, tmp_path)
    npz = sorted(root.glob("*.npz"))[0]
    lm = np.load(npz)["landmarks"] * np.nan
    np.savez(npz, landmarks=lm, fps=25.0)
    corpus = read_corpus(root)
    assert corpus.report.utterances == 1
    assert "every visual frame is NaN" in corpus.report.summary()


def test_mismatched_lengths_and_empty_folder(grid_utts: Path, tmp_path: Path) -> None:
    root = _mini_corpus(grid_utts, tmp_path)
    npz = sorted(root.glob("*.npz"))[0]
    lm = np.load(npz)["landmarks"]
    np.savez(npz, landmarks=lm[:20], fps=25.0)
    with pytest.raises(CorpusError, match="lasts"):
        read_corpus(root)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(CorpusError, match="empty"):
        read_corpus(empty)
