"""A new speaker's learning curve: what 15, 30 and 60 s of their video buy.

On GRID s4 (``$LIPSYNC_DATA/grid_s4/utts``), a speaker the model was not trained on, four ways
of converting her speech are scored by the lip-gap r (pooled, ``core.evaluation``):

- nothing: the model as it is, hearing her through her own vocal-tract warp (``--vtln auto``);
- audio only: calibrated to her voice from the seconds' audio (``lipsync adapt SPEECH``);
- adapted from video: voice and face from the seconds' video (``lipsync adapt --video``);
- trained from scratch on the same clips (``lipsync train``, few mixtures: ``--scratch-mixtures``).

Her 25 clips are put in a fixed order by a hash of their names. The first ten are the tuning
clips, on which the adaptation's settings were chosen; they are never scored. The other 15 are
dealt into three folds of five. For each fold, the other clips (the ten tuning clips and the
other two folds', 60 s in all, in the same hashed order) are the pool: the first 5, 10 and 20
clips of it (15, 30 and 60 s) adapt or train, and the fold's five clips are scored. The r is
pooled over the 15 scored clips of the three folds.

    python packaging/speaker_curve.py --model MODEL -o docs/speaker_curve

The model must not have been trained on GRID s4 (the bundled model is not).
Writes ``speaker_curve.json``, ``speaker_curve.md`` and ``speaker_curve.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lipsync_studio.config import METHODS, TrainConfig
from lipsync_studio.core.evaluation import evaluate_model
from lipsync_studio.core.training import make_segments, train_model
from lipsync_studio.core.vtln import own_warp_mfcc
from lipsync_studio.data.corpus import read_corpus
from lipsync_studio.io.audio import load_audio
from lipsync_studio.io.model_file import load_model
from lipsync_studio.pipeline.calibration import calibrate_from_corpus, calibrate_voice
from lipsync_studio.pipeline.evaluate import hashed_split
from lipsync_studio.resources import shared_data_dir

TUNING = 10
FOLDS = 3
AMOUNTS = (5, 10, 20)
CONDITIONS = ("nothing", "audio only", "adapted from video", "trained from scratch")


def hashed(names: list[str]) -> list[str]:
    scored, rest = hashed_split(names)
    return scored + rest


def link(utts: Path, names: list[str], folder: Path) -> Path:
    folder.mkdir(parents=True)
    for n in names:
        for suffix in (".wav", ".npz"):
            (folder / f"{n}{suffix}").symlink_to(utts / f"{n}{suffix}")
    return folder


def predictions(model, utterances, *, own_warp: bool) -> tuple[list, dict[str, list[np.ndarray]]]:  # type: ignore[no-untyped-def]
    """Segments of ``utterances`` and each method's conversion of them."""
    from dataclasses import replace

    if own_warp:
        rate = model.feature_config.sample_rate
        utterances = [
            replace(u, mfcc=own_warp_mfcc(model, load_audio(u.audio_path, rate).samples)[0])
            for u in utterances
        ]
    segments = make_segments(utterances, model.visual_model, model.feature_config)
    return segments, {m: [model.convert(s.x, m) for s in segments] for m in model.methods}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", required=True, help="a model not trained on GRID s4")
    p.add_argument("-o", "--output", required=True, type=Path)
    p.add_argument("--scratch-mixtures", type=int, default=4, help="M of the models trained from scratch")
    args = p.parse_args(argv)

    utts = shared_data_dir() / "grid_s4" / "utts"
    model = load_model(args.model)
    if any(s.get("name") == "grid_s4" for s in model.meta.get("speakers", [])):
        raise SystemExit(f"{args.model} was trained on GRID s4: give a model that was not")
    order = hashed(sorted(p.stem for p in utts.glob("*.wav")))
    tuning, scored = order[:TUNING], order[TUNING:]
    folds = [scored[i::FOLDS] for i in range(FOLDS)]
    pooled: dict[str, dict[int, dict[str, list]]] = {}
    """condition -> clips -> method -> [(model, scored segments, predictions)], one per fold"""
    rows: list[dict] = []
    start = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        for f, fold in enumerate(folds):
            pool = hashed([n for n in order if n not in fold])
            test = read_corpus(link(utts, fold, Path(tmp) / f"fold{f}"), feature_config=model.feature_config)
            for amount in AMOUNTS:
                clips = pool[:amount]
                folder = link(utts, clips, Path(tmp) / f"fold{f}_{amount}")
                corpus = read_corpus(folder, feature_config=model.feature_config)
                speech = [
                    load_audio(u.audio_path, model.feature_config.sample_rate).samples
                    for u in corpus.utterances
                ]
                scratch_cfg = TrainConfig(
                    mixtures=args.scratch_mixtures,
                    aux_mixtures=2 * args.scratch_mixtures,
                    history=model.history,
                    histories=(model.history,),
                    em_subsample=1,
                    max_iter=100,
                )
                made = {
                    "nothing": (model, True),
                    "audio only": (calibrate_voice(model, speech), False),
                    "adapted from video": (calibrate_from_corpus(model, corpus), False),
                    "trained from scratch": (
                        train_model(corpus.utterances, corpus.kind, train_config=scratch_cfg),
                        False,
                    ),
                }
                seconds = round(sum(len(y) for y in speech) / model.feature_config.sample_rate, 1)
                for condition, (m, own_warp) in made.items():
                    test_utts = read_corpus(test.root, feature_config=m.feature_config).utterances
                    segments, preds = predictions(m, test_utts, own_warp=own_warp)
                    table = evaluate_model(m, segments, list(preds), baseline=False, predictions=preds)
                    cell = pooled.setdefault(condition, {}).setdefault(amount, {})
                    for method, pr in preds.items():
                        cell.setdefault(method, []).append((m, segments, pr))
                    rows.append(
                        {
                            "fold": f,
                            "clips": amount,
                            "seconds": seconds,
                            "condition": condition,
                            **{method: table[method]["lip_gap_r"] for method in preds},
                        }
                    )
                    scores = {k: round(v, 3) for k, v in rows[-1].items() if k in METHODS}
                    print(
                        f"fold {f} {amount:2d} clips ({seconds:.0f} s) {condition:22s} {scores} "
                        f"{time.time() - start:.0f} s",
                        file=sys.stderr,
                        flush=True,
                    )
    curve = summarise(pooled)
    args.output.mkdir(parents=True, exist_ok=True)
    result = {"model": str(args.model), "tuning_clips": tuning, "folds": folds, "rows": rows, "pooled": curve}
    (args.output / "speaker_curve.json").write_text(json.dumps(result, indent=1))
    write_table(
        curve, args.output / "speaker_curve.md", model=Path(args.model).name, scratch=args.scratch_mixtures
    )
    plot(curve, args.output / "speaker_curve.png")
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


