"""RMSE against the acoustic context: past frames P and look-ahead D (``core.context``).

Trains one model per front end on every ``--step``-th utterance of the bundled model's training
list (no multi-condition copies: this compares front ends on clean speech), and evaluates each on
the bundled model's held-out utterances, which none of them saw:
- no context (running CMVN alone);
- P = 4 past frames, with D = 0, 1, 2 and 4 frames of look-ahead (10 ms each);
all reduced by PCA to ``--dims`` features.

    python packaging/context_sweep.py [--step 4] [--mixtures 16] [--dims 20] [-o sweep.json]

Reads ``$LIPSYNC_DATA/grid_s1/utts``. Prints one JSON line per front end, and the whole as JSON.
"""

from __future__ import annotations

import argparse
import json
import time

from lipsync_studio.config import FeatureConfig, TrainConfig
from lipsync_studio.core.evaluation import TRAINING_MEAN, evaluate_model
from lipsync_studio.core.training import make_segments, train_model
from lipsync_studio.data.corpus import list_utterances, read_corpus
from lipsync_studio.resources import default_model_path, shared_data_dir

FRONT_ENDS = [(0, 0), (4, 0), (4, 1), (4, 2), (4, 4)]
"""(P, D) of every front end the sweep trains."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=int, default=4, help="train on every n-th training utterance")
    parser.add_argument("--mixtures", type=int, default=16)
    parser.add_argument("--dims", type=int, default=20, help="features the stack is reduced to")
    parser.add_argument("-o", "--output", default=None, help="also write the results here (JSON)")
    args = parser.parse_args()

    from lipsync_studio.io.model_file import load_model

    root = shared_data_dir() / "grid_s1" / "utts"
    held_out = [str(n) for n in load_model(default_model_path()).meta["held_out"]]
    names = [w.stem for w, _ in list_utterances(root) if w.stem not in set(held_out)][:: args.step]
    methods = ("conventional", "proposed")
    train = TrainConfig(mixtures=args.mixtures, history=11, histories=(11,), methods=methods, em_subsample=8)
    rows = []
    for past, ahead in FRONT_ENDS:
        start = time.perf_counter()
        features = FeatureConfig(context_past=past, context_ahead=ahead, context_dims=args.dims)
        corpus = read_corpus(root, names=names, feature_config=features)
        model = train_model(
            corpus.utterances, corpus.kind, train_config=train, feature_config=features, n_jobs=2
        )
        test = read_corpus(root, names=held_out, feature_config=features)
        scores = evaluate_model(model, make_segments(test.utterances, model.visual_model, features), methods)
        row = {
            "past": past,
            "ahead": ahead,
            "latency_ms": 10 * ahead,
            "dims": args.dims if past or ahead else features.n_mfcc,
            **{m: round(scores[m]["rmse"], 3) for m in (*methods, TRAINING_MEAN)},
            "seconds": round(time.perf_counter() - start, 1),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    result = {
        "train_utterances": len(names),
        "held_out": len(held_out),
        "mixtures": args.mixtures,
        "rows": rows,
    }
    if args.output:
        with open(args.output, "w") as f:
            json.dump(result, f, indent=1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
