"""K-fold cross-validation sweeping the number of mixtures M (the paper's Fig. 5).

Folds split utterances, never frames. For each fold, the shape model, standardisation and GMMs
are trained on the other folds only. Methods: conventional (M), proposed with Ma in
``aux_mixtures`` (L fixed), and trajectory (M). Every finished EM fit is saved under
``out_dir/fits`` and a rerun loads it instead of fitting again, so a cut-off sweep resumes.
The fits run as joblib tasks on joblib's processes or a Dask cluster (``CrossvalConfig.scheduler``);
they are saved by the calling process, and a seeded EM gives the same fits wherever it runs, up
to the rounding of each process's BLAS.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.config import CrossvalConfig, EMSettings, FeatureConfig
from lipsync_studio.core.conversion import ProposedConverter, TrajectoryConverter
from lipsync_studio.core.evaluation import TRAINING_MEAN, evaluate_model
from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.core.training import Segment, fit_gmm_job, make_segments, prepare
from lipsync_studio.data.corpus import Corpus
from lipsync_studio.errors import ModelFileError, ParameterError
from lipsync_studio.io.atomic import atomic_write_text
from lipsync_studio.io.gmm_file import load_gmm, save_gmm
from lipsync_studio.pipeline.cluster import compute_backend

logger = logging.getLogger(__name__)

Progress = Callable[[int, int, str], None]


def fold_names(names: Sequence[str], folds: int, random_state: int) -> list[list[str]]:
    """Shuffle utterance names with ``random_state`` and deal them into ``folds`` partitions."""
    order = list(names)
    np.random.default_rng(random_state).shuffle(order)
    return [order[i::folds] for i in range(folds)]


FIT_FORMAT = "lipsync-studio.crossval-fit"


def _fit_path(out_dir: Path, fold: int, name: str) -> Path:
    return out_dir / "fits" / f"fold{fold}_{name}.npz"


def _fit_header(fold: int, name: str) -> dict[str, Any]:
    return {"format": FIT_FORMAT, "fold": fold, "name": name}


def _load_fit(path: Path, fold: int, name: str) -> JointGMM | None:
    """A finished fit saved earlier, or None (none yet, or cut off mid-write: fit it again)."""
    if not path.is_file():
        return None
    try:
        gmm = load_gmm(path, expect=_fit_header(fold, name))
    except ModelFileError as exc:
        logger.info("%s; fitting again", exc)
        return None
    return gmm if hasattr(gmm, "n_iter_") else None


def _variant(
    base: AudioVisualModel, fits: dict[tuple[int, str], JointGMM], fold: int, label: str, m: int, history: int
) -> AudioVisualModel:
    """The fold's base model with the GMMs of one sweep point."""
    if label == "conventional":
        return replace(base, conventional=fits[(fold, f"conventional_M{m}")])
    if label == "trajectory":
        return replace(base, trajectory=TrajectoryConverter(fits[(fold, f"trajectory_M{m}")]))
    ma = int(label.removeprefix("proposed_Ma"))
    principal = {history: fits[(fold, f"principal_Ma{ma}_M{m}")]}
    return replace(base, proposed=ProposedConverter(fits[(fold, f"auxiliary_M{ma}")], principal))


def _check_settings(out_dir: Path, cfg: CrossvalConfig) -> None:
    """Refuse to resume from fits made with other EM settings, folds or front end."""
    t = cfg.train
    settings = {
        "folds": cfg.folds,
        "seed": t.random_state,
        "history": t.history,
        "pca_dims": t.pca_dims,
        "reg_covar": t.reg_covar,
        "em_subsample": t.em_subsample,
        "max_iter": t.max_iter,
        "tol": t.tol,
        "front_end": vars(cfg.features),
    }
    path = out_dir / "fits" / "settings.json"
    if path.is_file():
        saved = json.loads(path.read_text())
        if saved != settings:
            raise ParameterError(
                f"{out_dir} holds fits made with other settings ({saved}); "
                "rerun with the same options or choose a new output folder"
            )
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(settings))


def _fit_task(
    fold: int,
    name: str,
    role: str,
    m: int,
    em: EMSettings,
    data: Any,
    auxiliary: JointGMM | None = None,
    history: int = 1,
) -> tuple[int, str, JointGMM]:
    """One EM fit, wherever it runs; the caller saves it (workers need not see ``out_dir``)."""
    return fold, name, fit_gmm_job(role, m, em, data, auxiliary, history)