def summarise(pooled: dict) -> dict[str, dict[str, dict[str, float]]]:
    """condition -> clips -> method -> lip-gap r pooled over the three folds' scored clips."""
    from lipsync_studio.core.evaluation import pooled_correlation
    from lipsync_studio.core.shape_model import inner_lip_gap

    out: dict[str, dict[str, dict[str, float]]] = {}
    for condition, by_amount in pooled.items():
        for amount, cell in by_amount.items():
            for method, parts in cell.items():
                pred_gaps, true_gaps = [], []
                for m, segments, preds in parts:
                    for s, y in zip(segments, preds, strict=True):
                        pred_gaps.append(inner_lip_gap(m.visual_model.inverse_transform(y)))
                        true_gaps.append(inner_lip_gap(s.shapes))
                r = pooled_correlation(pred_gaps, true_gaps)
                out.setdefault(condition, {}).setdefault(str(amount), {})[method] = float(r or 0.0)
    return out


def write_table(curve: dict, path: Path, *, model: str, scratch: int) -> None:
    lines = [
        "# A new speaker's learning curve",
        "",
        "GRID s4; lip-gap r pooled over her 15 clips that were never adapted, trained or tuned on",
        "(three folds of five; each fold adapts or trains on the first 5, 10 or 20 of the other",
        "clips, in a fixed hashed order). The ten clips the adaptation's settings were chosen on are",
        f"never scored. The model: `{model}`, never trained on her; nothing means it hears her",
        "through her own vocal-tract warp (`--vtln auto`); audio only is `lipsync adapt SPEECH`;",
        "adapted from video is `lipsync adapt --video`; trained from scratch is `lipsync train` on",
        f"the same clips with M = {scratch} (2M auxiliary mixtures, the model's L, EM on every frame).",
        "",
        "`python packaging/speaker_curve.py --model MODEL -o docs/speaker_curve`",
        "",
    ]
    for method in METHODS:
        lines += [f"## {method}", "", "| | " + " | ".join(f"{3 * a} s" for a in AMOUNTS) + " |"]
        lines.append("| --- |" + " --- |" * len(AMOUNTS))
        for condition in CONDITIONS:
            cells = [curve.get(condition, {}).get(str(a), {}).get(method) for a in AMOUNTS]
            lines.append(
                f"| {condition} | " + " | ".join("-" if c is None else f"{c:.3f}" for c in cells) + " |"
            )
        lines.append("")
    path.write_text("\n".join(lines))


def plot(curve: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(METHODS), figsize=(12, 4), sharey=True)
    seconds = [3 * a for a in AMOUNTS]
    for ax, method in zip(axes, METHODS, strict=True):
        for condition, style in zip(CONDITIONS, ("k--", "C1o-", "C0o-", "C2s-"), strict=True):
            values = [curve.get(condition, {}).get(str(a), {}).get(method, np.nan) for a in AMOUNTS]
            ax.plot(seconds, values, style, label=condition, lw=2, ms=6)
        ax.set_title(method)
        ax.set_xlabel("seconds of her video (or audio)")
        ax.set_xticks(seconds)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("lip-gap r on her other clips")
    axes[0].legend(loc="lower right", fontsize=9)
    fig.suptitle("A new speaker (GRID s4): what 15, 30 and 60 s buy")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    sys.exit(main())
