"""The cross-validation sweep on a small real subset: outputs, resume, and refusal of mixed settings."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lipsync_studio.config import TrainConfig
from lipsync_studio.data.corpus import read_corpus
from lipsync_studio.errors import ParameterError
from lipsync_studio.pipeline.crossval import CrossvalConfig, fold_names, run_crossval


def test_folds_partition_the_utterances() -> None:
    names = [f"u{i}" for i in range(23)]
    folds = fold_names(names, 5, random_state=0)
    assert sorted(n for f in folds for n in f) == sorted(names)
    assert max(map(len, folds)) - min(map(len, folds)) <= 1


def test_sweep_writes_its_table_and_resumes(grid_utts: Path, grid_names: list[str], tmp_path: Path) -> None:
    corpus = read_corpus(grid_utts, names=grid_names[:30])
    cfg = CrossvalConfig(
        mixtures=(1, 2), aux_mixtures=(4,), folds=2,
        train=TrainConfig(history=5, em_subsample=4, max_iter=10), n_jobs=1,
    )  # fmt: skip
    out = tmp_path / "cv"
    result = run_crossval(corpus, out, cfg)
    assert result["corpus"] == "$LIPSYNC_DATA/grid_s1/utts"
    labels = {(r["method"], r["mixtures"]) for r in result["rows"]}
    assert labels == {(m, k) for m in ("conventional", "trajectory", "proposed_Ma4") for k in (1, 2)}
    for row in result["rows"]:
        assert 0 < row["rmse"] < 1.2 * result["baseline_rmse"]
    for name in ("crossval.json", "crossval.csv", "crossval.png"):
        assert (out / name).stat().st_size > 0
    fits = sorted((out / "fits").glob("fold*.npz"))
    assert len(fits) == 2 * (2 + 2 + 1 + 2)
    stamps = {p: p.stat().st_mtime_ns for p in fits}
    again = run_crossval(corpus, out, cfg)
    assert {p: p.stat().st_mtime_ns for p in fits} == stamps, "a rerun reuses the saved fits"
    assert again["rows"] == json.loads((out / "crossval.json").read_text())["rows"]
    other = CrossvalConfig(
        mixtures=(1, 2), aux_mixtures=(4,), folds=2, train=TrainConfig(history=5, max_iter=11), n_jobs=1
    )
    with pytest.raises(ParameterError, match="other settings"):
        run_crossval(corpus, out, other)
