"""`lipsync evaluate CORPUS [--model MODEL] [--methods ...] [--json]`: each method beside the
training-mean baseline."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lipsync_studio.commands.common import check_methods, name_list, progress_bar
from lipsync_studio.config import METHODS


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("evaluate", help="RMSE, mouth error, smoothness and correlation per method")
    p.add_argument("corpus", help="corpus folder of <utt>.wav + <utt>.npz")
    p.add_argument("--model", default=None, help="model file (default: the bundled model)")
    p.add_argument("--methods", type=name_list, default=METHODS)
    p.add_argument("--history", type=int, default=None, help="L for the proposed method")
    p.add_argument("--held-out", action="store_true", help="only the utterances the model was not trained on")
    p.add_argument("--limit", type=int, default=None, help="only the first N utterances")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.core.evaluation import TRAINING_MEAN, evaluate_model
    from lipsync_studio.core.training import make_segments
    from lipsync_studio.data.corpus import list_utterances, read_corpus
    from lipsync_studio.errors import CorpusError, ParameterError
    from lipsync_studio.io.model_file import load_model
    from lipsync_studio.resources import default_model_path

    methods = check_methods(tuple(args.methods), METHODS)
    model = load_model(args.model or default_model_path())
    names = [w.stem for w, _ in list_utterances(Path(args.corpus))]
    if args.held_out:
        held = set(model.meta.get("held_out", []))
        if not held:
            raise ParameterError("this model lists no held-out utterances; train it with --hold-out")
        names = [n for n in names if n in held]
    if args.limit:
        names = names[: args.limit]
    with progress_bar("reading corpus", "utt") as update:
        corpus = read_corpus(args.corpus, names=names, feature_config=model.feature_config, progress=update)
    if corpus.kind != model.kind:
        raise CorpusError(
            f"{args.corpus} is a {corpus.kind} corpus but the model was trained on a {model.kind} corpus"
        )
    segments = make_segments(corpus.utterances, model.visual_model, model.feature_config)
    table = evaluate_model(model, segments, methods, history=args.history)
    result: dict[str, object] = {
        "utterances": len({s.utterance for s in segments}),
        "frames": int(sum(len(s.y) for s in segments)),
        "methods": {m: table[m] for m in methods},
        "baseline": table[TRAINING_MEAN],
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{result['utterances']} utterances, {result['frames']} frames", file=sys.stderr)
    print(f"{'method':<15}{'rmse':>8}{'mouth %IOD':>12}{'smooth':>9}{'corr':>7}")
    for method, r in table.items():
        mouth = "-" if r["mouth_rmse_iod_pct"] is None else f"{r['mouth_rmse_iod_pct']:.3f}"
        print(f"{method:<15}{r['rmse']:>8.3f}{mouth:>12}{r['smoothness_ratio']:>9.2f}{r['corr']:>7.3f}")
    print(f"({TRAINING_MEAN}: every frame predicted as the training mean; a method must beat its rmse)")
    return 0
