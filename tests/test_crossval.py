"""The cross-validation sweep on a small real subset: outputs, resume, and refusal of mixed settings."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from lipsync_studio.config import FeatureConfig, TrainConfig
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
    # Fits made with another front end are not mixed in either.
    paper = replace(cfg, features=FeatureConfig(normalisation="none", power_floor=1e-7))
    with pytest.raises(ParameterError, match="other settings"):
        run_crossval(corpus, out, paper)
    assert result["front_end"]["normalisation"] == "running_cmvn"


@pytest.mark.slow
def test_sweep_on_a_local_cluster_equals_the_local_run(
    grid_utts: Path, grid_names: list[str], tmp_path: Path
) -> None:
    """The fits are the part that runs on the cluster; every figure of the table is computed
    from them here, so equal fits give an equal table. The local run fits in this process.

    Equal means the same EM run: the same iterations (integer fields exactly), and every
    parameter within 1e-9 of its array's largest magnitude. The two runs differ only in how the
    BLAS on each process orders its sums (a few 1e-16 on this data); one EM iteration fewer
    moves an unconverged fit's parameters by 0.4-16 % of that scale."""
    import os

    import numpy as np
    import psutil

    from lipsync_studio.config import FeatureConfig
    from lipsync_studio.pipeline.crossval import fit_sweep, prepare_folds

    corpus = read_corpus(grid_utts, names=grid_names[:12])
    cfg = CrossvalConfig(
        mixtures=(1, 2), aux_mixtures=(2,), folds=2,
        train=TrainConfig(history=3, em_subsample=8, max_iter=6), n_jobs=1,
    )  # fmt: skip
    _, _, datas = prepare_folds(corpus, cfg, FeatureConfig())
    local = fit_sweep(datas, tmp_path / "local", cfg)
    before = {p.pid for p in psutil.Process().children(recursive=True)}
    environment = dict(os.environ)
    result = run_crossval(corpus, tmp_path / "cluster", replace(cfg, n_jobs=2, scheduler="local"))
    # Dask's thread limits for its workers do not stay in this process's environment.
    assert dict(os.environ) == environment
    assert len(result["rows"]) == 2 * 3 and len(local) == 2 * (2 + 2 + 1 + 2)
    for fold, name in local:
        file = f"fold{fold}_{name}.npz"
        with (
            np.load(tmp_path / "local" / "fits" / file) as a,
            np.load(tmp_path / "cluster" / "fits" / file) as b,
        ):
            assert sorted(a.files) == sorted(b.files)
            for key in a.files:
                if key in ("header", "fit_seconds"):
                    continue
                where = f"{file}: {key}"
                if np.issubdtype(a[key].dtype, np.floating):
                    atol = 1e-9 * float(np.abs(a[key]).max())
                    np.testing.assert_allclose(b[key], a[key], rtol=0, atol=atol, err_msg=where)
                else:
                    np.testing.assert_array_equal(b[key], a[key], err_msg=where)
    # multiprocessing's resource tracker stays for this process's lifetime, whoever spawned first.
    left = [
        p for p in psutil.Process().children(recursive=True)
        if p.pid not in before and p.is_running() and p.status() != psutil.STATUS_ZOMBIE
        and "resource_tracker" not in " ".join(p.cmdline())
    ]  # fmt: skip
    assert not left, f"the LocalCluster left processes behind: {[p.cmdline() for p in left]}"