def prepare_folds(
    corpus: Corpus, cfg: CrossvalConfig, fcfg: FeatureConfig
) -> tuple[list[AudioVisualModel], list[list[Segment]], list[Any]]:
    """Per fold: the base model (shape model, standardisation) and EM data of the training
    folds, and the held-out fold's test segments."""
    names = [u.name for u in corpus.utterances]
    parts = fold_names(names, cfg.folds, cfg.train.random_state)
    by_name = {u.name: u for u in corpus.utterances}
    bases: list[AudioVisualModel] = []
    tests: list[list[Segment]] = []
    datas = []
    for k in range(cfg.folds):
        train_utts = [by_name[n] for i, p in enumerate(parts) if i != k for n in p]
        base, _, data = prepare(train_utts, corpus.kind, cfg.train, fcfg, corpus.feature_names)
        bases.append(base)
        datas.append(data)
        tests.append(make_segments([by_name[n] for n in parts[k]], base.visual_model, fcfg))
    return bases, tests, datas


def fit_sweep(
    datas: Sequence[Any], out_dir: str | Path, cfg: CrossvalConfig, *, progress: Progress | None = None
) -> dict[tuple[int, str], JointGMM]:
    """Every EM fit of the sweep, (fold, name) -> GMM: loaded from ``out_dir/fits`` when saved
    before, else fitted on ``cfg.scheduler`` and saved here as it arrives.

    Raises
    ------
    ParameterError
        when ``out_dir`` holds fits made with other settings, or for a scheduler that is
        unreachable or without workers.
    """
    from joblib import Parallel, delayed

    out = Path(out_dir)
    _check_settings(out, cfg)
    em = cfg.train.em_settings()
    history = cfg.train.history
    stage_a: list[tuple[int, str, str, int]] = []
    for k in range(cfg.folds):
        for m in cfg.mixtures:
            stage_a.append((k, f"conventional_M{m}", "conventional", m))
            stage_a.append((k, f"trajectory_M{m}", "trajectory", m))
        for ma in cfg.aux_mixtures:
            stage_a.append((k, f"auxiliary_M{ma}", "auxiliary", ma))
    stage_a.sort(key=lambda j: -j[3] * (4 if j[2] == "trajectory" else 1))
    total = len(stage_a) + cfg.folds * len(cfg.aux_mixtures) * len(cfg.mixtures)
    fits: dict[tuple[int, str], JointGMM] = {}

    def run_stage(jobs: list[tuple[int, str, str, int, JointGMM | None]], n_jobs: int) -> None:
        todo = []
        for job in jobs:
            k, name = job[0], job[1]
            saved = _load_fit(_fit_path(out, k, name), k, name)
            if saved is None:
                todo.append(job)
            else:
                fits[(k, name)] = saved
                if progress:
                    progress(len(fits), total, name)
        pool = Parallel(n_jobs=n_jobs, return_as="generator_unordered")
        for fold, name, gmm in pool(
            delayed(_fit_task)(k, name, role, m, em, datas[k], aux, history if aux else 1)
            for k, name, role, m, aux in todo
        ):
            save_gmm(_fit_path(out, fold, name), gmm, header=_fit_header(fold, name))
            fits[(fold, name)] = gmm
            if progress:
                progress(len(fits), total, name)

    stage_b = [(k, ma, m) for k in range(cfg.folds) for ma in cfg.aux_mixtures for m in cfg.mixtures]
    stage_b.sort(key=lambda j: -j[2])
    # The folds' training data go to each Dask worker once, not with every fit.
    with compute_backend(cfg.scheduler, jobs=cfg.n_jobs, scatter=list(datas)) as backend:
        run_stage([(k, name, role, m, None) for k, name, role, m in stage_a], backend.n_jobs)
        run_stage(
            [
                (k, f"principal_Ma{ma}_M{m}", "principal", m, fits[(k, f"auxiliary_M{ma}")])
                for k, ma, m in stage_b
            ],
            backend.n_jobs,
        )
    return fits


