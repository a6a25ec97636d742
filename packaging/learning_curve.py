"""The learning curve: how much speech a speaker needs.

Trains on nested subsets of one corpus's training utterances (the first N of one seeded
shuffle, so every subset holds the smaller ones) and evaluates every model on the same
held-out utterances: the one-in-ten hold-out that ``lipsync train --hold-out 0.1`` takes, so
on GRID s1 they are the bundled model's 91. Writes ``learning_curve.json``, a table
(``learning_curve.md``) and a plot (``learning_curve.png``) into the output folder.

    python packaging/learning_curve.py CORPUS -o OUT_DIR [--sizes 25,50,...] [--mixtures 32] ...

RMSE (eq. 15) is in each model's own PCA coefficients, which differ a little between subsets;
the mouth error (landmarks 48-67 in percent of the inter-ocular distance) compares across them.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from lipsync_studio.config import TrainConfig
from lipsync_studio.core.evaluation import TRAINING_MEAN, evaluate_model
from lipsync_studio.core.training import make_segments, train_model
from lipsync_studio.data.corpus import list_utterances, read_corpus
from lipsync_studio.pipeline.crossval import fold_names


def _ints(text: str) -> tuple[int, ...]:
    return tuple(int(v) for v in text.split(",") if v)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("corpus")
    p.add_argument("-o", "--output", required=True, type=Path)
    p.add_argument("--sizes", type=_ints, default=(25, 50, 100, 200, 400, 810))
    p.add_argument("--mixtures", type=int, default=32)
    p.add_argument("--aux-mixtures", type=int, default=40)
    p.add_argument("--history", type=int, default=11)
    p.add_argument("--em-subsample", type=int, default=8)
    p.add_argument("--max-iter", type=int, default=100)
    p.add_argument("--methods", default="proposed,conventional")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=2)
    args = p.parse_args(argv)

    names = [w.stem for w, _ in list_utterances(Path(args.corpus))]
    held_out = sorted(fold_names(names, 10, args.seed)[0])
    pool = [n for n in names if n not in set(held_out)]
    np.random.default_rng(args.seed).shuffle(pool)
    sizes = [s for s in args.sizes if s <= len(pool)]
    methods = tuple(args.methods.split(","))
    cfg = TrainConfig(
        mixtures=args.mixtures,
        aux_mixtures=args.aux_mixtures,
        history=args.history,
        histories=(args.history,),
        em_subsample=args.em_subsample,
        max_iter=args.max_iter,
        random_state=args.seed,
        methods=methods,
    )
    start = time.perf_counter()
    train_corpus = read_corpus(args.corpus, names=pool[: max(sizes)])
    test_corpus = read_corpus(args.corpus, names=held_out)
    by_name = {u.name: u for u in train_corpus.utterances}
    print(
        f"read {len(by_name)} + {len(held_out)} utterances in {time.perf_counter() - start:.0f} s",
        file=sys.stderr,
    )
    rows = []
    for size in sizes:
        tick = time.perf_counter()
        model = train_model(
            [by_name[n] for n in pool[:size]], train_corpus.kind, train_config=cfg, n_jobs=args.jobs
        )
        segments = make_segments(test_corpus.utterances, model.visual_model, model.feature_config)
        table = evaluate_model(model, segments, methods)
        row = {
            "utterances": size,
            "training_seconds_of_speech": round(model.meta["frames"] / 100.0, 1),
            "train_seconds": round(time.perf_counter() - tick, 1),
            **{
                m: {"rmse": table[m]["rmse"], "mouth_rmse_iod_pct": table[m]["mouth_rmse_iod_pct"]}
                for m in (*methods, TRAINING_MEAN)
            },
        }
        rows.append(row)
        print(json.dumps(row), file=sys.stderr)
    args.output.mkdir(parents=True, exist_ok=True)
    settings = {
        "corpus": str(Path(args.corpus).resolve()),
        "held_out": len(held_out),
        "mixtures": args.mixtures,
        "aux_mixtures": args.aux_mixtures,
        "history": args.history,
        "em_subsample": args.em_subsample,
        "max_iter": args.max_iter,
        "augment_copies": 0,
        "seed": args.seed,
    }
    (args.output / "learning_curve.json").write_text(
        json.dumps({"settings": settings, "rows": rows}, indent=1)
    )
    _write_table(args.output / "learning_curve.md", rows, methods, settings)
    _plot(args.output / "learning_curve.png", rows, methods)
    print(f"wrote {args.output}/learning_curve.json, .md, .png", file=sys.stderr)
    return 0


def _write_table(path: Path, rows: list[dict], methods: tuple[str, ...], settings: dict) -> None:
    head = ["utterances", "training audio (s)"]
    for m in (*methods, TRAINING_MEAN):
        head += [f"{m} RMSE", f"{m} mouth %IOD"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        cells = [str(r["utterances"]), f"{r['training_seconds_of_speech']:.0f}"]
        for m in (*methods, TRAINING_MEAN):
            cells += [f"{r[m]['rmse']:.3f}", f"{r[m]['mouth_rmse_iod_pct']:.3f}"]
        lines.append("| " + " | ".join(cells) + " |")
    text = f"Settings: {json.dumps(settings)}\n\n" + "\n".join(lines) + "\n"
    path.write_text(text)


def _plot(path: Path, rows: list[dict], methods: tuple[str, ...]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = [r["utterances"] for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=100)
    for ax, key, label in (
        (axes[0], "rmse", "held-out RMSE (eq. 15, PCA coefficients, px)"),
        (axes[1], "mouth_rmse_iod_pct", "held-out mouth error (% inter-ocular distance)"),
    ):
        for m in (*methods, TRAINING_MEAN):
            style = "--" if m == TRAINING_MEAN else "-o"
            ax.plot(sizes, [r[m][key] for r in rows], style, label=m)
        ax.set_xscale("log")
        ax.set_xticks(sizes, [str(s) for s in sizes])
        ax.minorticks_off()
        ax.set_xlabel("training utterances (GRID: about 3 s each)")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend()
    fig.suptitle("Learning curve: the same held-out utterances for every training size")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
