"""Leave-one-sequence-out cross-validation on a features corpus (a rig-weight capture), with the
feature model's variants side by side: channel scaling and the channels its PCA spans
(``core.shape_model.FeatureModel``, ``core.training.mouth_channels``).

For each variant and each utterance (sequence) in turn: train on the others, evaluate on it.
Two measures, each as a ratio to the training-mean baseline of the same fold:
- RMSE (eq. 15) in the model's own PCA coefficients, what ``lipsync evaluate`` reports;
- RMSE of the weights themselves over every channel, in weight units, which does not depend on
  the variant, so the variants compare on it directly.

    python packaging/rig_crossval.py [CORPUS] [--mixtures 32] [--aux-mixtures 40] ...

CORPUS defaults to ``$LIPSYNC_DATA/facegood/utts``. Prints JSON.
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
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.core.timing import interpolate_track, mfcc_frame_times
from lipsync_studio.core.training import make_segments, train_model
from lipsync_studio.data.corpus import Utterance, read_corpus
from lipsync_studio.resources import shared_data_dir


def _weights_rmse(model: AudioVisualModel, u: Utterance, method: str) -> float:
    """RMSE over all channels of the weights, on the frames inside both streams."""
    times = mfcc_frame_times(len(u.mfcc), model.feature_config)
    truth, inside = interpolate_track(u.visual, u.fps, u.valid, times)
    if method == TRAINING_MEAN:
        pca = np.broadcast_to(model.y_norm.mean, (len(u.mfcc), len(model.y_norm.mean)))
    else:
        pca = model.convert(u.mfcc, method)
    pred = model.visual_model.inverse_transform(pca)
    return float(np.sqrt(np.mean(np.sum((pred[inside] - truth[inside]) ** 2, axis=1))))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("corpus", nargs="?", default=None)
    p.add_argument(
        "--variants",
        default="channel:all,common:auto",
        help="SCALING:CHANNELS pairs (FeatureModel scaling, TrainConfig.feature_channels)",
    )
    p.add_argument("--methods", default="conventional,proposed,trajectory")
    p.add_argument("--mixtures", type=int, default=32)
    p.add_argument("--aux-mixtures", type=int, default=40)
    p.add_argument("--history", type=int, default=11)
    p.add_argument("--pca-dims", type=int, default=10)
    p.add_argument("--em-subsample", type=int, default=8)
    p.add_argument("--max-iter", type=int, default=25)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=2)
    args = p.parse_args(argv)

    root = Path(args.corpus) if args.corpus else shared_data_dir() / "facegood" / "utts"
    corpus = read_corpus(root)
    utts = [u for u in corpus.utterances if not u.condition]
    methods = tuple(args.methods.split(","))
    start = time.perf_counter()
    result: dict[str, object] = {
        "corpus": str(root),
        "sequences": [u.name for u in utts],
        "settings": {k: v for k, v in vars(args).items() if k != "corpus"},
    }
    for variant in args.variants.split(","):
        scaling, _, channels = variant.partition(":")
        cfg = TrainConfig(
            mixtures=args.mixtures,
            aux_mixtures=args.aux_mixtures,
            history=args.history,
            histories=(args.history,),
            pca_dims=args.pca_dims,
            em_subsample=args.em_subsample,
            max_iter=args.max_iter,
            random_state=args.seed,
            methods=methods,
            feature_scaling=scaling,
            feature_channels=channels or "auto",
        )
        folds = []
        for k, held in enumerate(utts):
            train = [u for i, u in enumerate(utts) if i != k]
            model = train_model(
                train, corpus.kind, train_config=cfg, feature_names=corpus.feature_names, n_jobs=args.jobs
            )
            table = evaluate_model(
                model, make_segments([held], model.visual_model, model.feature_config), methods
            )
            folds.append(
                {
                    "held_out": held.name,
                    "pca_rmse": {m: table[m]["rmse"] for m in (*methods, TRAINING_MEAN)},
                    "weights_rmse": {m: _weights_rmse(model, held, m) for m in (*methods, TRAINING_MEAN)},
                }
            )
            print(f"{variant} fold {k}: {json.dumps(folds[-1])}", file=sys.stderr)
        summary = {}
        for measure in ("pca_rmse", "weights_rmse"):
            base = np.array([f[measure][TRAINING_MEAN] for f in folds])
            summary[measure] = {
                "baseline_mean": float(base.mean()),
                **{
                    m: {
                        "mean": float(np.mean([f[measure][m] for f in folds])),
                        "ratio_to_baseline": float(np.mean([f[measure][m] for f in folds]) / base.mean()),
                        "fold_ratios": [
                            round(f[measure][m] / b, 4) for f, b in zip(folds, base, strict=True)
                        ],
                    }
                    for m in methods
                },
            }
        result[variant] = {"folds": folds, "summary": summary}
    result["wall_seconds"] = round(time.perf_counter() - start, 1)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