def run_crossval(
    corpus: Corpus,
    out_dir: str | Path,
    config: CrossvalConfig | None = None,
    *,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run (or resume) the sweep; write crossval.json, crossval.csv and crossval.png."""
    cfg = config or CrossvalConfig()
    fcfg = cfg.features
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    names = [u.name for u in corpus.utterances]
    history = cfg.train.history
    bases, tests, datas = prepare_folds(corpus, cfg, fcfg)
    fits = fit_sweep(datas, out, cfg, progress=progress)

    labels = ["conventional", "trajectory"] + [f"proposed_Ma{ma}" for ma in cfg.aux_mixtures]
    per_label: dict[tuple[str, int], list[dict[str, float | None]]] = {}
    baseline = []
    for k in range(cfg.folds):
        baseline.append(evaluate_model(bases[k], tests[k], [])[TRAINING_MEAN]["rmse"])
        for m in cfg.mixtures:
            for label in labels:
                method = label.split("_")[0]
                model = _variant(bases[k], fits, k, label, m, history)
                scores = evaluate_model(model, tests[k], [method], baseline=False)[method]
                per_label.setdefault((label, m), []).append(scores)
    rows: list[dict[str, Any]] = []
    for m in cfg.mixtures:
        for label in labels:
            per_fold = per_label[(label, m)]
            row: dict[str, Any] = {"method": label, "mixtures": m}
            for key in per_fold[0]:
                if any(isinstance(f[key], (list, tuple)) for f in per_fold):
                    continue  # one figure per utterance of a fold (lip_gap_r_each): not a fold's mean
                vals = [float(v) for f in per_fold if (v := f[key]) is not None]
                row[key] = float(np.mean(vals)) if vals else None
            row["rmse_fold_std"] = float(np.std([float(f["rmse"] or 0.0) for f in per_fold]))
            rows.append(row)
    fit_seconds = {f"fold{k}_{n}": round(g.fit_seconds_, 2) for (k, n), g in fits.items()}
    result = {
        "corpus": _corpus_label(corpus.root),
        "utterances": len(names),
        "folds": cfg.folds,
        "history": history,
        "em_subsample": cfg.train.em_subsample,
        "max_iter": cfg.train.max_iter,
        "reg_covar": cfg.train.reg_covar,
        "front_end": vars(fcfg),
        "em_frames_per_fold": [int(sum(len(x) for x in d.x) // cfg.train.em_subsample) for d in datas],
        "baseline_rmse": float(np.mean([b for b in baseline if b is not None])),
        "rows": rows,
        "fit_seconds": fit_seconds,
        "not_converged": sorted(f"fold{k}_{n}" for (k, n), g in fits.items() if not g.converged_),
        "wall_seconds": round(time.perf_counter() - start, 1),
    }
    atomic_write_text(out / "crossval.json", json.dumps(result, indent=2))
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out / "crossval.csv", table.getvalue())
    plot_crossval(result, out / "crossval.png")
    return result


def _corpus_label(root: Path) -> str:
    """The corpus path, relative to $LIPSYNC_DATA when it lies there (results travel between machines)."""
    from lipsync_studio.resources import shared_data_dir

    try:
        return "$LIPSYNC_DATA/" + str(Path(root).resolve().relative_to(shared_data_dir().resolve()))
    except ValueError:
        return str(root)


def front_end_label(front_end: dict[str, Any] | None) -> str:
    """A few words for a crossval.json's front end: the paper's, or running CMVN with its context."""
    if not front_end or front_end.get("normalisation", "none") == "none":
        return "paper front end (absolute MFCCs)"
    past, ahead = front_end.get("context_past", 0), front_end.get("context_ahead", 0)
    if not past and not ahead:
        return "running CMVN"
    look = f", {ahead} ahead" if ahead else ""
    return f"running CMVN, {past} past frames{look} to {front_end.get('context_dims')} features"


def plot_crossval(result: dict[str, Any], path: Path) -> None:
    """RMSE against M for each method, laid out like the paper's Fig. 5 (log-2 M axis)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
    styles = {"conventional": ("tab:red", "o"), "trajectory": ("tab:green", "s")}
    labels = sorted({r["method"] for r in rows}, key=lambda s: (not s.startswith("conv"), s))
    for i, label in enumerate(labels):
        rs = sorted((r for r in rows if r["method"] == label), key=lambda r: r["mixtures"])
        ms = [r["mixtures"] for r in rs]
        color, marker = styles.get(label, (["tab:blue", "tab:purple", "tab:cyan"][i % 3], "^"))
        name = label.replace("proposed_Ma", "proposed, Ma=")
        axes[0].plot(ms, [r["rmse"] for r in rs], marker=marker, color=color, label=name)
        axes[1].plot(ms, [r["smoothness_ratio"] for r in rs], marker=marker, color=color, label=name)
    axes[0].axhline(result["baseline_rmse"], color="grey", ls="--", lw=1, label="training mean")
    for ax, title in zip(
        axes,
        ["RMSE of PCA coefficients (eq. 15)", "smoothness ratio (1 = as smooth as truth)"],
        strict=True,
    ):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("number of mixtures M")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("RMSE (aligned-frame pixels)")
    axes[1].set_yscale("log")
    axes[0].legend(fontsize=8)
    fig.suptitle(
        f"{result['folds']}-fold cross-validation, {result['utterances']} utterances, "
        f"L={result['history']}, {front_end_label(result.get('front_end'))}",
        fontsize=11,
    )
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
